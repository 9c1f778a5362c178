"""Registration: twists, the observation, the fast E-step, feature ICP, multi-link and refinement.

Synthetic instances: procedural shoe 0 of the ci profile (4 mm voxels), sampled area-uniformly with
Open3D. A point's descriptor is its object-frame position normalised to [0, 1] over the shoe's box
(a smooth, class-consistent descriptor, as DON learns); observations get 0.03 descriptor noise,
2 mm point noise, a half-space crop and uniform clutter with uniformly random descriptors.
The real-scan test uses ../shared/realdata/Feature/cloud_bin_0.pcd (an indoor scan fragment).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from scipy.linalg import expm
from scipy.spatial import cKDTree

import shoepose.pose.multilink as multilink_module
import shoepose.pose.registration as registration_module
from shoepose.config import compose
from shoepose.errors import ConfigError
from shoepose.geometry.camera import PinholeCamera, project_to_pixels
from shoepose.geometry.transforms import (
    axis_angle_to_matrix,
    make_transform,
    rotate_vectors,
    rotation_angle_deg,
    scale_about,
    transform_points,
)
from shoepose.geometry.twist import cross, hat, transform_to_twist, twist_to_transform
from shoepose.pose.e_step import make_problem
from shoepose.pose.feature_icp import feature_icp, point_to_point_cost, point_to_point_step
from shoepose.pose.fitness import fitness
from shoepose.pose.hypotheses import principal_turns
from shoepose.pose.kernel_sums import index_observation, kernel_sums_brute_force, kernel_sums_truncated
from shoepose.pose.m_step import point_to_plane_step, weighted_kabsch
from shoepose.pose.multilink import NoCorrespondences, multilink
from shoepose.pose.observation import build_observation, facing_camera, observation_from_points, voxel_average
from shoepose.pose.pipeline import registration_for_source
from shoepose.pose.refine import geometric_filterreg, refine
from shoepose.pose.registration import Template, register, register_templates, subsample_template
from shoepose.pose.turn_check import DepthView, view_score
from shoepose.synth.shoes import generate_shoe

SCAN = Path(__file__).resolve().parents[1].parent / "shared" / "realdata" / "Feature" / "cloud_bin_0.pcd"
CAMERA = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


@pytest.fixture(scope="module")
def cfg():
    """The oracle's registration settings."""
    return compose(["profile=ci"]).registration.oracle


@pytest.fixture(scope="module")
def don_cfg():
    """DON's registration settings."""
    return compose(["profile=ci"]).registration.don


@pytest.fixture(scope="module")
def shoe() -> o3d.geometry.TriangleMesh:
    mesh = generate_shoe(0, compose(["profile=ci"]).objects.procedural)
    vertices, triangles = o3d.utility.Vector3dVector(mesh.vertices_m), o3d.utility.Vector3iVector(mesh.triangles)
    surface = o3d.geometry.TriangleMesh(vertices, triangles)
    surface.compute_triangle_normals()
    return surface


def shoe_samples(shoe: o3d.geometry.TriangleMesh, count: int, seed: int):
    """Points (count, 3), outward normals and [0, 1]-normalised-position descriptors (count, 3)."""
    o3d.utility.random.seed(seed)
    cloud = shoe.sample_points_uniformly(count, use_triangle_normal=True)
    points = np.asarray(cloud.points)
    low, high = shoe.get_min_bound(), shoe.get_max_bound()
    return points, np.asarray(cloud.normals), (points - low) / (high - low)


@pytest.fixture(scope="module")
def template(shoe, cfg) -> Template:
    return subsample_template(Template(*shoe_samples(shoe, 2000, 0)), cfg.template_points)


def known_pose(rng: np.random.Generator) -> np.ndarray:
    """``T_camera_template``: 30 to 60 deg about a random axis, 10 cm off a point 0.6 m ahead."""
    R = axis_angle_to_matrix(rng.normal(size=3), np.radians(rng.uniform(30, 60)))
    offset = rng.normal(size=3)
    return make_transform(R, np.array([0.0, 0.0, 0.6]) + 0.1 * offset / np.linalg.norm(offset))


def instance(shoe, T_camera_template, rng, seen_side_only: bool, crop_fraction: float, outlier_fraction: float):
    """Camera-frame points and descriptors of the shoe at ``T_camera_template``: the side the camera
    sees (hidden-point removal) or, without ``seen_side_only``, all of it; ``crop_fraction`` of that
    cut by a random half-space, 2 mm noise, then ``outlier_fraction`` of uniform clutter."""
    points, _, descriptors = shoe_samples(shoe, 6000, int(rng.integers(2**31)))
    points = transform_points(T_camera_template, points)
    if seen_side_only:
        _, seen = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points)).hidden_point_removal(np.zeros(3), 100.0)
        points, descriptors = points[seen], descriptors[seen]
    offsets = (points - points.mean(axis=0)) @ rng.normal(size=3)
    kept = offsets >= np.quantile(offsets, crop_fraction)
    points = points[kept] + rng.normal(scale=0.002, size=(int(kept.sum()), 3))
    descriptors = descriptors[kept] + rng.normal(scale=0.03, size=(int(kept.sum()), 3))
    clutter = round(outlier_fraction / (1 - outlier_fraction) * len(points))
    low, high = points.min(axis=0) - 0.05, points.max(axis=0) + 0.05
    return np.vstack([points, rng.uniform(low, high, (clutter, 3))]), np.vstack([descriptors, rng.random((clutter, 3))])


def observe(points, descriptors, cfg):
    settings = cfg.observation
    return observation_from_points(
        points, descriptors, settings.voxel_size_m, settings.outlier_neighbours, settings.outlier_std_ratio,
        settings.normal_neighbours, settings.min_points,
    )  # fmt: skip


def pose_errors(T_estimate, T_true) -> tuple[float, float]:
    degrees = rotation_angle_deg(T_estimate[:3, :3], T_true[:3, :3])
    return degrees, float(np.linalg.norm(T_estimate[:3, 3] - T_true[:3, 3]))


# --------------------------------------------------------------------------- twists and steps


