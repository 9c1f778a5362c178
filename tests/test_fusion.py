"""The class template: TSDF fusion, table removal, resampling, descriptor colouring, the stage and its files.

Depth for the geometric checks is ray-cast here with Open3D's RaycastingScene through our pixel
centres (integer (u, v)), so the expected surfaces are known exactly.
"""

from __future__ import annotations

import dataclasses
import shutil
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest

from shoepose.config import compose
from shoepose.descriptors.network import build_descriptor_net, descriptor_channels, save_descriptor_net
from shoepose.errors import ConfigError, DataFileError
from shoepose.fusion.colouring import colour_vertices
from shoepose.fusion.fuse_template import (
    CHAMFER_POINTS_PER_M2,
    FusedTemplate,
    evenly_spaced,
    fuse_template,
    read_template,
    read_templates,
    write_template,
)
from shoepose.fusion.template import (
    chamfer_distance_m,
    largest_component,
    remove_table,
    sample_surface_m,
    sample_template,
    template_frame,
    visible_from_cameras,
)
from shoepose.fusion.tsdf import fuse_depth_frames, in_canonical_order
from shoepose.geometry.camera import PinholeCamera, camera_rays
from shoepose.geometry.transforms import (
    axis_angle_to_matrix,
    invert_transform,
    look_at,
    make_transform,
    rotate_vectors,
    transform_points,
)
from shoepose.io.don import GROUND_TRUTH_DIR
from shoepose.io.images import read_depth_m, read_json, read_rgb, read_yaml, write_json
from shoepose.io.models import read_model
from shoepose.io.redwood import read_open3d_intrinsics, read_trajectory_log
from shoepose.pose.pipeline import class_templates
from shoepose.synth.objects import make_objects, model_path
from shoepose.synth.scenes import render_single_scenes
from shoepose.visualization import descriptors_to_colour

REALDATA = Path(__file__).resolve().parents[1].parent / "shared" / "realdata"
CAMERA = PinholeCamera(160, 120, 131.25, 131.25, 79.5, 59.5)


def sphere(radius_m: float, centre_m) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_sphere(radius_m, resolution=120)
    return mesh.translate(np.asarray(centre_m, dtype=np.float64))


def box(size_m, min_corner_m) -> o3d.geometry.TriangleMesh:
    mesh = o3d.geometry.TriangleMesh.create_box(*size_m)
    return mesh.translate(np.asarray(min_corner_m, dtype=np.float64))


def raycast(meshes: list[o3d.geometry.TriangleMesh], camera: PinholeCamera, T_world_camera: np.ndarray):
    """(depth (H, W) float32 metres, 0 = miss; (H, W) index into ``meshes`` of the surface hit, -1 = miss)."""
    scene = o3d.t.geometry.RaycastingScene()
    ids = [scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(m)) for m in meshes]
    directions = camera_rays(camera).reshape(-1, 3) @ T_world_camera[:3, :3].T  # z = 1: t_hit is z-depth
    rays = np.concatenate([np.broadcast_to(T_world_camera[:3, 3], directions.shape), directions], axis=1)
    hits = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))
    t_hit = hits["t_hit"].numpy().reshape(camera.height, camera.width)
    geometry = hits["geometry_ids"].numpy().reshape(camera.height, camera.width).astype(np.int64)
    hit = np.isfinite(t_hit)
    index = np.full(geometry.shape, -1)
    for k, geometry_id in enumerate(ids):
        index[hit & (geometry == geometry_id)] = k
    return np.where(hit, t_hit, 0.0).astype(np.float32), index


