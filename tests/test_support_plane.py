"""The support plane: found on a synthetic table with an object on it and on real PrimeSense frames,
refused where no plane dominates, and taken out of the depth that masks are observed in."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from shoepose.config import compose
from shoepose.geometry.camera import PinholeCamera, depth_to_points
from shoepose.geometry.support_plane import dominant_plane, support_plane_pixels
from shoepose.io.images import read_depth_m
from shoepose.io.redwood import read_open3d_intrinsics, read_trajectory_log
from shoepose.pose.observation import without_support_plane

CAMERA = PinholeCamera(width=160, height=120, fx=150.0, fy=150.0, cx=79.5, cy=59.5)
REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"


def table_depth_m(normal: np.ndarray, offset_m: float) -> np.ndarray:
    """(H, W) z-depth of the plane normal . p + offset = 0 seen by CAMERA (every ray hits it)."""
    u, v = np.meshgrid(np.arange(CAMERA.width), np.arange(CAMERA.height))
    rays = np.stack([(u - CAMERA.cx) / CAMERA.fx, (v - CAMERA.cy) / CAMERA.fy, np.ones(u.shape)], axis=-1)
    return -offset_m / (rays @ normal)


@pytest.fixture
def table_with_box():
    """A table tilted 30 deg towards the camera, 0.8 m away, with a 4 cm high box on it, 1 mm noise,
    and a strip of NaN (no reading)."""
    normal = np.array([0.0, -np.sin(np.radians(30)), -np.cos(np.radians(30))])
    depth = table_depth_m(normal, 0.8)
    box = np.zeros(depth.shape, bool)
    box[40:70, 60:100] = True
    depth[box] = table_depth_m(normal, 0.8 - 0.04)[box]
    depth += np.random.default_rng(0).normal(0.0, 0.001, depth.shape)
    depth[:, :5] = np.nan
    return depth, box, normal


def test_dominant_plane_is_the_table(table_with_box):
    depth, box, normal = table_with_box
    points, _ = depth_to_points(CAMERA, depth)
    found_normal, offset_m, near = dominant_plane(points, 0.01, seed=0)
    fraction = near.mean()
    sign = np.sign(found_normal @ normal)
    assert np.degrees(np.arccos(min(1.0, sign * found_normal @ normal))) < 1.0
    assert sign * offset_m == pytest.approx(0.8, abs=0.003)
    valid = np.isfinite(depth)
    assert fraction == pytest.approx((valid & ~box).sum() / valid.sum(), abs=0.01)


def test_support_plane_pixels_keep_the_object(table_with_box):
    depth, box, _ = table_with_box
    on_plane = support_plane_pixels(CAMERA, depth, 0.01, 0.2, seed=0)
    valid = np.isfinite(depth)
    assert not on_plane[box].any()
    assert not on_plane[~valid].any()
    assert on_plane[valid & ~box].mean() > 0.99
    np.testing.assert_array_equal(on_plane, support_plane_pixels(CAMERA, depth, 0.01, 0.2, seed=0))


def test_no_dominant_plane_removes_nothing():
    depth = np.random.default_rng(1).uniform(0.5, 1.5, (CAMERA.height, CAMERA.width))  # points in a volume
    assert not support_plane_pixels(CAMERA, depth, 0.01, 0.2, seed=0).any()
    assert support_plane_pixels(CAMERA, depth, 0.01, 0.0, seed=0).any()  # the best plane, however poor
    empty = np.zeros((CAMERA.height, CAMERA.width))
    assert not support_plane_pixels(CAMERA, empty, 0.01, 0.2, seed=0).any()


def test_bad_arguments():
    points = np.zeros((10, 3))
    with pytest.raises(ValueError, match=r"points_camera_m: expected shape \(N, 3\)"):
        dominant_plane(points[:, :2], 0.01, seed=0)
    with pytest.raises(ValueError, match="distance_m"):
        dominant_plane(points, 0.0, seed=0)
    with pytest.raises(ValueError, match="min_fraction"):
        support_plane_pixels(CAMERA, np.ones((CAMERA.height, CAMERA.width)), 0.01, 1.5, seed=0)


def test_without_support_plane_follows_the_config(table_with_box):
    depth, box, _ = table_with_box
    cfg = compose(["profile=ci"]).registration.oracle
    before = depth.copy()
    observed = without_support_plane(CAMERA, depth, cfg)
    np.testing.assert_array_equal(depth, before)  # a copy: the caller's depth is untouched
    valid = np.isfinite(depth)
    assert (observed[box] == depth[box]).all()
    assert (observed[valid & ~box] == 0).mean() > 0.99
    kept_plane = dataclasses.replace(cfg.observation, support_plane_distance_m=0.0)
    kept = without_support_plane(CAMERA, depth, dataclasses.replace(cfg, observation=kept_plane))
    assert kept is depth


def test_real_frames_agree_on_the_plane():
    """The dominant plane of each of the 5 PrimeSense frames, taken to the world frame by the
    trajectory, is the same plane (measured: normals within 0.5 deg, offsets within 1.7 cm)."""
    rgbd, intrinsics = REALDATA / "RGBD", REALDATA / "camera_primesense.json"
    if not rgbd.is_dir() or not intrinsics.is_file():
        pytest.skip(f"real RGB-D test data not found: {rgbd} and {intrinsics}")
    camera = read_open3d_intrinsics(intrinsics)
    planes_world = []
    for i, T_world_camera in enumerate(read_trajectory_log(rgbd / "trajectory.log")):
        depth = read_depth_m(rgbd / "depth" / f"{i:05d}.png")
        points, _ = depth_to_points(camera, depth)
        normal, offset_m, near = dominant_plane(points, 0.01, seed=0)
        assert 0.2 < near.mean() < 0.35  # measured: 0.23-0.26 of the valid pixels
        normal_world = T_world_camera[:3, :3] @ normal
        offset_world_m = offset_m - normal_world @ T_world_camera[:3, 3]
        sign = np.sign(offset_world_m)
        planes_world.append((sign * normal_world, sign * offset_world_m))
    normals = np.array([n for n, _ in planes_world])
    offsets = np.array([d for _, d in planes_world])
    angles_deg = np.degrees(np.arccos(np.clip(normals @ normals[0], -1.0, 1.0)))
    assert angles_deg.max() < 1.5
    assert np.ptp(offsets) < 0.03