@pytest.mark.parametrize("angle_rad", [0.0, 1e-12, 1e-7, 1e-4, 0.3, 1.5, 3.0, np.pi - 1e-5, np.pi - 1e-9])
def test_twist_exp_and_log_invert_each_other(angle_rad):
    rng = np.random.default_rng(0)
    for _ in range(10):
        axis = rng.normal(size=3)
        xi = np.concatenate([angle_rad * axis / np.linalg.norm(axis), rng.normal(scale=0.3, size=3)])
        T = twist_to_transform(xi)
        generator = np.zeros((4, 4))
        generator[:3, :3], generator[:3, 3] = hat(xi[:3]), xi[3:]
        np.testing.assert_allclose(T, expm(generator), atol=1e-12)
        np.testing.assert_allclose(twist_to_transform(transform_to_twist(T)), T, atol=1e-12)
        if angle_rad < np.pi - 1e-6:  # at pi the axis sign is free; the transform test above covers it
            np.testing.assert_allclose(transform_to_twist(T), xi, atol=1e-9)
    stack = np.stack([xi, -xi, np.zeros(6)])
    np.testing.assert_array_equal(twist_to_transform(stack), [twist_to_transform(x) for x in stack])


def test_cross_is_numpys_and_hats():
    rng = np.random.default_rng(2)
    a, b = rng.normal(size=(2, 4, 50, 3))
    np.testing.assert_array_equal(cross(a, b), np.cross(a, b))  # bit for bit
    np.testing.assert_allclose(cross(a, b), (hat(a) @ b[..., None])[..., 0], atol=1e-12)


def test_twist_rejects_wrong_shapes():
    with pytest.raises(ValueError, match=r"xi: expected shape \(6,\) or \(K, 6\), got \(5,\)"):
        twist_to_transform(np.zeros(5))
    with pytest.raises(ValueError, match=r"T: expected shape \(4x4\), got \(3, 3\)"):
        transform_to_twist(np.eye(3))


def test_gauss_newton_steps_reduce_the_cost_and_reach_the_kabsch_optimum():
    rng = np.random.default_rng(1)
    points = rng.normal(scale=0.1, size=(200, 3))
    T_true = make_transform(axis_angle_to_matrix([1.0, 2.0, 0.5], 1.0), [0.1, -0.2, 0.6])
    targets = transform_points(T_true, points) + rng.normal(scale=0.01, size=(200, 3))  # a non-zero residual
    T = np.eye(4)
    costs = [point_to_point_cost(T, points, targets)]
    for _ in range(8):
        T = twist_to_transform(point_to_point_step(T, points, targets)) @ T
        costs.append(point_to_point_cost(T, points, targets))
    assert all(b < a for a, b in zip(costs, costs[1:]) if a - costs[-1] > 1e-12)
    kabsch = weighted_kabsch(points, targets, np.ones(200))
    np.testing.assert_allclose(T, kabsch, atol=1e-9)
    T_icp, iterations = feature_icp(points, points, targets, points, None, 30, 1e-10)  # descriptors = positions
    np.testing.assert_allclose(T_icp, kabsch, atol=1e-9)
    assert iterations < 30


@pytest.mark.parametrize("point_weight", [0.0, 0.3])
def test_point_to_plane_steps_reduce_the_cost(point_weight):
    rng = np.random.default_rng(2)
    points = rng.normal(scale=0.1, size=(300, 3))
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    T_true = make_transform(axis_angle_to_matrix([0.3, -1.0, 0.2], 0.2), [0.02, 0.01, -0.03])
    targets = transform_points(T_true, points)
    weights = rng.uniform(0.5, 1.0, 300)

    def cost(T):
        residuals = transform_points(T, points) - targets
        along_normals = np.einsum("ij,ij->i", normals @ T[:3, :3].T, residuals)
        return float(weights @ (along_normals**2 + point_weight * np.einsum("ij,ij->i", residuals, residuals)))

    T = np.eye(4)
    for _ in range(3):
        posed, normals_camera = transform_points(T, points), rotate_vectors(T, normals)
        step = point_to_plane_step(posed, normals_camera, targets, weights, point_weight)
        T_next = twist_to_transform(step) @ T
        assert cost(T_next) < cost(T)
        T = T_next
    assert pose_errors(T, T_true)[0] < 0.05


def test_point_to_plane_steps_with_a_scale_reduce_the_cost():
    """With the scale lever the step's seventh entry is the change of log scale; steps from the true
    size's 0.85 recover both the pose and the scale."""
    rng = np.random.default_rng(3)
    points = rng.normal(scale=0.1, size=(300, 3))
    normals = rng.normal(size=(300, 3))
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    centre, scale_true = np.array([0.01, -0.02, 0.03]), 1.2
    T_true = make_transform(axis_angle_to_matrix([0.3, -1.0, 0.2], 0.2), [0.02, 0.01, -0.03])
    targets = transform_points(T_true, scale_about(points, centre, scale_true))
    weights = rng.uniform(0.5, 1.0, 300)

    def cost(T, scale):
        residuals = transform_points(T, scale_about(points, centre, scale)) - targets
        along_normals = np.einsum("ij,ij->i", normals @ T[:3, :3].T, residuals)
        return float(weights @ (along_normals**2 + 0.3 * np.einsum("ij,ij->i", residuals, residuals)))

    T, scale = np.eye(4), 1.02
    for _ in range(4):
        scaled = scale_about(points, centre, scale)
        lever = rotate_vectors(T, scaled - centre)
        posed, normals_camera = transform_points(T, scaled), rotate_vectors(T, normals)
        step = point_to_plane_step(posed, normals_camera, targets, weights, 0.3, lever)
        assert step.shape == (7,)
        T_next, scale_next = twist_to_transform(step[:6]) @ T, scale * np.exp(step[6])
        assert cost(T_next, scale_next) < cost(T, scale)
        T, scale = T_next, scale_next
    assert pose_errors(T, T_true)[0] < 0.05 and abs(scale - scale_true) < 1e-3, (pose_errors(T, T_true), scale)


