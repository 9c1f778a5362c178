"""Multi-link's global registration: its starting poses and their ranking.

Poses from minimal sets of three descriptor matches, their turns about the template's principal
axes, and the scores that rank the hypotheses after their short EM runs.

Conventions: template vertices (M, 3) in the template frame, observation points (N, 3) in the
camera frame, metres; poses ``T_camera_template`` (4, 4) and template-frame turns (4, 4).
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation

from shoepose.config import HYPOTHESIS_TURNS, RegistrationConfig
from shoepose.geometry.transforms import make_transform, transform_points
from shoepose.pose.e_step import Problem
from shoepose.pose.fitness import fitness
from shoepose.pose.m_step import weighted_kabsch

_MATCH_FRACTION = 0.25  # minimal sets are drawn from this best fraction of descriptor matches
_MIN_EDGE_FRACTION = 0.2  # a minimal set's edges: at least this fraction of the template's extent
_EDGE_TOLERANCE = 0.1  # relative disagreement allowed between template and observation edge lengths
_DRAWS_PER_HYPOTHESIS = 20  # minimal sets drawn per hypothesis wanted, before giving up


def minimal_set_poses(problem: Problem, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Up to ``count`` poses ``T_camera_template`` solved by weighted Kabsch from three descriptor matches each.

    The sets are drawn with ``rng`` from the nearest-neighbour matches of the ``_MATCH_FRACTION`` of
    template vertices with the nearest descriptors; a set is kept only when its three template edges,
    each at least ``_MIN_EDGE_FRACTION`` of the template's extent, agree with the observation's within
    ``_EDGE_TOLERANCE``.
    """
    v, u = problem.points_template_m, problem.index.points_camera_m
    distances, nearest = problem.index.tree_descriptors.query(problem.descriptors_template)
    best = np.argsort(distances)[: max(3, int(_MATCH_FRACTION * len(v)))]
    draws = _DRAWS_PER_HYPOTHESIS * count
    sets = best[rng.random((draws, len(best))).argsort(axis=1)[:, :3]]  # (draws, 3), distinct per row
    a, b = v[sets], u[nearest[sets]]  # (draws, 3, 3)
    edges_a = np.linalg.norm(a - np.roll(a, 1, axis=1), axis=2)
    edges_b = np.linalg.norm(b - np.roll(b, 1, axis=1), axis=2)
    extent = np.linalg.norm(np.ptp(v, axis=0))
    valid = (edges_a.min(axis=1) >= _MIN_EDGE_FRACTION * extent) & (
        np.abs(edges_a - edges_b) <= _EDGE_TOLERANCE * edges_a
    ).all(axis=1)
    chosen = np.flatnonzero(valid)[:count]
    return list(weighted_kabsch(a[chosen], b[chosen], np.ones((len(chosen), 3))))


def _principal_frame(points_template_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centroid (3,) of template vertices (M, 3) metres and their principal axes (3, 3) as rows,
    largest spread first, made right-handed."""
    centre = points_template_m.mean(axis=0)
    _, _, axes = np.linalg.svd(points_template_m - centre, full_matrices=False)
    axes[2] *= np.sign(np.linalg.det(axes))
    return centre, axes


def principal_turns(points_template_m: np.ndarray, turns: str) -> list[np.ndarray]:
    """The rigid transforms (4, 4) of the template frame that turn the template vertices (M, 3) metres
    about their centroid by the rotations of ``turns``, the identity first.

    ``"none"``: the identity alone. ``"half_turns"``: also 180 deg about each principal axis (largest
    spread first). ``"rotation_group"``: the 24 rotations that map the principal axes onto
    themselves or their opposites (the rotation group of a cube aligned with them): every way of
    laying a shoe's length, width and height along one another's lines. ``"length_axis"``: the 8 of
    those that keep the first axis (a shoe's length) on its line: rolled about it by quarter turns,
    each also end for end (the half-turns about the other two axes and the two diagonals between them).
    """
    if turns not in HYPOTHESIS_TURNS:
        raise ValueError(f"turns: expected one of {', '.join(HYPOTHESIS_TURNS)}, got {turns!r}")
    centre, axes = _principal_frame(points_template_m)
    if turns == "none":
        rotations_principal = np.eye(3)[None]
    elif turns == "half_turns":
        rotations_principal = np.stack([np.eye(3), *(2.0 * np.outer(e, e) - np.eye(3) for e in np.eye(3))])
    else:
        group = Rotation.create_group("O").as_matrix()
        rotations_principal = group[np.argsort([np.linalg.norm(R - np.eye(3)) for R in group], kind="stable")]
        if turns == "length_axis":
            rotations_principal = rotations_principal[np.isclose(np.abs(rotations_principal[:, 0, 0]), 1.0)]
    rotations = axes.T @ rotations_principal @ axes  # each (3, 3): from the principal frame to the template's
    return [make_transform(R, centre - R @ centre) for R in rotations]


def _descriptor_fitness(
    problem: Problem, poses: list[np.ndarray], scales: list[float], cfg: RegistrationConfig
) -> np.ndarray:
    """The hypotheses' scores (P,) at ``poses`` (P of (4, 4)) and template ``scales`` (P): over
    template vertices within ``cfg.score.inlier_distance_m`` of their nearest observation point, the
    sum
    of the descriptor kernels of those nearest pairs (one KD-tree query for all poses)."""
    points = np.concatenate([transform_points(T, problem.at_scale(s).points_template_m) for T, s in zip(poses, scales)])
    distances, nearest = problem.index.tree_points.query(points, distance_upper_bound=cfg.score.inlier_distance_m)
    near = np.isfinite(distances)
    descriptors_template = np.tile(problem.descriptors_template, (len(poses), 1))
    difference = descriptors_template[near] - problem.index.descriptors_camera[nearest[near]]
    kernel = np.zeros(len(points))
    kernel[near] = np.exp(-0.5 * np.einsum("ij,ij->i", difference, difference) / cfg.multilink.sigma_descriptor**2)
    return kernel.reshape(len(poses), -1).sum(axis=1)


def hypothesis_scores(
    problem: Problem, poses: list[np.ndarray], scales: list[float], cfg: RegistrationConfig
) -> np.ndarray:
    """The scores (P,) of poses (P of (4, 4)) at template ``scales`` (P) by ``cfg.hypotheses.score``:
    ``"descriptor"`` (:func:`_descriptor_fitness`), or ``"fitness"``, the fraction of template vertices
    within ``cfg.score.inlier_distance_m`` (:mod:`shoepose.pose.fitness`: geometry alone, for descriptors too
    ambiguous to rank poses by)."""
    if cfg.hypotheses.score == "descriptor":
        return _descriptor_fitness(problem, poses, scales, cfg)
    tree, distance_m = problem.index.tree_points, cfg.score.inlier_distance_m
    return np.array(
        [fitness(problem.at_scale(s).points_template_m, T, tree, distance_m) for T, s in zip(poses, scales)]
    )