def orbit(target_m, distance_m: float, elevations_deg, per_ring: int) -> list[np.ndarray]:
    """``T_world_camera`` of cameras on rings around ``target_m`` looking at it."""
    target = np.asarray(target_m, dtype=np.float64)
    poses = []
    for ring, elevation in enumerate(np.radians(elevations_deg)):
        for azimuth in np.linspace(0, 2 * np.pi, per_ring, endpoint=False) + 0.4 * ring:
            direction = np.array(
                [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
            )
            poses.append(look_at(target + distance_m * direction, target))
    return poses


def fit_sphere(points_m: np.ndarray) -> tuple[np.ndarray, float]:
    """Least-squares (centre (3,), radius) of points (N, 3)."""
    A = np.concatenate([2 * points_m, np.ones((len(points_m), 1))], axis=1)
    solution = np.linalg.lstsq(A, (points_m**2).sum(axis=1), rcond=None)[0]
    centre = solution[:3]
    return centre, float(np.sqrt(solution[3] + centre @ centre))


# --------------------------------------------------------------------------- TSDF fusion


def test_fused_sphere_has_the_true_radius_normals_and_colour():
    radius, centre, voxel = 0.05, np.array([0.013, -0.021, 0.1]), 0.002
    poses = orbit(centre, 0.3, [-50, 0, 50], 8)
    depths = [raycast([sphere(radius, centre)], CAMERA, T)[0] for T in poses]
    colour = np.full((CAMERA.height, CAMERA.width, 3), (40, 120, 200), dtype=np.uint8)
    mesh = fuse_depth_frames(CAMERA, depths, poses, voxel, 4 * voxel, 1.0, colours=[colour] * len(poses))
    vertices = np.asarray(mesh.vertices)
    distances = np.linalg.norm(vertices - centre, axis=1)
    assert len(vertices) > 1000
    assert abs(np.median(distances) - radius) < 0.25 * voxel
    assert np.percentile(np.abs(distances - radius), 99) < voxel
    fitted_centre, fitted_radius = fit_sphere(vertices)
    assert np.linalg.norm(fitted_centre - centre) < 0.25 * voxel
    assert abs(fitted_radius - radius) < 0.25 * voxel
    outward = np.sum(np.asarray(mesh.vertex_normals) * (vertices - centre), axis=1) / distances
    assert np.median(outward) > 0.99
    expected_colours = np.broadcast_to(np.array([40, 120, 200]) / 255, vertices.shape)
    np.testing.assert_allclose(np.asarray(mesh.vertex_colors), expected_colours, atol=1e-6)


def _oriented_faces(mesh: o3d.geometry.TriangleMesh) -> set:
    """Each triangle as its three vertex positions, starting at the smallest (orientation kept)."""
    corners = np.asarray(mesh.vertices)[np.asarray(mesh.triangles)]  # (T, 3 corners, 3)
    faces = set()
    for triangle in corners.tolist():
        start = min(range(3), key=lambda k: triangle[k])
        faces.add(tuple(tuple(triangle[(start + k) % 3]) for k in range(3)))
    return faces


def test_a_mesh_in_canonical_order_has_an_order_set_by_its_geometry():
    """Fusion returns its mesh in this order (its volume's parallel hash map keeps none): the same
    surface, vertex colours and triangle orientations, in one order whatever order they came in."""
    rng = np.random.default_rng(0)
    mesh = o3d.geometry.TriangleMesh.create_sphere(0.05, 10)
    vertices, triangles = np.asarray(mesh.vertices), np.asarray(mesh.triangles)
    colours = rng.random((len(vertices), 3))
    mesh.vertex_colors = o3d.utility.Vector3dVector(colours)
    permutation = rng.permutation(len(vertices))
    position = np.argsort(permutation)  # vertex k of the mesh is vertex position[k] of the shuffled one
    shuffled = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices[permutation]),
        o3d.utility.Vector3iVector(np.roll(position[triangles], 1, axis=1)[rng.permutation(len(triangles))]),
    )
    shuffled.vertex_colors = o3d.utility.Vector3dVector(colours[permutation])
    a, b = in_canonical_order(mesh), in_canonical_order(shuffled)
    for name in ("vertices", "triangles", "vertex_colors"):
        np.testing.assert_array_equal(np.asarray(getattr(a, name)), np.asarray(getattr(b, name)))
    assert _oriented_faces(a) == _oriented_faces(mesh)
    canonical = np.asarray(a.vertices)
    assert (np.lexsort(canonical.T[::-1]) == np.arange(len(canonical))).all()
    colour_of = {tuple(v): tuple(c) for v, c in zip(vertices.tolist(), colours.tolist(), strict=True)}
    canonical_colours = np.asarray(a.vertex_colors).tolist()
    assert all(colour_of[tuple(v)] == tuple(c) for v, c in zip(canonical.tolist(), canonical_colours, strict=True))