@pytest.mark.parametrize("with_scale", [False, True])
def test_point_to_plane_step_is_the_least_squares_solution_of_its_stacked_jacobian(with_scale):
    """Three problems side by side, some weights zero: each step is numpy's least-squares solution of
    the weighted plane rows ``[p x n, n(, n . lever)]`` and point rows ``[-hat(p), I(, lever)]``; a
    shape that does not match the weights is refused."""
    rng = np.random.default_rng(5)
    K, M = 3, 40
    p, targets = rng.normal(scale=0.1, size=(2, K, M, 3)) + [0, 0, 0.5]
    n = rng.normal(size=(K, M, 3))
    n /= np.linalg.norm(n, axis=2, keepdims=True)
    weights = rng.uniform(0.0, 1.0, (K, M)) * (rng.random((K, M)) > 0.2)
    lever = rng.normal(scale=0.1, size=(K, M, 3)) if with_scale else None
    steps = point_to_plane_step(p, n, targets, weights, 0.3, lever)
    assert steps.shape == (K, 7 if with_scale else 6)
    for k in range(K):
        J_plane = np.hstack([cross(p[k], n[k]), n[k]])
        J_point = np.concatenate([-hat(p[k]), np.broadcast_to(np.eye(3), (M, 3, 3))], axis=2)
        if with_scale:
            J_plane = np.hstack([J_plane, np.einsum("ij,ij->i", n[k], lever[k])[:, None]])
            J_point = np.concatenate([J_point, lever[k][:, :, None]], axis=2)
        residuals = p[k] - targets[k]
        plane_root, point_root = np.sqrt(weights[k]), np.sqrt(0.3 * weights[k])
        rows = np.vstack([plane_root[:, None] * J_plane, (point_root[:, None, None] * J_point).reshape(M * 3, -1)])
        plane_values = plane_root * np.einsum("ij,ij->i", n[k], residuals)
        values = np.concatenate([plane_values, (point_root[:, None] * residuals).ravel()])
        np.testing.assert_allclose(steps[k], -np.linalg.lstsq(rows, values, rcond=None)[0], rtol=1e-9, atol=1e-12)
    expected = r"points_camera_m: expected shape \(3, 40, 3\) to match weights, got \(40, 3\)"
    with pytest.raises(ValueError, match=expected):
        point_to_plane_step(p[0], n[0], targets[0], weights, 0.3)


# --------------------------------------------------------------------------- the fast E-step


@pytest.mark.parametrize("sigma_m", [np.inf, 0.02, 0.004])
def test_truncated_e_step_matches_the_brute_force_sum(sigma_m, cfg):
    """The tolerance of kernel_sums_truncated's docstring at k = 3: each vertex has four copies among the
    observation points (noise half a kernel sigma), plus 400 uniform clutter points."""
    rng = np.random.default_rng(3)
    sigma_descriptor, spread = 0.05, 0.02 if np.isinf(sigma_m) else sigma_m
    p = rng.uniform(0, 0.2, (200, 3))
    g = rng.uniform(0, 1, (200, 3))
    u = np.repeat(p, 4, axis=0) + rng.normal(scale=spread / 2, size=(800, 3))
    f = np.repeat(g, 4, axis=0) + rng.normal(scale=sigma_descriptor / 2, size=(800, 3))
    u, f = np.vstack([u, rng.uniform(0, 0.2, (400, 3))]), np.vstack([f, rng.random((400, 3))])
    fast = kernel_sums_truncated(p, g, index_observation(u, f), sigma_m, sigma_descriptor, 3.0)
    exact = kernel_sums_brute_force(p, g, u, f, sigma_m, sigma_descriptor)
    target_error_m = np.linalg.norm(fast.m1 / fast.m0[:, None] - exact.m1 / exact.m0[:, None], axis=1)
    if np.isinf(sigma_m):
        assert np.max(np.abs(fast.m0 - exact.m0) / exact.m0) < 0.05
        assert target_error_m.max() < 0.005
    else:
        assert np.max(np.abs(fast.m0 - exact.m0) / exact.m0) < 0.01
        assert target_error_m.max() < 0.03 * sigma_m
    assert np.all(fast.m0 <= exact.m0 + 1e-12)  # truncation only drops links


def test_truncated_e_step_of_several_templates_sums_each_within_its_own_kernel_and_culls():
    """Four posed templates at once (several hypotheses), each at its own kernel (the widest reaching
    across the whole observation, the narrow ones a few of its points): each vertex's sums are its
    exact joint kernel's over the observation points within 3 of its template's sigmas; with normals,
    a vertex facing away from the camera has none and the others' are unchanged."""
    rng = np.random.default_rng(4)
    u, f = rng.uniform(0, 0.2, (900, 3)), rng.uniform(0, 1, (900, 3))
    p, g = rng.uniform(0, 0.2, (4, 75, 3)), rng.uniform(0, 1, (75, 3))
    sigma_m = np.array([0.1, 0.005, 0.0052, 0.02])
    index = index_observation(u, f)
    sums = kernel_sums_truncated(p, g, index, sigma_m, 0.3, 3.0)
    for r in range(4):
        distance2 = ((p[r][:, None] - u[None]) ** 2).sum(axis=2)
        K = np.exp(-0.5 * (distance2 / sigma_m[r] ** 2 + ((g[:, None] - f[None]) ** 2).sum(axis=2) / 0.3**2))
        K[distance2 > (3 * sigma_m[r]) ** 2] = 0.0
        np.testing.assert_allclose(sums.m0[r], K.sum(axis=1), rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sums.m1[r], K @ u, rtol=1e-9, atol=1e-12)
        np.testing.assert_allclose(sums.m2[r], K @ (u * u).sum(axis=1), rtol=1e-9, atol=1e-12)
    normals = rng.normal(size=(4, 75, 3))
    culled = kernel_sums_truncated(p, g, index, sigma_m, 0.3, 3.0, normals)
    facing = facing_camera(p, normals)
    assert 0 < facing.sum() < facing.size
    for total, kept in zip(sums, culled):
        np.testing.assert_array_equal(kept[facing], total[facing])
        assert np.all(kept[~facing] == 0.0)


