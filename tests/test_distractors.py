"""Distractor meshes: every shape, its size, its orientation and its colours."""

import numpy as np
import pytest

from shoepose.synth.distractors import ASPECT_RANGE, SHAPES, SIZE_RANGE_M, distractor_mesh, random_distractor

CLOSED = [shape for shape in SHAPES if shape != "shell"]


def _signed_volume_m3(vertices: np.ndarray, triangles: np.ndarray) -> float:
    p0, p1, p2 = (vertices[triangles[:, k]] for k in range(3))
    return float(np.einsum("ij,ij->i", p0, np.cross(p1, p2)).sum() / 6.0)


def _boundary_edges(triangles: np.ndarray) -> int:
    edges = np.sort(np.concatenate([triangles[:, [0, 1]], triangles[:, [1, 2]], triangles[:, [2, 0]]]), axis=1)
    _, counts = np.unique(edges, axis=0, return_counts=True)
    return int((counts == 1).sum())


@pytest.mark.parametrize("shape", SHAPES)
def test_each_shape_is_a_centred_coloured_mesh_of_the_size_range(shape):
    for seed in range(5):
        mesh = distractor_mesh(shape, np.random.default_rng(seed))
        extent = mesh.aabb_max_m - mesh.aabb_min_m
        np.testing.assert_allclose(mesh.aabb_min_m + mesh.aabb_max_m, 0.0, atol=1e-9)
        # turned, the bounding box grows by at most sqrt(3) over the longest side
        assert SIZE_RANGE_M[0] * ASPECT_RANGE[0] <= extent.max() <= SIZE_RANGE_M[1] * np.sqrt(3)
        assert len(mesh.triangles) >= 100
        assert mesh.vertex_colors.min() >= 0.0 and mesh.vertex_colors.max() <= 1.0


@pytest.mark.parametrize("shape", CLOSED)
def test_closed_shapes_stay_closed_and_face_outwards(shape):
    for seed in range(5):
        mesh = distractor_mesh(shape, np.random.default_rng(seed))
        assert _boundary_edges(mesh.triangles) == 0
        assert _signed_volume_m3(mesh.vertices_m, mesh.triangles) > 0, "a mirrored turn would face the mesh inwards"


def test_a_shell_is_open():
    mesh = distractor_mesh("shell", np.random.default_rng(0))
    assert _boundary_edges(mesh.triangles) > 0


def test_distractors_vary_in_shape_and_colour():
    rng = np.random.default_rng(0)
    meshes = [random_distractor(rng) for _ in range(20)]
    assert len({len(m.triangles) for m in meshes}) > 5
    assert np.ptp([m.vertex_colors.mean(axis=0) for m in meshes], axis=0).min() > 0.2


def test_an_unknown_shape_is_refused():
    with pytest.raises(ValueError, match="shape: expected one of box.*got 'sofa'"):
        distractor_mesh("sofa", np.random.default_rng(0))