def test_fused_box_has_the_true_extents():
    size, corner, voxel = np.array([0.12, 0.07, 0.05]), np.array([-0.051, -0.033, 0.0117]), 0.002
    poses = orbit(corner + size / 2, 0.35, [-55, -10, 30, 70], 6)
    depths = [raycast([box(size, corner)], CAMERA, T)[0] for T in poses]
    mesh = fuse_depth_frames(CAMERA, depths, poses, voxel, 4 * voxel, 1.0)
    vertices, normals = np.asarray(mesh.vertices), np.asarray(mesh.vertex_normals)
    # each face where its vertices (normal along the face's axis) are; its size from opposite faces
    for axis in range(3):
        low = np.median(vertices[normals[:, axis] < -0.95, axis])
        high = np.median(vertices[normals[:, axis] > 0.95, axis])
        assert abs(low - corner[axis]) < 0.25 * voxel and abs(high - corner[axis] - size[axis]) < 0.25 * voxel
        assert abs(high - low - size[axis]) < 0.25 * voxel
    # marching cubes rounds the edges a little: only there do vertices stray out of the box, by < 2.5 voxels
    outside = np.linalg.norm(np.maximum(corner - vertices, 0) + np.maximum(vertices - corner - size, 0), axis=1)
    assert np.mean(outside > voxel) < 0.005 and outside.max() < 2.5 * voxel


def test_one_view_is_fused_along_the_rays_through_integer_pixel_centres():
    # coarse pixels: half a pixel is 2.5 mm on the sphere, ten times what is allowed here
    camera = PinholeCamera(160, 120, 80.0, 80.0, 79.5, 59.5)
    centre = np.array([0.0, 0.0, 0.05])
    T_world_camera = look_at(centre + 0.4 * np.array([0.6, 0.2, 0.77]) / np.linalg.norm([0.6, 0.2, 0.77]), centre)
    depth, _ = raycast([sphere(0.05, centre)], camera, T_world_camera)
    vertices = np.asarray(fuse_depth_frames(camera, [depth], [T_world_camera], 0.002, 0.008, 1.0).vertices)
    fitted_centre, _ = fit_sphere(vertices)
    error_camera = invert_transform(T_world_camera)[:3, :3] @ (fitted_centre - centre)
    assert np.all(np.abs(error_camera[:2]) < 0.25e-3), error_camera


def test_fusion_rejects_bad_input():
    depth = np.full((CAMERA.height, CAMERA.width), 0.5, dtype=np.float32)
    with pytest.raises(ValueError, match=r"T_world_cameras: expected 2 poses"):
        fuse_depth_frames(CAMERA, [depth, depth], [np.eye(4)], 0.002, 0.008, 1.0)
    with pytest.raises(ValueError, match=r"depths_m\[0\]: expected shape \(120, 160\).*\(60, 80\)"):
        fuse_depth_frames(CAMERA, [depth[:60, :80]], [np.eye(4)], 0.002, 0.008, 1.0)
    with pytest.raises(ValueError, match=r"sdf_trunc_m"):
        fuse_depth_frames(CAMERA, [depth], [np.eye(4)], 0.002, 0.001, 1.0)
    with pytest.raises(ValueError, match=r"2 depth images \(0 readings within max_depth_m = 0.4 m\) produced no"):
        fuse_depth_frames(CAMERA, [depth, depth], [np.eye(4)] * 2, 0.002, 0.008, 0.4)


# --------------------------------------------------------------------------- table, shoe, samples, chamfer


def test_table_and_floating_pieces_are_removed():
    table = box([0.8, 0.8, 0.02], [-0.4, -0.4, -0.02])
    size, corner = np.array([0.1, 0.06, 0.05]), np.array([-0.05, -0.03, 0.0])
    floater_centre = np.array([0.09, 0.08, 0.06])
    meshes = [table, box(size, corner), sphere(0.015, floater_centre)]
    poses = orbit([0.0, 0.0, 0.03], 0.45, [35, 65], 6)
    depths = [raycast(meshes, CAMERA, T)[0] for T in poses]
    voxel, table_distance = 0.003, 0.006
    fused = fuse_depth_frames(CAMERA, depths, poses, voxel, 4 * voxel, 1.0)
    above = remove_table(fused, table_distance)
    assert np.asarray(above.vertices)[:, 2].min() > table_distance
    assert np.linalg.norm(np.asarray(above.vertices) - floater_centre, axis=1).min() < 0.016  # still there
    shoe = np.asarray(largest_component(above).vertices)
    assert np.linalg.norm(shoe - floater_centre, axis=1).min() > 0.03
    np.testing.assert_allclose(shoe[:, :2].min(axis=0), corner[:2], atol=voxel)
    np.testing.assert_allclose(shoe.max(axis=0), corner + size, atol=voxel)
    with pytest.raises(ValueError, match="above z = 0.2 m"):
        remove_table(fused, 0.2)