def test_grid_search_finds_every_link_within_each_radius_on_geometry_alone():
    """The compiled grid search: vertices inside, on the edge of and outside the observation's box
    (cells of negative index), two templates at two radii, no descriptor factor
    (``sigma_descriptor`` inf, geometric FilterReg), and a vertex out of every point's reach; the
    sums are those of every pair within each vertex's radius, and the observation's grids are
    binned once for both calls."""
    rng = np.random.default_rng(7)
    u = rng.uniform(0, 0.2, (700, 3))
    p = np.vstack([rng.uniform(-0.05, 0.25, (120, 3)), [[1.0, 1.0, 1.0]]])
    sigma_m = np.array([0.01, 0.015])
    index = index_observation(u, np.zeros((len(u), 1)))
    sums = kernel_sums_truncated(np.stack([p, p]), np.zeros((len(p), 1)), index, sigma_m, np.inf, 3.0)
    distance2 = ((p[:, None] - u[None]) ** 2).sum(axis=2)
    for r, sigma in enumerate(sigma_m):
        K = np.where(distance2 <= (3 * sigma) ** 2, np.exp(-0.5 * distance2 / sigma**2), 0.0)
        assert (K > 0).sum() > 100 and sums.m0[r, -1] == 0.0
        np.testing.assert_allclose(sums.m0[r], K.sum(axis=1), rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(sums.m1[r], K @ u, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(sums.m2[r], K @ (u * u).sum(axis=1), rtol=1e-12, atol=1e-15)
    # one grid per radius, its cells at least as wide and less than 1.25 times wider; asked again, kept
    cells_m = sorted(grid.cell_m for grid in index.grids.values())
    assert len(cells_m) == 2 and 0.03 <= cells_m[0] < 0.0375 and 0.045 <= cells_m[1] < 0.05625
    moved = kernel_sums_truncated(np.stack([p, p]) + 0.002, np.zeros((len(p), 1)), index, sigma_m, np.inf, 3.0)
    assert len(index.grids) == 2 and not np.allclose(moved.m0, sums.m0)


# --------------------------------------------------------------------------- the observation


def test_build_observation_of_a_plane():
    depth = np.full((CAMERA.height, CAMERA.width), 0.5)
    depth[:, :10] = 0.0  # no reading
    depth[:10, :] = np.nan
    mask = np.zeros(depth.shape, dtype=bool)
    mask[:, :100] = True
    columns = np.tile(np.arange(CAMERA.width, dtype=np.float32), (CAMERA.height, 1))
    descriptor_image = np.dstack([columns, np.ones(depth.shape)])
    observation = build_observation(CAMERA, depth, mask, descriptor_image, 0.01, 0, 2.0, 10, 20)
    assert observation.status == "ok"
    assert observation.descriptors.shape[1] == 2
    np.testing.assert_allclose(observation.points_camera_m[:, 2], 0.5, atol=1e-9)
    towards_camera = np.broadcast_to([0.0, 0.0, -1.0], observation.normals_camera.shape)
    np.testing.assert_allclose(observation.normals_camera, towards_camera, atol=1e-6)
    # 90 x 110 valid pixels of 3.81 mm at 0.5 m: a 34.3 cm x 41.9 cm patch, 35 x 43 voxels of 1 cm at most
    assert 34 * 41 <= len(observation.points_camera_m) <= 35 * 43
    # a voxel's descriptor is the mean of its pixels' columns: it matches its mean x position
    u_of_x = observation.points_camera_m[:, 0] / 0.5 * CAMERA.fx + CAMERA.cx
    np.testing.assert_allclose(observation.descriptors[:, 0], u_of_x, atol=1e-6)


def test_voxel_average_means_points_and_descriptors():
    points = np.array([[0.001, 0.001, 0.001], [0.003, 0.002, 0.004], [0.012, 0.0, 0.0]])
    descriptors = np.array([[1.0], [3.0], [7.0]])
    averaged, means = voxel_average(points, descriptors, 0.005)
    np.testing.assert_allclose(averaged, [[0.002, 0.0015, 0.0025], [0.012, 0.0, 0.0]])
    np.testing.assert_allclose(means, [[2.0], [7.0]])


def test_too_few_points_is_a_result(template, cfg):
    depth = np.full((CAMERA.height, CAMERA.width), 0.5)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[50:53, 50:53] = True
    min_points = cfg.observation.min_points
    observation = build_observation(CAMERA, depth, mask, np.zeros((*depth.shape, 3)), 0.0, 0, 2.0, 3, min_points)
    assert observation.status == "too_few_points" and len(observation.points_camera_m) == 9
    assert np.isnan(observation.normals_camera).all()
    for method in ("feature_icp", "multilink"):
        result = register(method, template, observation, cfg)
        assert result.status == "too_few_points" and result.fitness == 0.0 and np.isnan(result.T_camera_template).all()


def test_no_descriptor_links_is_a_result(shoe, template, cfg):
    """Background only (descriptors far from every template descriptor, as the oracle's 10.0)."""
    rng = np.random.default_rng(7)
    points, descriptors = instance(shoe, known_pose(rng), rng, True, crop_fraction=0.0, outlier_fraction=0.0)
    result = register("multilink", template, observe(points, np.full_like(descriptors, 10.0), cfg), cfg)
    assert result.status == "no_correspondences" and np.isnan(result.T_camera_template).all()


def test_bad_inputs_name_the_argument(template, cfg):
    depth = np.full((CAMERA.height, CAMERA.width), 0.5)
    mask = np.ones(depth.shape, dtype=bool)
    descriptors = np.zeros((*depth.shape, 3))
    args = (0.005, 0, 2.0, 10, 10)
    with pytest.raises(ValueError, match=r"mask: expected shape \(120, 160\) to match depth_m, got \(120, 159\)"):
        build_observation(CAMERA, depth, mask[:, 1:], descriptors, *args)
    with pytest.raises(ValueError, match=r"mask: expected dtype bool, got uint8"):
        build_observation(CAMERA, depth, mask.astype(np.uint8), descriptors, *args)
    expected = r"descriptor_image: expected shape \(120, 160, D\) to match depth_m, got \(60, 80, 3\)"
    with pytest.raises(ValueError, match=expected):
        build_observation(CAMERA, depth, mask, descriptors[::2, ::2], *args)
    with pytest.raises(ValueError, match=r"depth_m: expected a float \(H, W\) image in metres, got uint16"):
        build_observation(CAMERA, (depth * 1000).astype(np.uint16), mask, descriptors, *args)
    expected = r"descriptors: expected shape \(5, D\) to match points_camera_m, got \(4, 3\)"
    with pytest.raises(ValueError, match=expected):
        observation_from_points(np.zeros((5, 3)), np.zeros((4, 3)), *args)
    with pytest.raises(ValueError, match=r"normals: expected shape \(4, 3\) to match points_m, got \(4, 2\)"):
        Template(np.zeros((4, 3)), np.zeros((4, 2)), np.zeros((4, 3)))
    observation = build_observation(CAMERA, depth, mask, np.zeros((*depth.shape, 2)), *args)
    expected = r"observation.descriptors: expected shape \(N, 3\) to match template.descriptors, got \(\d+, 2\)"
    with pytest.raises(ValueError, match=expected):
        register("multilink", template, observation, cfg)
    with pytest.raises(ValueError, match=r"method: expected one of feature_icp, multilink, got 'icp'"):
        register("icp", template, observation, cfg)
    observation = build_observation(CAMERA, depth, mask, descriptors, *args)
    with pytest.raises(ValueError, match=r"T_init: expected shape \(4, 4\), got \(3, 4\)"):
        register("feature_icp", template, observation, cfg, np.eye(4)[:3])


def test_config_cross_checks():
    expected = r"registration\.oracle\.multilink\.sigma_min_m = 0\.1: expected at most sigma_init_m = 0\.006"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.oracle.multilink.sigma_min_m=0.1"])
    expected = r"registration\.don\.multilink\.outlier_weight = 1\.0: expected a value > 0 and <= 0\.99"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.don.multilink.outlier_weight=1.0"])
    expected = r"registration\.don\.hypotheses\.iterations = 10: expected at most multilink\.iterations = 5"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.don.multilink.iterations=5"])
    compose(["profile=ci", "registration.oracle.multilink.iterations=5"])  # the oracle's hypotheses run none
    expected = r"registration\.oracle\.refine\.sigma_init_m = 0\.002: expected at least multilink\.sigma_min_m = 0\.004"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.oracle.refine.sigma_init_m=0.002"])
    expected = r"registration\.don\.refine\.method = 'gicp': expected one of icp, filterreg"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.don.refine.method=gicp"])
    expected = r"registration\.don\.hypotheses\.score = 'best': expected one of descriptor, fitness"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.don.hypotheses.score=best"])
    expected = r"registration\.don\.multilink\.point_to_plane = False: expected true when a scale range is given"
    with pytest.raises(ConfigError, match=expected):
        compose(["profile=ci", "registration.don.multilink.point_to_plane=false"])  # DON's has a scale range
    compose(["profile=ci", "registration.oracle.multilink.point_to_plane=false"])  # the oracle's is rigid
    with pytest.raises(ConfigError, match=r"registration\.oracle\.multilink\.scale_max = 0\.9: expected a value >= 1"):
        compose(["profile=ci", "registration.oracle.multilink.scale_max=0.9"])


# --------------------------------------------------------------------------- recovering known poses


@pytest.mark.parametrize("with_refine", [False, True])
def test_multilink_recovers_a_pose_under_clutter_and_occlusion(shoe, template, cfg, with_refine):
    """Global registration (no initial pose) of a single view with 40 % cut away and 30 % clutter."""
    rng = np.random.default_rng(4)
    settings = dataclasses.replace(cfg, refine=dataclasses.replace(cfg.refine, enabled=with_refine))
    for _ in range(2):
        T_true = known_pose(rng)
        observation = observe(*instance(shoe, T_true, rng, True, crop_fraction=0.4, outlier_fraction=0.3), cfg)
        result = register("multilink", template, observation, settings)
        degrees, metres = pose_errors(result.T_camera_template, T_true)
        assert result.status == "ok" and degrees < 5.0 and metres < 0.01, (degrees, metres)
        assert 0.2 < result.fitness <= 1.0 and result.iterations >= 1 and result.seconds > 0


@pytest.mark.parametrize("with_refine", [False, True])
def test_feature_icp_recovers_a_pose_without_clutter(shoe, template, cfg, with_refine):
    """The baseline needs every template vertex's match observed: the whole shoe, no clutter (a single
    view, a crop or clutter bias its nearest-neighbour least squares; benchmarks/bench_registration.py)."""
    rng = np.random.default_rng(5)
    settings = dataclasses.replace(cfg, refine=dataclasses.replace(cfg.refine, enabled=with_refine))
    for _ in range(2):
        T_true = known_pose(rng)
        observation = observe(*instance(shoe, T_true, rng, False, crop_fraction=0.0, outlier_fraction=0.0), cfg)
        result = register("feature_icp", template, observation, settings)
        degrees, metres = pose_errors(result.T_camera_template, T_true)
        assert result.status == "ok" and degrees < 5.0 and metres < 0.01, (degrees, metres)


def test_half_turns_are_the_identity_and_half_turns_about_the_template_axes(template):
    centre = template.points_m.mean(axis=0)
    _, _, axes = np.linalg.svd(template.points_m - centre)
    identity, *flips = principal_turns(template.points_m, "half_turns")
    np.testing.assert_allclose(identity, np.eye(4), atol=1e-12)
    for F, axis in zip(flips, axes, strict=True):
        R = F[:3, :3]
        np.testing.assert_allclose(F @ F, np.eye(4), atol=1e-12)
        assert np.isclose(np.linalg.det(R), 1.0) and np.isclose(rotation_angle_deg(R, np.eye(3)), 180.0)
        np.testing.assert_allclose(R @ axis, axis, atol=1e-12)  # the axis stays, the others reverse
        np.testing.assert_allclose(transform_points(F, centre[None])[0], centre, atol=1e-12)
    np.testing.assert_allclose(principal_turns(template.points_m, "none"), [np.eye(4)], atol=1e-12)


def test_rotation_group_lays_the_template_axes_along_one_another(template):
    """24 distinct rotations about the centroid, the identity first, each mapping every principal
    axis onto a principal axis or its opposite; the half-turns are among them."""
    centre = template.points_m.mean(axis=0)
    _, _, axes = np.linalg.svd(template.points_m - centre)
    turns = principal_turns(template.points_m, "rotation_group")
    assert len(turns) == 24
    np.testing.assert_allclose(turns[0], np.eye(4), atol=1e-12)
    for T in turns:
        R = T[:3, :3]
        assert np.isclose(np.linalg.det(R), 1.0)
        np.testing.assert_allclose(np.abs(axes @ R @ axes.T).max(axis=1), 1.0, atol=1e-9)  # a signed permutation
        np.testing.assert_allclose(transform_points(T, centre[None])[0], centre, atol=1e-12)
    angles = [[rotation_angle_deg(A[:3, :3], B[:3, :3]) for B in turns] for A in turns]
    assert (np.array(angles) + 100 * np.eye(24) > 1.0).all()  # pairwise distinct
    for F in principal_turns(template.points_m, "half_turns")[1:]:
        assert min(rotation_angle_deg(F[:3, :3], T[:3, :3]) for T in turns) < 1e-6
    expected = r"turns: expected one of none, half_turns, length_axis, rotation_group, got 'all'"
    with pytest.raises(ValueError, match=expected):
        principal_turns(template.points_m, "all")


def test_length_axis_turns_keep_the_longest_axis_on_its_line(template):
    """The 8 rotations of the group that map the longest principal axis onto itself or its opposite,
    the identity first; 4 of them turn the shoe end for end; the half-turns are among them."""
    centre = template.points_m.mean(axis=0)
    _, _, axes = np.linalg.svd(template.points_m - centre)
    turns = principal_turns(template.points_m, "length_axis")
    group = principal_turns(template.points_m, "rotation_group")
    assert len(turns) == 8
    np.testing.assert_allclose(turns[0], np.eye(4), atol=1e-12)
    length_along = [axes[0] @ T[:3, :3] @ axes[0] for T in turns]
    np.testing.assert_allclose(np.abs(length_along), 1.0, atol=1e-9)
    assert sum(np.isclose(length_along, -1.0)) == 4
    for T in turns:
        assert min(rotation_angle_deg(T[:3, :3], G[:3, :3]) for G in group) < 1e-6
    for F in principal_turns(template.points_m, "half_turns")[1:]:
        assert min(rotation_angle_deg(F[:3, :3], T[:3, :3]) for T in turns) < 1e-6


@pytest.mark.parametrize("seed", [1, 12])
def test_flipped_hypotheses_ranked_by_fitness_turn_a_shoe_back_round(shoe, cfg, don_cfg, seed):
    """Descriptors that cannot tell heel from toe (the [0, 1] position folded about the shoe's middle in
    x and y, so a half-turn about the vertical axis keeps them): global registration from hypotheses as
    drawn, ranked by descriptor, lands turned round on these two views (of 20 drawn, 5 did and 15 did
    not); with ``registration.don``'s search (each hypothesis also turned about the template's axes,
    run to convergence, ranked by fitness) it finds the pose. That search chose a turned pose on 4 of
    the 20 too, where this procedural shoe's fitness at the half-turn ties with the true one's: the
    benchmarks measure what it gains on the demo (bench_don_registration)."""

    def fold(descriptors):
        folded = descriptors.copy()
        folded[:, :2] = np.abs(2.0 * folded[:, :2] - 1.0)
        return folded

    points, normals, descriptors = shoe_samples(shoe, 2000, 0)
    template = subsample_template(Template(points, normals, fold(descriptors)), cfg.template_points)
    rng = np.random.default_rng(seed)
    T_true = known_pose(rng)
    points_camera, descriptors_camera = instance(shoe, T_true, rng, True, crop_fraction=0.2, outlier_fraction=0.2)
    observation = observe(points_camera, fold(descriptors_camera), cfg)
    as_drawn = dataclasses.replace(cfg, multilink=dataclasses.replace(cfg.multilink, sigma_descriptor=0.05))
    searched = dataclasses.replace(don_cfg, multilink=dataclasses.replace(don_cfg.multilink, sigma_descriptor=0.05))
    assert as_drawn.hypotheses.turns == "none" and searched.hypotheses.turns != "none"
    assert searched.hypotheses.score == "fitness"
    assert pose_errors(register("multilink", template, observation, as_drawn).T_camera_template, T_true)[0] > 150
    degrees, metres = pose_errors(register("multilink", template, observation, searched).T_camera_template, T_true)
    assert degrees < 5.0 and metres < 0.01, (degrees, metres)


def test_geometric_filterreg_recovers_a_local_offset(shoe, template, cfg):
    """Geometry alone from 8 deg and 2 cm off, on a single view with 20 % cut away and 20 % clutter."""
    rng = np.random.default_rng(7)
    T_true = known_pose(rng)
    points_camera, _ = instance(shoe, T_true, rng, True, crop_fraction=0.2, outlier_fraction=0.2)
    observation = observe(points_camera, np.zeros((len(points_camera), 3)), cfg)
    offset = make_transform(axis_angle_to_matrix(rng.normal(size=3), np.radians(8.0)), [0.02, 0.0, 0.0])
    T_start = T_true @ offset  # about the template origin
    args = (template.points_m, template.normals, template.centre_m, observation.points_camera_m, T_start[None], [1.0])
    [(T, scale)] = geometric_filterreg(*args, 0.01, 30, cfg)
    degrees, metres = pose_errors(T, T_true)
    assert degrees < 2.0 and metres < 0.005 and scale == 1.0, (degrees, metres, scale)
    far = make_transform(np.eye(3), [0.0, 0.0, 5.0])  # 5 m away: no observation point within the kernel
    both = geometric_filterreg(*args[:4], np.stack([far, T_start]), [1.0, 1.0], 0.01, 30, cfg)
    assert both[0] is None and np.array_equal(both[1][0], T), "each start goes as it would alone"
    assert geometric_filterreg(*args[:4], far[None], [1.0], 0.01, 30, cfg) == [None]
    with pytest.raises(
        ValueError, match=r"expected sigma_init_m >= sigma_min_m = 0\.004 and iterations >= 1, got 0\.001 and 30"
    ):
        geometric_filterreg(*args, 0.001, 30, cfg)


@pytest.fixture(scope="module")
def don_view(shoe, cfg, don_cfg):
    """(T_true, observation, settings): a single view with 30 % cut away and 30 % clutter, and
    ``registration.don``'s search with a kernel for these descriptors' scale."""
    rng = np.random.default_rng(8)
    T_true = known_pose(rng)
    observation = observe(*instance(shoe, T_true, rng, True, crop_fraction=0.3, outlier_fraction=0.3), cfg)
    settings = dataclasses.replace(don_cfg, multilink=dataclasses.replace(don_cfg.multilink, sigma_descriptor=0.05))
    return T_true, observation, settings


@pytest.mark.parametrize("with_view", [False, True])
def test_register_returns_the_kept_hypothesis_of_best_view_score_or_fitness(template, don_view, with_view):
    """With several kept hypotheses, each is refined and the result is the one of best view score
    given the frame's depth (here without the turn check, which would turn it further), of best
    fitness without it."""
    T_true, observation, settings = don_view
    settings = dataclasses.replace(settings, turn_check=dataclasses.replace(settings.turn_check, turns="none"))
    assert settings.hypotheses.kept > 1 and settings.refine.enabled
    view = z_buffer_view(observation.points_camera_m) if with_view else None
    kept = multilink(
        template.points_m, template.normals, template.descriptors, observation.points_camera_m, observation.descriptors,
        None, settings, np.random.default_rng(settings.seed), template.centre_m,
    )  # fmt: skip
    assert len(kept) == settings.hypotheses.kept
    tree = cKDTree(observation.points_camera_m)
    refined = refine(template.points_m, template.normals, template.centre_m, observation.points_camera_m,
                     observation.normals_camera, [(T, scale) for T, _, scale in kept], settings)  # fmt: skip
    distance_m = settings.score.inlier_distance_m
    posed = [scale_about(template.points_m, template.centre_m, scale) for _, scale in refined]
    fitnesses = [fitness(points, T, tree, distance_m) for points, (T, _) in zip(posed, refined)]
    view_scores = [
        view_score(transform_points(T, points), template.descriptors, observation, view, settings)
        for points, (T, _) in zip(posed, refined)
    ] if with_view else fitnesses  # fmt: skip
    result = register("multilink", template, observation, settings, view=view)
    best = int(np.argmax(view_scores))
    T_best, scale_best = refined[best]
    np.testing.assert_allclose(result.T_camera_template, T_best, atol=1e-12)
    assert result.scale == scale_best and result.fitness == fitnesses[best]
    degrees, metres = pose_errors(result.T_camera_template, T_true)
    assert degrees < 5.0 and metres < 0.01, (degrees, metres)


def test_multilink_fits_the_size_of_a_bigger_shoe(shoe, template, don_view):
    """A view of the shoe made 18 % bigger about the template's centre: with ``registration.don``'s
    scale range the registered scale is within 3 % of it and the pose (of the centre and axes) as
    close as for the shoe itself; held rigid, the template fits fewer of its vertices."""
    _, _, settings = don_view
    assert settings.multilink.scale_min < 1.18 < settings.multilink.scale_max
    rng = np.random.default_rng(8)
    T_true = known_pose(rng)
    bigger = o3d.geometry.TriangleMesh(shoe).scale(1.18, center=template.centre_m)
    bigger.compute_triangle_normals()
    observation = observe(*instance(bigger, T_true, rng, True, crop_fraction=0.3, outlier_fraction=0.3), settings)
    result = register("multilink", template, observation, settings)
    degrees, metres = pose_errors(result.T_camera_template, T_true)
    assert result.status == "ok" and abs(result.scale / 1.18 - 1) < 0.03, result.scale
    assert degrees < 5.0 and metres < 0.01, (degrees, metres)
    rigid_multilink = dataclasses.replace(settings.multilink, scale_min=1.0, scale_max=1.0)
    rigid_cfg = dataclasses.replace(settings, multilink=rigid_multilink)
    rigid = register("multilink", template, observation, rigid_cfg)
    assert rigid.scale == 1.0 and rigid.fitness < result.fitness
    posed = result.posed_points_camera_m(template.points_m, template.centre_m)
    np.testing.assert_allclose(posed, transform_points(T_true, scale_about(template.points_m, template.centre_m, 1.18)),
                               atol=0.02)  # fmt: skip


def test_register_drops_a_kept_pose_that_cannot_be_refined(template, don_view, monkeypatch):
    """A kept pose whose refinement finds no observation point is dropped; with none left, no_correspondences."""
    _, observation, settings = don_view
    calls = []

    def refine_all_but_the_first(*args):
        refined = refine(*args)
        calls.append(len(refined))
        return [None, *refined[1:]]

    monkeypatch.setattr(registration_module, "refine", refine_all_but_the_first)
    result = register("multilink", template, observation, settings)
    assert result.status == "ok" and calls == [settings.hypotheses.kept]

    def refine_none(*args):
        return [None] * len(refine(*args))

    monkeypatch.setattr(registration_module, "refine", refine_none)
    result = register("multilink", template, observation, settings)
    assert result.status == "no_correspondences" and np.isnan(result.T_camera_template).all()


def test_hypotheses_run_on_the_coarse_observation_and_the_kept_on_the_observation(template, cfg, don_view, monkeypatch):
    """With ``hypotheses.voxel_size_m``, the hypotheses' short EM sees the observation averaged per
    voxel of that size, the kept ones' EM the observation itself, and the pose is still found."""
    T_true, observation, settings = don_view
    assert settings.hypotheses.voxel_size_m > cfg.observation.voxel_size_m
    coarse, _ = voxel_average(observation.points_camera_m, observation.descriptors, settings.hypotheses.voxel_size_m)
    seen = []
    em = multilink_module._em

    def recording_em(problem, T, *args, **kwargs):
        seen.append((len(problem.index.points_camera_m), len(T)))
        return em(problem, T, *args, **kwargs)

    monkeypatch.setattr(multilink_module, "_em", recording_em)
    result = register("multilink", template, observation, settings)
    turns = len(principal_turns(template.points_m, settings.hypotheses.turns))
    assert len(coarse) < len(observation.points_camera_m)
    assert seen[:2] == [(len(coarse), turns), (len(observation.points_camera_m), settings.hypotheses.kept)]
    degrees, metres = pose_errors(result.T_camera_template, T_true)
    assert result.status == "ok" and degrees < 5.0 and metres < 0.01, (degrees, metres)


def test_multilink_drops_a_kept_pose_that_loses_every_link(template, don_view, monkeypatch):
    """A kept hypothesis whose EM on the observation finds no link is dropped; with none left,
    NoCorrespondences."""
    _, observation, settings = don_view
    full = len(observation.points_camera_m)
    em = multilink_module._em
    args = (template.points_m, template.normals, template.descriptors, observation.points_camera_m,
            observation.descriptors)  # fmt: skip

    def losing_em(lost: int):
        def run(problem, *rest, **kwargs):
            runs = em(problem, *rest, **kwargs)
            if len(problem.index.points_camera_m) == full:  # the kept hypotheses' runs: the first `lost` lose
                runs = runs._replace(lost=np.arange(len(runs.lost)) < lost)
            return runs

        return run

    monkeypatch.setattr(multilink_module, "_em", losing_em(1))
    assert len(multilink(*args, None, settings, np.random.default_rng(0))) == settings.hypotheses.kept - 1
    monkeypatch.setattr(multilink_module, "_em", losing_em(settings.hypotheses.kept))
    with pytest.raises(NoCorrespondences, match=f"each of the {settings.hypotheses.kept} kept poses lost every link"):
        multilink(*args, None, settings, np.random.default_rng(0))


def test_em_runs_side_by_side_go_as_each_alone(template, don_view):
    """EM from several poses at once (different kernels, budgets and scales, one start out of reach)
    gives each run what it gives alone."""
    _, observation, settings = don_view
    problem = make_problem(
        template.points_m, template.normals, template.descriptors, observation.points_camera_m,
        observation.descriptors, template.centre_m, settings,
    )  # fmt: skip
    rng = np.random.default_rng(5)
    centre = observation.points_camera_m.mean(axis=0)
    turns = [axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, np.pi)) for _ in range(4)]
    starts = np.stack([make_transform(R, centre) for R in turns])
    starts[3, :3, 3] += 5.0  # out of reach of every observation point
    sigmas, budgets = np.array([0.1, 0.02, 0.006, 0.01]), np.array([30, 5, 30, 30])
    scales = np.array([1.0, 1.1, 0.95, 1.0])
    together = multilink_module._em(problem, starts, sigmas, budgets, settings, scales)
    assert together.lost.tolist() == [False, False, False, True] and together.iterations[1] == 5
    for k in range(3):
        one = slice(k, k + 1)
        alone = multilink_module._em(problem, starts[one], sigmas[one], budgets[k], settings, scales[one])
        np.testing.assert_allclose(together.T[k], alone.T[0], atol=1e-9)
        assert together.iterations[k] == alone.iterations[0] and not alone.lost[0]
        np.testing.assert_allclose(together.sigma_m[one], alone.sigma_m, rtol=1e-9)
        np.testing.assert_allclose(together.scale[one], alone.scale, rtol=1e-9)


