"""Distractors: non-shoe objects in the training scenes, for Mask R-CNN to learn to leave alone.

Domain randomisation's distractors (Tobin et al. 2017; Tremblay et al. 2018): procedural shapes of
random proportions, sizes and colours, dropped among the shoes of a training scene and never
annotated, so the network sees things that are neither table nor shoe (boxes, balls, cans, cones,
rings, and open shells such as a bowl or a chair's seat). Meshes are in metres in their own frame,
centred at their bounding box; a shell is one-sided (the renderer shades its inside from its
geometric normal).
"""

from __future__ import annotations

import colorsys

import numpy as np
import open3d as o3d

from shoepose.geometry.mesh import ObjectMesh
from shoepose.synth.textures import TEXTURES

SHAPES = ("box", "ellipsoid", "cylinder", "cone", "torus", "shell")
SIZE_RANGE_M = (0.04, 0.35)  # the longest side of a distractor
ASPECT_RANGE = (0.2, 1.0)  # each other side, as a share of the longest
SHELL_DEPTH_RANGE = (0.3, 0.8)  # a shell keeps the lower part of an ellipsoid: this share of its height


def _unit_shape(shape: str, rng: np.random.Generator) -> o3d.geometry.TriangleMesh:
    """The shape with sides of about 1 (to be scaled), fine enough for per-vertex colour patterns."""
    if shape == "box":
        return o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0).subdivide_midpoint(number_of_iterations=3)
    if shape == "ellipsoid":
        return o3d.geometry.TriangleMesh.create_sphere(radius=0.5, resolution=16)
    if shape == "cylinder":
        return o3d.geometry.TriangleMesh.create_cylinder(radius=0.5, height=1.0, resolution=24, split=6)
    if shape == "cone":
        return o3d.geometry.TriangleMesh.create_cone(radius=0.5, height=1.0, resolution=24, split=6)
    if shape == "torus":
        return o3d.geometry.TriangleMesh.create_torus(
            torus_radius=0.5, tube_radius=float(rng.uniform(0.1, 0.3)), radial_resolution=24, tubular_resolution=10
        )
    if shape == "shell":
        sphere = o3d.geometry.TriangleMesh.create_sphere(radius=0.5, resolution=20)
        vertices = np.asarray(sphere.vertices)
        rim_z = -0.5 + float(rng.uniform(*SHELL_DEPTH_RANGE))
        below = np.all(vertices[np.asarray(sphere.triangles)][:, :, 2] <= rim_z, axis=1)
        sphere.triangles = o3d.utility.Vector3iVector(np.asarray(sphere.triangles)[below])
        return sphere.remove_unreferenced_vertices()
    raise ValueError(f"shape: expected one of {', '.join(SHAPES)}, got {shape!r}")


def _random_colors(vertices_m: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(V, 3) sRGB vertex colours: one of the table textures, laid over a random plane through the object."""
    kind = str(rng.choice(sorted(TEXTURES)))
    color_a = np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.9), rng.uniform(0.15, 0.95)))
    color_b = np.array(colorsys.hsv_to_rgb(rng.uniform(), rng.uniform(0.0, 0.9), rng.uniform(0.15, 0.95)))
    plane, _ = np.linalg.qr(rng.normal(size=(3, 2)))  # two orthonormal directions
    scale_m = float(rng.uniform(0.01, 0.08))
    return TEXTURES[kind](vertices_m @ plane, color_a, color_b, scale_m, int(rng.integers(2**31)))


def random_distractor(rng: np.random.Generator) -> ObjectMesh:
    """A distractor of a random shape (:data:`SHAPES`): :func:`distractor_mesh`."""
    return distractor_mesh(str(rng.choice(SHAPES)), rng)


def distractor_mesh(shape: str, rng: np.random.Generator) -> ObjectMesh:
    """A ``shape`` (one of :data:`SHAPES`) of random size, proportions, orientation and colour.

    The longest side is uniform in :data:`SIZE_RANGE_M`, the others a share of it in
    :data:`ASPECT_RANGE`; the shape is turned at random, so it may rest on any side.
    """
    mesh = _unit_shape(shape, rng)
    longest = rng.uniform(*SIZE_RANGE_M)
    sides = longest * np.array([1.0, *rng.uniform(*ASPECT_RANGE, size=2)])
    vertices = np.asarray(mesh.vertices) * rng.permutation(sides)
    rotation, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    rotation[:, 0] *= np.sign(np.linalg.det(rotation))  # a turn, not a mirror: faces stay outward
    vertices = vertices @ rotation.T
    triangles = np.asarray(mesh.triangles, dtype=np.int64)
    return ObjectMesh(vertices, triangles, _random_colors(vertices, rng)).recentred()