def test_sample_template_is_deterministic_and_on_the_surface():
    radius, centre = 0.05, np.array([0.0, 0.1, 0.2])
    mesh = sphere(radius, centre).compute_vertex_normals()
    points, normals, colours = sample_template(mesh, 500, seed=3)
    again, _, _ = sample_template(mesh, 500, seed=3)
    other, _, _ = sample_template(mesh, 500, seed=4)
    assert points.shape == normals.shape == (500, 3) and colours is None
    np.testing.assert_array_equal(points, again)
    assert not np.array_equal(points, other)
    np.testing.assert_allclose(np.linalg.norm(points - centre, axis=1), radius, atol=2e-4)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    assert np.min(np.sum(normals * (points - centre), axis=1) / radius) > 0.99
    # Poisson-disk: no two samples closer than a fraction of the mean spacing
    spacing = np.sqrt(4 * np.pi * radius**2 / 500)
    distances = np.linalg.norm(points[:, None] - points[None], axis=2) + np.eye(500)
    assert distances.min() > 0.3 * spacing


def test_chamfer_distance_follows_its_definition():
    grid = np.stack(np.meshgrid(np.arange(20) * 0.01, np.arange(20) * 0.01, [0.0]), axis=-1).reshape(-1, 3)
    a = np.concatenate([grid, [[0.0, 0.0, 0.011]]])
    b = grid + [0.0, 0.0, 0.001]
    result = chamfer_distance_m(a, b)
    union = np.concatenate([np.full(400, 0.001), [0.010], np.full(400, 0.001)])
    assert result["mean"] == pytest.approx(union.mean())
    assert result["p95"] == pytest.approx(np.percentile(union, 95))
    assert result["a_to_b_mean"] == pytest.approx((400 * 0.001 + 0.010) / 401)
    assert result["b_to_a_mean"] == pytest.approx(0.001)
    with pytest.raises(ValueError, match=r"points_b: expected shape \(N, 3\), got \(4, 2\)"):
        chamfer_distance_m(a, np.zeros((4, 2)))


def test_the_chamfer_sampling_floor_is_a_quarter_millimetre():
    mesh = sphere(0.05, [0.0, 0.0, 0.0])
    first, second = sample_surface_m(mesh, CHAMFER_POINTS_PER_M2, 0), sample_surface_m(mesh, CHAMFER_POINTS_PER_M2, 1)
    assert len(first) == int(np.ceil(mesh.get_surface_area() * CHAMFER_POINTS_PER_M2))
    assert 0.2e-3 < chamfer_distance_m(first, second)["mean"] < 0.3e-3


def test_visibility_and_template_frame():
    mesh = sphere(0.05, [0.0, 0.0, 0.0])
    T_world_camera = look_at([0.0, 0.0, 0.5], [0.0, 0.0, 0.0], up_world=(0.0, 1.0, 0.0))
    points = np.array([[0.0, 0.0, 0.05], [0.05, 0.0, 0.0], [0.0, 0.0, -0.05], [0.0, 0.03, 0.04]])
    seen = visible_from_cameras(points, mesh, CAMERA, [T_world_camera], 0.0005)
    np.testing.assert_array_equal(seen, [True, False, False, True])  # the rim at z = 0 is hidden by the cap
    T = template_frame(np.array([[0.0, 1.0, 2.0], [1.0, 3.0, 2.5], [0.5, 2.0, 2.2]]))
    np.testing.assert_allclose(T, make_transform(np.eye(3), [0.5, 2.0, 2.25]))


# --------------------------------------------------------------------------- descriptor colouring