def z_buffer_view(points_camera_m: np.ndarray) -> DepthView:
    """The depth image of ``points_camera_m`` (N, 3) seen by ``CAMERA``: the nearest point's z per
    pixel, 0 where none projects."""
    pixels, z_m, inside = project_to_pixels(CAMERA, points_camera_m)
    depth_m = np.full((CAMERA.height, CAMERA.width), np.inf)
    np.minimum.at(depth_m, (pixels[inside, 1], pixels[inside, 0]), z_m[inside])
    depth_m[np.isinf(depth_m)] = 0.0
    return DepthView(CAMERA, depth_m)


@pytest.mark.parametrize("with_view", [False, True])
def test_register_templates_keeps_the_template_that_fits(shoe, template, cfg, with_view):
    """Of a decoy (a 4 cm ball with random descriptors) and the shoe's template, the shoe's pose is
    kept, by view score with the frame's depth and by fitness without; without
    ``extra_templates`` only the first template is registered, as :func:`register` registers it."""
    rng = np.random.default_rng(6)
    T_true = known_pose(rng)
    points, descriptors = instance(shoe, T_true, rng, True, crop_fraction=0.3, outlier_fraction=0.3)
    observation = observe(points, descriptors, cfg)
    view = z_buffer_view(points) if with_view else None
    ball = rng.normal(size=(300, 3))
    ball /= np.linalg.norm(ball, axis=1, keepdims=True)
    decoy = Template(0.04 * ball, ball, rng.random((300, 3)), np.zeros(3))
    result, index = register_templates(
        "multilink", [decoy, template], observation, dataclasses.replace(cfg, extra_templates=True), view=view
    )
    degrees, metres = pose_errors(result.T_camera_template, T_true)
    assert index == 1 and result.status == "ok" and degrees < 5.0 and metres < 0.01, (index, degrees, metres)
    alone, first = register_templates("multilink", [decoy, template], observation, cfg, view=view)
    assert not cfg.extra_templates and first == 0
    decoy_alone = register("multilink", decoy, observation, cfg, view=view)
    np.testing.assert_array_equal(alone.T_camera_template, decoy_alone.T_camera_template)
    with pytest.raises(ValueError, match="templates: expected at least one template"):
        register_templates("multilink", [], observation, cfg)


