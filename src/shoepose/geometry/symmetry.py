"""Symmetries of an object model, in the form of BOP's ``models_info.json``.

Conventions, stated once:

- A symmetry is a transform ``S`` (4, 4) of the object frame under which the model looks the same:
  at pose ``T_camera_model`` and at ``T_camera_model @ S`` it shows the same surface and colours.
- *Discrete* symmetries are listed one transform each (the group's members other than the
  identity); BOP stores each as 16 numbers, row-major, translation in millimetres
  (``symmetries_discrete``). *Continuous* ones are rotations by any angle about an axis (3,) through
  a point ``offset`` (3,) millimetres (``symmetries_continuous``: ``[{"axis": ..., "offset": ...}]``).
  In memory translations and offsets are metres.
- :func:`find_symmetries` tests turns about the object frame's axes (x heel to toe, z up; the mesh
  re-centred on its bounding box), so what it finds passes through the origin. A symmetry about
  another axis is given in the config instead (``objects.symmetry.given``).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np
import open3d as o3d

from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform, transform_points

MM_PER_M = 1000.0
SURFACE_SAMPLES = 2000
DISCRETE_ORDERS = (2, 3, 4, 6, 8)  # turns of 360 / n degrees tried about each axis
CONTINUOUS_TEST_DEG = (11.0, 37.0, 90.0, 151.0)  # a symmetry at all of these is taken to be continuous
MAX_GROUP = 120  # members of a discrete group found by closure, at most
SAME_ROTATION = 1e-6  # Frobenius distance under which two rotations are one
CONTINUOUS_STEP_DEG = 0.5  # continuous symmetries are scored at turns of this step (BOP samples them too)


@dataclass(frozen=True)
class Symmetries:
    """discrete: (K, 4, 4) transforms (translation metres), the identity not among them;
    continuous: (C, 2, 3) rows (unit axis, offset metres)."""

    discrete: np.ndarray
    continuous: np.ndarray

    def __post_init__(self) -> None:
        d, c = np.asarray(self.discrete, float).reshape(-1, 4, 4), np.asarray(self.continuous, float).reshape(-1, 2, 3)
        if not np.allclose(np.linalg.norm(c[:, 0], axis=1), 1.0):
            raise ValueError(f"continuous: expected unit axes, got norms {np.linalg.norm(c[:, 0], axis=1)}")
        object.__setattr__(self, "discrete", d)
        object.__setattr__(self, "continuous", c)

    @classmethod
    def none(cls) -> Symmetries:
        return cls(np.zeros((0, 4, 4)), np.zeros((0, 2, 3)))

    @property
    def empty(self) -> bool:
        return not len(self.discrete) and not len(self.continuous)

    @property
    def every_rotation(self) -> bool:
        """Whether the model looks the same at every orientation (continuous about two axes: a sphere)."""
        axes = self.continuous[:, 0]
        return any(np.linalg.norm(np.cross(a, b)) > 1e-6 for a in axes for b in axes)

    def to_models_info(self) -> dict[str, list]:
        """The BOP fields (millimetres); a field without symmetries is left out, as BOP does."""
        fields: dict[str, list] = {}
        if len(self.discrete):
            scaled = self.discrete.copy()
            scaled[:, :3, 3] *= MM_PER_M
            fields["symmetries_discrete"] = [[float(v) for v in S.ravel()] for S in scaled]
        if len(self.continuous):
            fields["symmetries_continuous"] = [
                {"axis": [float(v) for v in axis], "offset": [float(v) * MM_PER_M for v in offset]}
                for axis, offset in self.continuous
            ]
        return fields

    @classmethod
    def from_models_info(cls, entry: dict) -> Symmetries:
        """From a ``models_info.json`` entry (or a config's ``given`` entry) in BOP's form; ValueError
        naming the field when it is malformed."""
        try:
            discrete = np.array(entry.get("symmetries_discrete", []), dtype=float).reshape(-1, 16)
            discrete = discrete.reshape(-1, 4, 4)
            discrete[:, :3, 3] /= MM_PER_M
        except (TypeError, ValueError) as error:
            raise ValueError(f"symmetries_discrete: expected lists of 16 numbers, ({error})") from None
        try:
            continuous = np.array(
                [
                    [c["axis"], np.asarray(c["offset"], dtype=float) / MM_PER_M]
                    for c in entry.get("symmetries_continuous", [])
                ],
                dtype=float,
            ).reshape(-1, 2, 3)
        except (TypeError, ValueError, KeyError) as error:
            raise ValueError(f"symmetries_continuous: expected [{{axis: [3], offset: [3]}}] ({error!r})") from None
        norms = np.linalg.norm(continuous[:, 0], axis=1, keepdims=True)
        if np.any(norms == 0):
            raise ValueError("symmetries_continuous: an axis is (0, 0, 0)")
        continuous[:, 0] /= np.where(norms > 0, norms, 1.0)
        return cls(discrete, continuous)

    @cached_property
    def transforms(self) -> np.ndarray:
        """(K, 4, 4) every symmetry transform, the identity first: the discrete ones, and each
        continuous rotation sampled every ``CONTINUOUS_STEP_DEG``, combined with each discrete one.
        ValueError for a model that looks the same at every orientation (:attr:`every_rotation`)."""
        if self.every_rotation:
            raise ValueError("continuous: symmetric about two axes, so every rotation is a symmetry; no list of them")
        members = [np.eye(4), *self.discrete]
        for axis, offset in self.continuous:
            angles = np.radians(np.arange(CONTINUOUS_STEP_DEG, 360.0, CONTINUOUS_STEP_DEG))
            turns = []
            for angle in angles:
                R = axis_angle_to_matrix(axis, angle)
                turns.append(make_transform(R, offset - R @ offset))
            members += [M @ turn for M in members for turn in turns]
        return np.stack(members)


def _closest_surface(scene: o3d.t.geometry.RaycastingScene, points: np.ndarray) -> dict[str, np.ndarray]:
    result = scene.compute_closest_points(o3d.core.Tensor(points.astype(np.float32)))
    return {key: result[key].numpy() for key in ("points", "primitive_ids", "primitive_uvs")}


def _surface_samples(mesh: ObjectMesh, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) area-weighted random surface points (metres) and their (N, 3) sRGB colours."""
    corners = mesh.vertices_m[mesh.triangles]
    areas = 0.5 * np.linalg.norm(np.cross(corners[:, 1] - corners[:, 0], corners[:, 2] - corners[:, 0]), axis=1)
    triangle = rng.choice(len(areas), SURFACE_SAMPLES, p=areas / areas.sum())
    r1, r2 = np.sqrt(rng.random(SURFACE_SAMPLES)), rng.random(SURFACE_SAMPLES)
    weights = np.column_stack([1 - r1, r1 * (1 - r2), r1 * r2])
    points = np.einsum("kc,kcd->kd", weights, corners[triangle])
    return points, mesh.surface_colors(triangle, weights)


def _is_symmetry(
    S: np.ndarray,
    scene: o3d.t.geometry.RaycastingScene,
    mesh: ObjectMesh,
    points: np.ndarray,
    colours: np.ndarray,
    distance_m: float,
    colour_tolerance: float,
) -> bool:
    """Whether the surface samples moved by ``S`` lie on the surface (95th percentile of the
    distance within ``distance_m``) with the colours there (95th percentile of the largest channel
    difference within ``colour_tolerance``)."""
    moved = transform_points(S, points)
    closest = _closest_surface(scene, moved)
    if np.percentile(np.linalg.norm(closest["points"] - moved, axis=1), 95) > distance_m:
        return False
    uv = closest["primitive_uvs"].astype(np.float64)
    weights = np.column_stack([1.0 - uv.sum(axis=1), uv])
    there = mesh.surface_colors(closest["primitive_ids"].astype(np.int64), weights)
    return bool(np.percentile(np.abs(there - colours).max(axis=1), 95) <= colour_tolerance)


def _closure(generators: list[np.ndarray]) -> list[np.ndarray]:
    """The rotations (3, 3) the ``generators`` generate (the identity first), at most ``MAX_GROUP``."""
    group = [np.eye(3)]
    frontier = list(generators)
    while frontier and len(group) < MAX_GROUP:
        R = frontier.pop()
        if any(np.linalg.norm(R - G) < SAME_ROTATION for G in group):
            continue
        group.append(R)
        frontier += [R @ G for G in group] + [G @ R for G in group]
    return group


def find_symmetries(
    mesh: ObjectMesh, diameter_m: float, distance_fraction: float, colour_tolerance: float, seed: int = 0
) -> Symmetries:
    """The symmetries of ``mesh`` among turns about its frame's x, y and z axes (module docstring).

    An axis about which the model is symmetric at every angle of ``CONTINUOUS_TEST_DEG`` is a
    continuous symmetry; otherwise turns of 360 / n degrees (n in ``DISCRETE_ORDERS``) that pass
    are discrete, and so is every product of them that passes. A transform passes when the
    surface moved by it lies within ``distance_fraction * diameter_m`` of the surface with
    colours within ``colour_tolerance`` (sRGB in [0, 1]). Turns about a continuous axis are not
    listed among the discrete ones.
    """
    if not (distance_fraction > 0 and diameter_m > 0):
        raise ValueError(f"distance_fraction, diameter_m: expected > 0, got {distance_fraction}, {diameter_m}")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(mesh.vertices_m.astype(np.float32)), o3d.core.Tensor(mesh.triangles.astype(np.uint32))
    )
    points, colours = _surface_samples(mesh, np.random.default_rng(seed))

    def passes(R: np.ndarray) -> bool:
        S = make_transform(R, np.zeros(3))
        return _is_symmetry(S, scene, mesh, points, colours, distance_fraction * diameter_m, colour_tolerance)

    axes = np.eye(3)
    continuous = [a for a in axes if all(passes(axis_angle_to_matrix(a, np.radians(d))) for d in CONTINUOUS_TEST_DEG)]
    if len(continuous) >= 2:  # symmetric about two axes at every angle: about every axis (a sphere)
        continuous = list(axes)
    generators = [
        axis_angle_to_matrix(a, 2 * np.pi / n)
        for a in axes
        if not any(np.allclose(a, c) for c in continuous)
        for n in DISCRETE_ORDERS
        if passes(axis_angle_to_matrix(a, 2 * np.pi / n))
    ]
    group = [R for R in _closure(generators)[1:] if passes(R)]
    if continuous:  # keep one of each set of members that differ by a turn about the continuous axis
        kept: list[np.ndarray] = []
        for R in group:
            if not any(np.allclose(R @ c, c) for c in continuous) and not any(
                np.allclose(K.T @ R @ c, c) for K in kept for c in continuous
            ):
                kept.append(R)
        group = kept
    discrete = np.stack([make_transform(R, np.zeros(3)) for R in group]) if group else np.zeros((0, 4, 4))
    return Symmetries(discrete, np.array([[c, np.zeros(3)] for c in continuous]).reshape(-1, 2, 3))