def test_colouring_ignores_views_where_the_point_is_occluded():
    target = sphere(0.03, [0.0, 0.0, 0.0])
    point_top = np.array([0.0, 0.0, 0.03])
    point_bottom = np.array([0.0, 0.0, -0.03])  # the sphere hides it from every camera
    poses = orbit(point_top, 0.5, [60], 3)
    # an occluder halfway between camera 2 and the top point
    halfway = 0.5 * (poses[2][:3, 3] + point_top)
    occluder = box([0.03, 0.03, 0.03], halfway - 0.015)
    depths, descriptor_images = [], []
    for k, T in enumerate(poses):
        depth, hit = raycast([target, occluder], CAMERA, T)
        descriptors = np.zeros((CAMERA.height, CAMERA.width, 3), dtype=np.float32)
        descriptors[hit == 0] = [k + 1, 10 * (k + 1), 100 * (k + 1)]
        descriptors[hit == 1] = -50.0
        depths.append(depth)
        descriptor_images.append(descriptors)
    points = np.stack([point_top, point_bottom, [0.0, 0.0, 5.0]])  # the last is behind every camera
    mean, views_seen = colour_vertices(points, CAMERA, depths, poses, descriptor_images, 0.005)
    np.testing.assert_array_equal(views_seen, [2, 0, 0])
    np.testing.assert_allclose(mean[0], [1.5, 15.0, 150.0])
    assert mean.dtype == np.float32 and np.isnan(mean[1:]).all()
    # with a margin that lets the occluder through, camera 2 counts and brings its occluder descriptor
    loose, loose_seen = colour_vertices(points[:1], CAMERA, depths, poses, descriptor_images, 1.0)
    assert loose_seen[0] == 3
    np.testing.assert_allclose(loose[0], np.array([1 + 2 - 50, 10 + 20 - 50, 100 + 200 - 50]) / 3, rtol=1e-6)


def test_colouring_samples_the_nearest_pixel_centre():
    camera = PinholeCamera(40, 30, 100.0, 100.0, 19.5, 14.5)
    depth = np.ones((30, 40), dtype=np.float32)
    v, u = np.mgrid[0:30, 0:40]
    descriptors = np.stack([u, v], axis=-1).astype(np.float32)
    uv = np.array([[10.4, 20.6], [10.5, 3.49], [-0.4, 0.0], [-0.6, 0.0], [39.49, 29.49], [39.5, 0.0]])
    points = np.concatenate([(uv - [19.5, 14.5]) / 100.0, np.ones((len(uv), 1))], axis=1)
    mean, seen = colour_vertices(points, camera, [depth], [np.eye(4)], [descriptors], 0.001)
    np.testing.assert_array_equal(seen, [1, 1, 1, 0, 1, 0])
    np.testing.assert_allclose(mean[seen == 1], [[10, 21], [11, 3], [0, 0], [39, 29]])
    undescribed = descriptors.copy()
    undescribed[21, 10] = np.nan  # the first point's pixel, outside a crop network's box
    mean, seen = colour_vertices(points, camera, [depth], [np.eye(4)], [undescribed], 0.001)
    np.testing.assert_array_equal(seen, [0, 1, 1, 0, 1, 0])
    assert np.isnan(mean[0]).all() and np.isfinite(mean[1]).all()
    with pytest.raises(ValueError, match=r"descriptor_images\[0\]: expected shape \(30, 40, D\).*got \(30, 40\)"):
        colour_vertices(points, camera, [depth], [np.eye(4)], [depth], 0.001)
    with pytest.raises(ValueError, match=r"T_world_cameras: expected 1 entries"):
        colour_vertices(points, camera, [depth], [], [descriptors], 0.001)


def test_descriptors_to_colour():
    rng = np.random.default_rng(0)
    for dim in (1, 3, 8):
        rgb = descriptors_to_colour(rng.normal(size=(500, dim)))
        assert rgb.shape == (500, 3)
        used = min(dim, 3)
        np.testing.assert_allclose(rgb[:, :used].min(axis=0), 0.0)
        np.testing.assert_allclose(rgb[:, :used].max(axis=0), 1.0)
        assert np.all(rgb[:, used:] == 0.0)
        # the 1st-99th percentile range spans [0, 1]: about 1 % of the points clip at each end
        assert 0.005 < np.mean(rgb[:, 0] == 0.0) < 0.02
    assert descriptors_to_colour(rng.normal(size=(4, 6, 3))).shape == (4, 6, 3)
    # NaN descriptors (outside a crop network's box) are white; the others keep their scale
    partly = rng.normal(size=(500, 3))
    partly[:100] = np.nan
    rgb = descriptors_to_colour(partly)
    assert np.all(rgb[:100] == 1.0)
    np.testing.assert_allclose(rgb[100:], descriptors_to_colour(partly[100:]))
    with pytest.raises(ValueError, match="some finite"):
        descriptors_to_colour(np.full((3, 3), np.nan))


