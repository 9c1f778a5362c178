"""Real PrimeSense captures (Open3D test data in ../shared/realdata): our camera convention, depth
scale and pose handling must reproduce the multi-view agreement measured on them."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from shoepose.errors import DataFileError
from shoepose.geometry.reprojection import reprojection_depth_error
from shoepose.io.don import read_don_scene
from shoepose.io.redwood import read_open3d_intrinsics, read_trajectory_log, redwood_to_don

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
RGBD = REALDATA / "RGBD"
INTRINSICS = REALDATA / "camera_primesense.json"


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    if not RGBD.is_dir() or not INTRINSICS.is_file():
        pytest.skip(f"real RGB-D test data not found: {RGBD} and {INTRINSICS}")
    scene_dir = redwood_to_don(RGBD, INTRINSICS, tmp_path_factory.mktemp("realdata") / "scene")
    return read_don_scene(scene_dir)


def test_open3d_intrinsics():
    if not INTRINSICS.is_file():
        pytest.skip(f"real camera intrinsics not found: {INTRINSICS}")
    camera = read_open3d_intrinsics(INTRINSICS)
    assert (camera.width, camera.height) == (640, 480)
    assert (camera.fx, camera.fy, camera.cx, camera.cy) == (525.0, 525.0, 319.5, 239.5)


def test_conversion_keeps_frames_and_poses(scene):
    assert list(scene.frames) == [0, 1, 2, 3, 4]
    for frame, T in zip(scene.frames.values(), read_trajectory_log(RGBD / "trajectory.log")):
        np.testing.assert_allclose(frame.T_world_camera, T, atol=1e-9)
    depth = scene.depth_m(0)
    assert depth.shape == (480, 640)
    valid = depth[depth > 0]
    assert 0.9 < valid.min() and valid.max() < 2.8  # the README's 0.95 m to 2.7 m


def test_reprojection_frame0_into_frame4(scene):
    first, last = scene.frames[0], scene.frames[4]
    errors = reprojection_depth_error(
        scene.camera, scene.depth_m(0), first.T_world_camera, scene.camera, scene.depth_m(4), last.T_world_camera
    )
    assert errors.size > 100_000
    assert np.median(errors) < 0.008  # measured: about 5 mm
    assert np.percentile(errors, 90) < 0.025  # measured: about 16 mm


def test_identity_pose_disagrees(scene):
    identity = np.eye(4)
    depth_0, depth_4 = scene.depth_m(0), scene.depth_m(4)
    errors = reprojection_depth_error(scene.camera, depth_0, identity, scene.camera, depth_4, identity)
    assert np.median(errors) > 0.025  # measured: about 40 mm


def test_malformed_trajectory_names_line(tmp_path):
    log = tmp_path / "trajectory.log"
    log.write_text("0 0 1\n1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n1 1 2\n1 0 0 0\n0 1 0\n")
    with pytest.raises(DataFileError, match="trajectory.log: line 8: expected a matrix row of four numbers"):
        read_trajectory_log(log)
    log.write_text("0 0 1\n1 0 0 0\n0 1 0 0\n")
    with pytest.raises(DataFileError, match="line 1: expected 4 matrix rows"):
        read_trajectory_log(log)
