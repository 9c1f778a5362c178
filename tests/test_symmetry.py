"""Symmetries found on boxes, a cylinder and the shoes, and the symmetry-aware pose errors."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from shoepose.config import compose
from shoepose.evaluation.pose_errors import (
    mspd_px,
    mssd_m,
    rotation_error_deg,
    symmetric_rotation_translation_errors,
)
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.symmetry import Symmetries, find_symmetries
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform
from shoepose.io.models import models_info
from shoepose.synth.objects import make_objects

TOLERANCE = dict(distance_fraction=0.01, colour_tolerance=0.1)


def closed_box(size_m, colour=(0.6, 0.4, 0.2)) -> ObjectMesh:
    """A closed box of 8 vertices and 12 outward triangles, centred at the origin."""
    corners = np.array([(x, y, z) for x in (-0.5, 0.5) for y in (-0.5, 0.5) for z in (-0.5, 0.5)]) * size_m
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    triangles = np.array([t for a, b, c, d in quads for t in ((a, b, c), (a, c, d))])
    return ObjectMesh(corners, triangles, np.tile(colour, (8, 1)).astype(float))


def cylinder(radius_m: float, height_m: float, segments: int = 64) -> ObjectMesh:
    """A closed cylinder about z, centred at the origin."""
    angles = 2 * np.pi * np.arange(segments) / segments
    ring = np.column_stack([radius_m * np.cos(angles), radius_m * np.sin(angles)])
    vertices = np.vstack(
        [np.column_stack([ring, np.full(segments, z)]) for z in (-height_m / 2, height_m / 2)]
        + [[[0, 0, -height_m / 2], [0, 0, height_m / 2]]]
    )
    bottom, top = 2 * segments, 2 * segments + 1
    triangles = []
    for i in range(segments):
        j = (i + 1) % segments
        triangles += [
            (i, j, segments + j),
            (i, segments + j, segments + i),
            (bottom, j, i),
            (top, segments + i, segments + j),
        ]
    return ObjectMesh(vertices, np.array(triangles), np.full((len(vertices), 3), 0.5))


def found(mesh: ObjectMesh) -> Symmetries:
    return find_symmetries(mesh, models_info(mesh)["diameter"] / 1000.0, **TOLERANCE)


def test_a_box_of_three_side_lengths_has_the_three_half_turns():
    symmetries = found(closed_box(np.array([0.3, 0.2, 0.1])))
    assert len(symmetries.continuous) == 0 and len(symmetries.discrete) == 3
    angles = sorted(rotation_error_deg(np.eye(4), S) for S in symmetries.discrete)
    assert angles == pytest.approx([180.0, 180.0, 180.0])
    assert np.allclose(symmetries.discrete[:, :3, 3], 0.0)


def test_a_square_box_has_the_eight_turns_of_a_square_and_a_cube_the_24():
    assert len(found(closed_box(np.array([0.2, 0.2, 0.1]))).discrete) == 7
    assert len(found(closed_box(np.array([0.2, 0.2, 0.2]))).discrete) == 23


def test_colour_breaks_a_symmetry():
    box = closed_box(np.array([0.3, 0.2, 0.1]))
    colours = np.where(box.vertices_m[:, [0]] > 0, [0.9, 0.1, 0.1], [0.1, 0.1, 0.9])  # toe end red
    symmetries = found(dataclasses.replace(box, vertex_colors=colours))
    assert len(symmetries.discrete) == 1  # only the half turn about x keeps the toe end where it was
    np.testing.assert_allclose(symmetries.discrete[0][:3, :3] @ [1, 0, 0], [1, 0, 0], atol=1e-9)


def test_a_cylinder_is_continuous_about_its_axis_with_one_flip():
    symmetries = found(cylinder(0.05, 0.2))
    assert len(symmetries.continuous) == 1
    np.testing.assert_allclose(np.abs(symmetries.continuous[0, 0]), [0, 0, 1], atol=1e-9)
    assert len(symmetries.discrete) == 1
    np.testing.assert_allclose(symmetries.discrete[0][:3, :3] @ [0, 0, 1], [0, 0, -1], atol=1e-9)


def test_models_info_fields_round_trip_in_millimetres():
    symmetries = Symmetries(
        np.array([make_transform(axis_angle_to_matrix([1, 0, 0], np.pi), [0.0, 0.0, 0.01])]),
        np.array([[[0.0, 0.0, 1.0], [0.0, 0.02, 0.0]]]),
    )
    fields = json.loads(json.dumps(symmetries.to_models_info()))
    assert fields["symmetries_discrete"][0][11] == pytest.approx(10.0)  # t_z, mm
    assert fields["symmetries_continuous"][0]["offset"] == pytest.approx([0.0, 20.0, 0.0])
    back = Symmetries.from_models_info(fields)
    np.testing.assert_allclose(back.discrete, symmetries.discrete)
    np.testing.assert_allclose(back.continuous, symmetries.continuous)
    assert Symmetries.none().to_models_info() == {}
    with pytest.raises(ValueError, match="symmetries_discrete"):
        Symmetries.from_models_info({"symmetries_discrete": [[1, 2, 3]]})


def test_a_half_turn_of_a_box_is_no_error_when_symmetry_aware():
    box = closed_box(np.array([0.3, 0.2, 0.1]))
    symmetries = found(box)
    T_gt = make_transform(axis_angle_to_matrix([0.2, 0.5, 1.0], 0.7), [0.05, -0.02, 0.6])
    T_est = T_gt @ make_transform(axis_angle_to_matrix([0, 0, 1], np.pi + np.radians(3)), [0.0, 0.0, 0.004])
    assert rotation_error_deg(T_est, T_gt) == pytest.approx(177.0)
    degrees, centimetres = symmetric_rotation_translation_errors(T_est, T_gt, symmetries)
    assert degrees == pytest.approx(3.0) and centimetres == pytest.approx(0.4)
    points = box.vertices_m
    assert mssd_m(T_est, T_gt, points, symmetries) < 0.02 < mssd_m(T_est, T_gt, points, Symmetries.none())
    camera = PinholeCamera(320, 240, 300.0, 300.0, 159.5, 119.5)
    assert (
        mspd_px(T_est, T_gt, points, symmetries, camera) < 10 < mspd_px(T_est, T_gt, points, Symmetries.none(), camera)
    )
    turned = T_gt @ make_transform(axis_angle_to_matrix([0, 0, 1], np.radians(40)), np.zeros(3))
    continuous = Symmetries(np.zeros((0, 4, 4)), np.array([[[0.0, 0.0, 1.0], [0.0, 0.0, 0.0]]]))
    assert symmetric_rotation_translation_errors(turned, T_gt, continuous)[0] < 0.3


def test_the_shoes_have_no_symmetry(tmp_path):
    make_objects(compose(["profile=ci"]).objects, tmp_path / "models", tmp_path / "models_info.json")
    info = json.loads((tmp_path / "models_info.json").read_text())
    assert all("symmetries_discrete" not in e and "symmetries_continuous" not in e for e in info.values())
