"""Cameras and rigid transforms: round trips and conventions."""

import numpy as np
import pytest

from shoepose.geometry.camera import (
    PinholeCamera,
    backproject,
    camera_rays,
    depth_to_points,
    project,
    project_to_pixels,
)
from shoepose.geometry.transforms import (
    axis_angle_to_matrix,
    invert_transform,
    look_at,
    make_transform,
    matrix_to_quaternion,
    quaternion_to_matrix,
    rotation_angle_deg,
    scale_about,
    transform_points,
)

CAMERA = PinholeCamera(width=640, height=480, fx=525.0, fy=530.0, cx=319.5, cy=239.5)


def random_transform(rng: np.random.Generator) -> np.ndarray:
    R = axis_angle_to_matrix(rng.normal(size=3), rng.uniform(-np.pi, np.pi))
    return make_transform(R, rng.normal(size=3))


def test_project_backproject_round_trip():
    rng = np.random.default_rng(0)
    points = np.column_stack([rng.uniform(-0.5, 0.5, 100), rng.uniform(-0.4, 0.4, 100), rng.uniform(0.3, 3.0, 100)])
    uv, z = project(CAMERA, points)
    np.testing.assert_allclose(backproject(CAMERA, uv, z), points, atol=1e-12)


def test_principal_point_is_pixel_centre_convention():
    uv, _ = project(CAMERA, np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(uv, [[319.5, 239.5]])
    rays = camera_rays(CAMERA)
    assert rays.shape == (480, 640, 3)
    np.testing.assert_allclose(rays[0, 0], [-319.5 / 525.0, -239.5 / 530.0, 1.0])


def test_points_behind_camera_do_not_project():
    uv, _ = project(CAMERA, np.array([[0.1, 0.1, -1.0]]))
    assert np.isnan(uv).all()


def test_project_to_pixels_rounds_and_flags_points_outside_the_image():
    """The nearest pixel of each point; behind the camera, left of column 0 and below the last row are
    not inside (CAMERA: 640 x 480, principal point (319.5, 239.5), fx 525, fy 530)."""
    points = np.array([
        [0.0, 0.0, 1.0],  # (319.5, 239.5): rounds to the even neighbour, (320, 240)
        [0.1, -0.05, 0.5],  # (424.5, 186.5) -> (424, 186)
        [0.1, 0.1, -1.0],  # behind the camera
        [-0.7, 0.0, 1.0],  # u = -48
        [0.0, 0.46, 1.0],  # v = 483.3
    ])  # fmt: skip
    pixels, z, inside = project_to_pixels(CAMERA, points)
    assert pixels.dtype == np.int64
    np.testing.assert_array_equal(inside, [True, True, False, False, False])
    np.testing.assert_array_equal(pixels, [[320, 240], [424, 186], [0, 0], [0, 0], [0, 0]])
    np.testing.assert_allclose(z, points[:, 2])


def test_depth_to_points_skips_invalid_depth():
    depth = np.full((480, 640), 1.5, dtype=np.float32)
    depth[0, 0] = 0.0
    depth[1, 1] = np.nan
    points, uv = depth_to_points(CAMERA, depth)
    assert len(points) == 480 * 640 - 2
    np.testing.assert_allclose(points[:, 2], 1.5)
    with pytest.raises(ValueError, match=r"\(480, 640\)"):
        depth_to_points(CAMERA, depth[:10])


def test_scaled_camera_keeps_pixel_centres():
    small = CAMERA.scaled(0.5)
    assert (small.width, small.height) == (320, 240)
    point = np.array([[0.2, -0.1, 1.3]])
    uv_full, _ = project(CAMERA, point)
    uv_small, _ = project(small, point)
    np.testing.assert_allclose((uv_small + 0.5) * 2 - 0.5, uv_full)


def test_transform_composition_and_inversion():
    rng = np.random.default_rng(1)
    T_a_b, T_b_c = random_transform(rng), random_transform(rng)
    points_c = rng.normal(size=(20, 3))
    T_a_c = T_a_b @ T_b_c
    np.testing.assert_allclose(
        transform_points(T_a_c, points_c), transform_points(T_a_b, transform_points(T_b_c, points_c))
    )
    np.testing.assert_allclose(invert_transform(T_a_b) @ T_a_b, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(invert_transform(T_a_b), np.linalg.inv(T_a_b), atol=1e-12)


def test_quaternion_round_trip_and_order():
    rng = np.random.default_rng(2)
    for _ in range(50):
        R = random_transform(rng)[:3, :3]
        q = matrix_to_quaternion(R)
        assert q[0] >= 0
        np.testing.assert_allclose(quaternion_to_matrix(q), R, atol=1e-12)
    # 90 degrees about z, (w, x, y, z) order
    q = np.array([np.cos(np.pi / 4), 0.0, 0.0, np.sin(np.pi / 4)])
    np.testing.assert_allclose(quaternion_to_matrix(q) @ [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], atol=1e-12)


def test_look_at_is_opencv_frame():
    T_world_camera = look_at([1.0, 0.0, 0.5], [0.0, 0.0, 0.0])
    target_camera = transform_points(invert_transform(T_world_camera), np.zeros((1, 3)))
    np.testing.assert_allclose(target_camera[0, :2], 0.0, atol=1e-12)
    assert target_camera[0, 2] > 0
    # world up (+z) appears upwards in the image, i.e. towards negative camera y
    up_camera = T_world_camera[:3, :3].T @ np.array([0.0, 0.0, 1.0])
    assert up_camera[1] < 0
    assert rotation_angle_deg(T_world_camera[:3, :3], T_world_camera[:3, :3]) == pytest.approx(0.0, abs=1e-6)


def test_bad_shapes_name_the_argument():
    with pytest.raises(ValueError, match=r"T_a_b: expected shape \(4x4\), got \(3, 3\)"):
        invert_transform(np.eye(3))
    with pytest.raises(ValueError, match="points_camera_m"):
        project(CAMERA, np.zeros((3,)))


def test_scale_about_keeps_the_centre_and_scales_offsets():
    points = np.array([[1.0, 2.0, 3.0], [0.5, 0.5, 0.5]])
    centre = np.array([0.5, 0.5, 0.5])
    np.testing.assert_allclose(scale_about(points, centre, 2.0), [[1.5, 3.5, 5.5], [0.5, 0.5, 0.5]])
    with pytest.raises(ValueError, match=r"points_m: expected shape \(Nx3\), got \(3,\)"):
        scale_about(np.zeros(3), centre, 1.0)
    with pytest.raises(ValueError, match=r"centre_m: expected shape \(3\), got \(2,\)"):
        scale_about(points, np.zeros(2), 1.0)
    with pytest.raises(ValueError, match=r"scale: expected a factor > 0, got 0\.0"):
        scale_about(points, centre, 0.0)