# --------------------------------------------------------------------------- real data


def test_real_frames_fuse_to_a_surface_that_agrees_with_every_depth_image():
    rgbd, intrinsics = REALDATA / "RGBD", REALDATA / "camera_primesense.json"
    if not rgbd.is_dir() or not intrinsics.is_file():
        pytest.skip(f"real RGB-D test data not found: {rgbd} and {intrinsics}")
    camera = read_open3d_intrinsics(intrinsics)
    poses = read_trajectory_log(rgbd / "trajectory.log")
    depths = [read_depth_m(path) for path in sorted((rgbd / "depth").glob("*.png"))]
    colours = [read_rgb(path) for path in sorted((rgbd / "color").glob("*.jpg"))]
    assert len(depths) == len(colours) == len(poses) == 5
    mesh = fuse_depth_frames(camera, depths, poses, 0.01, 0.04, 3.0, colours=colours)
    # the fused surface ray-cast into each frame, against that frame's own reading, where both exist
    for k, (depth, T_world_camera) in enumerate(zip(depths, poses)):
        fused_depth, _ = raycast([mesh], camera, T_world_camera)
        measured = (depth > 0) & (depth <= 3.0)
        both = measured & (fused_depth > 0)
        assert both.sum() > 0.9 * measured.sum(), k
        assert np.median(np.abs(fused_depth[both] - depth[both])) < 0.01, k


# --------------------------------------------------------------------------- the stage


def test_frames_are_evenly_spaced():
    assert evenly_spaced(list(range(30)), 4) == [0, 10, 19, 29]
    assert evenly_spaced([3, 5, 8], 1) == [3]
    assert evenly_spaced([3, 5, 8], 30) == [3, 5, 8]


@pytest.fixture(scope="module")
def ci_template(tmp_path_factory):
    """A ci single-shoe scene (160x120, sensor noise on), its template and the settings used."""
    root = tmp_path_factory.mktemp("fusion")
    cfg = compose(["profile=ci", "objects.num_objects=1", "render_single.num_scenes=1"])
    make_objects(cfg.objects, root / "models", root / "models_info.json")
    render_single_scenes(cfg.render, cfg.render_single, root / "models", root / "single")
    save_descriptor_net(root / "model.pt", build_descriptor_net(cfg.descriptors), cfg.descriptors)
    metrics = fuse_template(
        cfg.fuse_template, cfg.descriptors, root / "single", root / "model.pt", root / "models", root / "template"
    )
    return cfg, root, metrics


def test_template_matches_the_true_shoe(ci_template):
    cfg, root, metrics = ci_template
    c = cfg.fuse_template
    assert metrics["frames"] == min(c.frames, cfg.render_single.views_per_scene)
    assert metrics["points"] + metrics["dropped_unseen"] == c.num_points
    assert metrics["dropped_unseen"] < 0.2 * c.num_points
    # measured at 160x120, 4 frames, 4 mm voxels: mean 1.2 mm, p95 4.0 mm
    assert metrics["chamfer_mean_mm"] < 2.5
    assert metrics["chamfer_p95_mm"] < 8.0
    assert metrics["fusion_seconds"] > 0
    for name in ("template.ply", "descriptors.npy", "template.json", "template.png"):
        assert (root / "template" / name).is_file()