def test_facing_camera_culls_the_far_side(template):
    T = make_transform(np.eye(3), [0.0, 0.0, 0.6])
    facing = facing_camera(transform_points(T, template.points_m), rotate_vectors(T, template.normals))
    assert 0.3 < facing.mean() < 0.7
    assert template.normals[facing, 2].mean() < 0 < template.normals[~facing, 2].mean()  # towards the camera: -z


def test_local_registration_on_a_real_scan(cfg):
    """Geometry only (all descriptors 0, so multi-link is FilterReg's point cloud registration): the
    scan fragment against a copy moved by 15 deg and 10 cm, 30 % cut away by a half-space, 5 mm noise,
    voxel-averaged at 4 cm; from the identity. Distances scaled to the scan's 3 cm point spacing."""
    if not SCAN.is_file():
        pytest.skip(f"real scan not found: {SCAN} (../shared/realdata is not part of the repository)")
    cloud = o3d.io.read_point_cloud(str(SCAN))
    points, normals = np.asarray(cloud.points), np.asarray(cloud.normals)
    rng = np.random.default_rng(6)
    T_true = make_transform(axis_angle_to_matrix([0.2, 1.0, -0.3], np.radians(15)), [0.06, -0.05, 0.06])
    moved = transform_points(T_true, points)
    offsets = (moved - moved.mean(axis=0)) @ np.array([1.0, 0.3, 0.2])
    moved = moved[offsets >= np.quantile(offsets, 0.3)]
    moved = moved + rng.normal(scale=0.005, size=moved.shape)
    scaled = dataclasses.replace(
        cfg, template_points=500, cull_back_faces=False,
        multilink=dataclasses.replace(cfg.multilink, sigma_init_m=0.15, sigma_min_m=0.03, iterations=60),
        score=dataclasses.replace(cfg.score, inlier_distance_m=0.05),
        refine=dataclasses.replace(cfg.refine, max_distance_m=0.1),
    )  # fmt: skip
    observation = observation_from_points(moved, np.zeros((len(moved), 1)), 0.04, 0, 2.0, 20, 50)
    template = Template(points, normals, np.zeros((len(points), 1)))
    assert pose_errors(np.eye(4), T_true)[0] > 14
    for method, with_refine in (("multilink", False), ("multilink", True)):
        settings = dataclasses.replace(scaled, refine=dataclasses.replace(scaled.refine, enabled=with_refine))
        result = register(method, template, observation, settings, T_init=np.eye(4))
        degrees, metres = pose_errors(result.T_camera_template, T_true)
        assert result.status == "ok" and degrees < 1.5 and metres < 0.03, (method, with_refine, degrees, metres)


def test_each_descriptor_source_registers_with_its_own_settings():
    registration = compose(["profile=ci", "registration.don.multilink.sigma_descriptor=0.4"]).registration
    assert registration_for_source(registration, "don") is registration.don
    assert registration_for_source(registration, "oracle") is registration.oracle
    assert (registration.don.multilink.sigma_descriptor, registration.oracle.multilink.sigma_descriptor) == (0.4, 0.025)
    with pytest.raises(ValueError, match=r"descriptor_source: expected one of don, oracle, got 'dino'"):
        registration_for_source(registration, "dino")