def test_read_template_round_trip_and_frame(ci_template):
    cfg, root, metrics = ci_template
    template = read_template(root / "template")
    n = metrics["points"]
    assert template.points_m.shape == template.normals.shape == (n, 3)
    channels = descriptor_channels(cfg.descriptors.descriptor_dim, cfg.descriptors.object_coordinates)
    assert template.descriptors.shape == (n, channels)
    assert template.descriptors.dtype == np.float32 and np.isfinite(template.descriptors).all()
    np.testing.assert_allclose(np.linalg.norm(template.normals, axis=1), 1.0, atol=1e-6)
    np.testing.assert_allclose(template.points_m.min(axis=0) + template.points_m.max(axis=0), 0.0, atol=1e-9)
    np.testing.assert_allclose(template.T_world_template[:3, :3], np.eye(3))
    scene_dir = sorted((root / "single").iterdir())[0]
    assert template.metadata["scene"] == scene_dir.name
    assert template.metadata["frames"] == [0, 1, 2, 3]  # ci: all 4 views
    assert template.colours.shape == (n, 3) and 0 <= template.colours.min() and template.colours.max() <= 1
    # T_world_template puts the points on the true shoe (ground truth is used here only)
    truth = read_yaml(scene_dir / GROUND_TRUTH_DIR / "object.yaml")
    assert template.metadata["obj_id"] == truth["obj_id"]
    model = read_model(model_path(root / "models", truth["obj_id"]))
    true_mesh = o3d.t.geometry.RaycastingScene()
    true_mesh.add_triangles(
        o3d.core.Tensor(transform_points(np.array(truth["T_world_object"]), model.vertices_m).astype(np.float32)),
        o3d.core.Tensor(model.triangles.astype(np.uint32)),
    )
    points_world = transform_points(template.T_world_template, template.points_m)
    distances = true_mesh.compute_distance(o3d.core.Tensor(points_world.astype(np.float32))).numpy()
    assert np.median(distances) < 0.002


def test_write_template_replaces_an_earlier_template(ci_template, tmp_path):
    _, root, _ = ci_template
    folder = tmp_path / "template"
    shutil.copytree(root / "template", folder)
    template = read_template(folder)
    subset = FusedTemplate(
        template.points_m[:100],
        template.normals[:100],
        template.colours[:100],
        template.descriptors[:100] + 1,
        template.T_world_template,
        {**template.metadata, "points": 100},
    )
    write_template(subset, np.zeros((12, 16, 3), dtype=np.uint8), folder)
    again = read_template(folder)
    np.testing.assert_allclose(again.points_m, subset.points_m, atol=1e-12)
    np.testing.assert_allclose(again.normals, subset.normals, atol=1e-12)
    np.testing.assert_allclose(again.colours, subset.colours, atol=0.5 / 255)  # 8-bit in the PLY
    np.testing.assert_array_equal(again.descriptors, subset.descriptors)
    names = ["descriptors.npy", "template.json", "template.ply", "template.png"]
    assert sorted(path.name for path in folder.iterdir()) == names  # no temporary files left


def test_bad_template_folders_and_settings(ci_template, tmp_path):
    cfg, root, _ = ci_template
    broken = tmp_path / "no_descriptors"
    shutil.copytree(root / "template", broken)
    (broken / "descriptors.npy").unlink()
    with pytest.raises(DataFileError, match="descriptors.npy: file not found"):
        read_template(broken)
    mismatched = tmp_path / "mismatched"
    shutil.copytree(root / "template", mismatched)
    np.save(mismatched / "descriptors.npy", np.load(mismatched / "descriptors.npy")[:-1])
    with pytest.raises(DataFileError, match="one row per point of template.ply"):
        read_template(mismatched)
    corrupt = tmp_path / "corrupt"
    shutil.copytree(root / "template", corrupt)
    (corrupt / "template.ply").write_bytes(b"ply\nnot really\n")
    with pytest.raises(DataFileError, match="template.ply: expected a PLY point cloud with normals"):
        read_template(corrupt)
    (corrupt / "template.json").unlink()
    with pytest.raises(DataFileError, match="template.json: file not found"):
        read_template(corrupt)
    bad_scene = compose(["profile=ci", "fuse_template.scene=3"]).fuse_template
    with pytest.raises(ConfigError, match=r"fuse_template.scene = 3: expected an index below the 1 scenes"):
        fuse_template(bad_scene, cfg.descriptors, root / "single", root / "model.pt", root / "models", tmp_path / "out")
    assert not (tmp_path / "out").exists()


def test_extra_templates_are_fused_listed_and_read_back(ci_template, tmp_path):
    """``extra_scenes``: each fused into ``extra/<scene>``, listed in the first's template.json and read
    after it; a stale ``extra`` folder goes when the stage runs without them."""
    cfg, root, _ = ci_template
    single = tmp_path / "single"
    single.mkdir()
    scene_dir = sorted((root / "single").iterdir())[0]
    for name in ("a_scene", "b_scene"):  # one scene under two names: two single-shoe scenes
        (single / name).symlink_to(scene_dir, target_is_directory=True)
    settings = dataclasses.replace(cfg.fuse_template, scene=0, extra_scenes=[1])
    fuse_template(settings, cfg.descriptors, single, root / "model.pt", None, tmp_path / "template")
    first, extra = read_templates(tmp_path / "template")
    assert first.metadata["extra_templates"] == ["extra/b_scene"] and extra.metadata["scene"] == "b_scene"
    np.testing.assert_allclose(extra.points_m, first.points_m, atol=1e-9)  # the same scene, the same seed
    assert sorted(p.name for p in (tmp_path / "template" / "extra").iterdir()) == ["b_scene"]
    fuse_template(
        dataclasses.replace(settings, extra_scenes=[]),
        cfg.descriptors,
        single,
        root / "model.pt",
        None,
        tmp_path / "template",
    )
    assert len(read_templates(tmp_path / "template")) == 1 and not (tmp_path / "template" / "extra").exists()
    with pytest.raises(ConfigError, match=r"fuse_template.extra_scenes = 2: expected an index below the 2 scenes"):
        fuse_template(
            dataclasses.replace(settings, extra_scenes=[2]),
            cfg.descriptors,
            single,
            root / "model.pt",
            None,
            tmp_path / "other",
        )
    with pytest.raises(ConfigError, match=r"fuse_template.extra_scenes = \[0\]: expected scene indices >= 0"):
        compose(["profile=ci", "fuse_template.extra_scenes=[0]"])


def test_bad_extra_template_lists(ci_template, tmp_path):
    _, root, _ = ci_template
    folder = tmp_path / "template"
    shutil.copytree(root / "template", folder)
    metadata = read_json(folder / "template.json")
    write_json(folder / "template.json", {**metadata, "extra_templates": ["extra/gone"]})
    with pytest.raises(DataFileError, match="extra/gone: expected a template folder"):
        read_templates(folder)
    write_json(folder / "template.json", {**metadata, "extra_templates": "extra/gone"})
    with pytest.raises(DataFileError, match="template.json: extra_templates: expected a list of folder names"):
        read_templates(folder)


def test_class_templates_move_each_extra_template_into_the_first_ones_frame(ci_template, tmp_path):
    """An extra template in a template frame of its own (the same shoe, its points moved by D and its
    T_world_template by D^-1, so the same world points) comes back on the first template's points."""
    cfg, root, _ = ci_template
    folder = tmp_path / "template"
    shutil.copytree(root / "template", folder)
    first = read_template(folder)
    D = make_transform(axis_angle_to_matrix(np.array([0.3, -1.0, 0.5]), 2.0), np.array([0.05, -0.1, 0.02]))
    T_world_moved = first.T_world_template @ invert_transform(D)
    metadata = {**first.metadata, "T_world_template": T_world_moved.tolist()}
    moved = FusedTemplate(
        transform_points(D, first.points_m),
        rotate_vectors(D, first.normals),
        first.colours,
        first.descriptors,
        T_world_moved,
        metadata,
    )
    write_template(moved, np.zeros((12, 16, 3), dtype=np.uint8), folder / "extra" / "moved")
    write_json(folder / "template.json", {**first.metadata, "extra_templates": ["extra/moved"]})
    templates = class_templates(folder, root / "single", cfg.registration)
    assert len(templates.points_m) == 2 and all(len(t) == 2 for t in templates.registration.values())
    np.testing.assert_allclose(templates.points_m[1], templates.points_m[0], atol=1e-9)
    don, don_moved = templates.registration["don"]
    np.testing.assert_allclose(don_moved.points_m, don.points_m, atol=1e-9)
    np.testing.assert_allclose(don_moved.normals, don.normals, atol=1e-9)
    np.testing.assert_allclose(don_moved.centre_m, don.centre_m, atol=1e-12)
    oracle, oracle_moved = templates.registration["oracle"]  # the object coordinates, whichever frame
    np.testing.assert_allclose(oracle_moved.descriptors, oracle.descriptors, atol=1e-9)
