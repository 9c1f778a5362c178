"""Tests of the ray-cast renderer and the depth sensor model against analytic geometry.

Scenes are small (160x120, the ``ci`` camera); the world's table top is z = 0, z up.
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np
import pytest

from shoepose.config import compose
from shoepose.geometry.camera import PinholeCamera, camera_rays, project
from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.transforms import (
    axis_angle_to_matrix,
    invert_transform,
    look_at,
    make_transform,
    transform_points,
)
from shoepose.synth.renderer import (
    MESH_CASTERS_KEPT,
    Light,
    MeshCasters,
    PlacedObject,
    SceneRenderer,
    Table,
    random_light,
    random_table,
)
from shoepose.synth.sensor import apply_depth_sensor, axial_noise_std_m, depth_edges

BACKGROUND = (200, 205, 210)
PLAIN_TABLE = Table(2.0, "plain", (0.6, 0.55, 0.5), (0.5, 0.45, 0.4), 0.3, seed=1)
OVERHEAD_LIGHT = Light(np.array([0.0, 0.0, 1.0]), intensity=0.8, ambient=0.3, shadows=False)


# --------------------------------------------------------------------------- test meshes


def icosphere(radius_m: float, subdivisions: int, color=(0.8, 0.8, 0.8)) -> ObjectMesh:
    """A sphere centred at the origin: an icosahedron split ``subdivisions`` times, 20 * 4^n triangles."""
    phi = (1 + 5**0.5) / 2
    vertices = np.array(
        [
            [-1, phi, 0],
            [1, phi, 0],
            [-1, -phi, 0],
            [1, -phi, 0],
            [0, -1, phi],
            [0, 1, phi],
            [0, -1, -phi],
            [0, 1, -phi],
            [phi, 0, -1],
            [phi, 0, 1],
            [-phi, 0, -1],
            [-phi, 0, 1],
        ],
        dtype=float,
    )
    triangles = np.array(
        [
            [0, 11, 5],
            [0, 5, 1],
            [0, 1, 7],
            [0, 7, 10],
            [0, 10, 11],
            [1, 5, 9],
            [5, 11, 4],
            [11, 10, 2],
            [10, 7, 6],
            [7, 1, 8],
            [3, 9, 4],
            [3, 4, 2],
            [3, 2, 6],
            [3, 6, 8],
            [3, 8, 9],
            [4, 9, 5],
            [2, 4, 11],
            [6, 2, 10],
            [8, 6, 7],
            [9, 8, 1],
        ]
    )
    vertices /= np.linalg.norm(vertices, axis=1, keepdims=True)
    for _ in range(subdivisions):
        edges = np.sort(triangles[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2), axis=1)
        unique_edges, edge_of = np.unique(edges, axis=0, return_inverse=True)
        midpoints = vertices[unique_edges].mean(axis=1)
        midpoints /= np.linalg.norm(midpoints, axis=1, keepdims=True)
        m = len(vertices) + edge_of.reshape(-1, 3)  # midpoints of edges (0,1), (1,2), (2,0)
        a, b, c = triangles.T
        triangles = np.concatenate(
            [
                np.stack(t, axis=1)
                for t in ((a, m[:, 0], m[:, 2]), (b, m[:, 1], m[:, 0]), (c, m[:, 2], m[:, 1]), tuple(m.T))
            ]
        )
        vertices = np.concatenate([vertices, midpoints])
    p0, p1, p2 = (vertices[triangles[:, k]] for k in range(3))
    inward = np.sum(np.cross(p1 - p0, p2 - p0) * p0, axis=1) < 0
    triangles[inward] = triangles[inward][:, ::-1]
    return ObjectMesh(vertices * radius_m, triangles, np.tile(color, (len(vertices), 1)).astype(float))


def box(size_m, color) -> ObjectMesh:
    """An axis-aligned box centred at the origin with sides ``size_m`` (3,); flat-shaded (4 vertices a face)."""
    half = np.asarray(size_m, dtype=float) / 2
    vertices, triangles = [], []
    for axis in range(3):
        for sign in (-1.0, 1.0):
            u, v = [(axis + 1) % 3, (axis + 2) % 3][:: int(sign)]  # u x v = sign * axis: outward
            corners = np.zeros((4, 3))
            corners[:, axis] = sign * half[axis]
            corners[:, u] = np.array([-1, 1, 1, -1]) * half[u]
            corners[:, v] = np.array([-1, -1, 1, 1]) * half[v]
            n = len(vertices) * 4
            vertices.append(corners)
            triangles += [[n, n + 1, n + 2], [n, n + 2, n + 3]]
    vertices = np.concatenate(vertices)
    return ObjectMesh(vertices, np.array(triangles), np.tile(color, (len(vertices), 1)).astype(float))


def at(x: float, y: float, z: float, axis=(0.0, 0.0, 1.0), angle_rad: float = 0.0) -> np.ndarray:
    """``T_world_object`` of an object at (x, y, z) metres rotated ``angle_rad`` about ``axis``."""
    return make_transform(axis_angle_to_matrix(axis, angle_rad), [x, y, z])


def preview_scene(rng: np.random.Generator) -> SceneRenderer:
    """A few coloured boxes and spheres on a random textured table."""
    objects = [
        PlacedObject(1, box([0.12, 0.08, 0.1], (0.8, 0.15, 0.1)), at(-0.08, 0.02, 0.0501, angle_rad=0.4)),
        PlacedObject(2, icosphere(0.06, 4, (0.1, 0.35, 0.85)), at(0.1, -0.05, 0.0601)),
        PlacedObject(3, box([0.06, 0.2, 0.04], (0.95, 0.8, 0.2)), at(0.08, 0.12, 0.0201, angle_rad=-0.3)),
        PlacedObject(4, icosphere(0.035, 3, (0.2, 0.7, 0.3)), at(-0.1, -0.12, 0.0351)),
    ]
    return SceneRenderer(objects, random_table(2.0, rng), BACKGROUND)


# --------------------------------------------------------------------------- fixtures and helpers


@pytest.fixture(scope="module")
def render_cfg():
    return compose(["profile=ci"]).render


@pytest.fixture(scope="module")
def camera(render_cfg) -> PinholeCamera:
    c = render_cfg.camera
    return PinholeCamera(c.width, c.height, c.fx, c.fy, c.cx, c.cy)


def world_rays(camera: PinholeCamera, T_world_camera: np.ndarray) -> np.ndarray:
    """(H, W, 3) world directions of the z = 1 camera rays."""
    return camera_rays(camera) @ T_world_camera[:3, :3].T


def pixel_of(camera: PinholeCamera, T_world_camera: np.ndarray, point_world) -> tuple[int, int]:
    """(row, column) of the pixel that sees ``point_world``."""
    uv, _ = project(camera, transform_points(invert_transform(T_world_camera), np.array([point_world])))
    u, v = np.rint(uv[0]).astype(int)
    return v, u


def render(renderer: SceneRenderer, camera, T_world_camera, light=OVERHEAD_LIGHT):
    return renderer.render(camera, T_world_camera, light, np.random.default_rng(0))


# --------------------------------------------------------------------------- geometry


def test_table_depth_is_the_analytic_plane_depth(camera):
    T_world_camera = look_at([0.3, -0.5, 0.6], [0.05, 0.02, 0.0])
    out = render(SceneRenderer([], PLAIN_TABLE, BACKGROUND), camera, T_world_camera)

    directions = world_rays(camera, T_world_camera)
    depth = -T_world_camera[2, 3] / directions[..., 2]  # the ray's z-depth equals its parameter
    xy = T_world_camera[:2, 3] + depth[..., None] * directions[..., :2]
    distance_inside_m = 1.0 - np.abs(xy).max(axis=-1)
    inside, outside = (depth > 0) & (distance_inside_m > 1e-3), (depth <= 0) | (distance_inside_m < -1e-3)
    assert outside.any(), "the view should show the table's far edge"
    assert np.all(out.instance_id[inside] == 0) and np.all(out.instance_id[outside] == -1)
    assert np.all(out.depth_m[outside] == 0)
    np.testing.assert_allclose(out.depth_m[inside], depth[inside], atol=1e-3, rtol=0)


def test_sphere_depth_is_the_analytic_ray_sphere_depth(camera):
    radius_m, centre = 0.1, np.array([0.0, 0.0, 0.12])
    mesh = icosphere(radius_m, 4)
    T_world_camera = look_at([0.25, -0.2, 0.35], centre)
    out = render(SceneRenderer([PlacedObject(1, mesh, at(*centre))], PLAIN_TABLE, BACKGROUND), camera, T_world_camera)

    d = world_rays(camera, T_world_camera)
    oc = T_world_camera[:3, 3] - centre
    a, b, c = np.sum(d * d, -1), 2 * np.sum(d * oc, -1), oc @ oc - radius_m**2
    discriminant = b * b - 4 * a * c
    hits_sphere = discriminant > 0
    depth = (-b - np.sqrt(np.where(hits_sphere, discriminant, 0))) / (2 * a)
    normals = (oc + depth[..., None] * d) / radius_m
    cos_incidence = -np.sum(normals * d, -1) / np.sqrt(a)

    # The inscribed polyhedron lies at most `gap` inside the sphere; along a ray meeting the surface
    # at incidence cos >= 0.5 that is at most 2 * gap of depth.
    p0, p1, p2 = (mesh.vertices_m[mesh.triangles[:, k]] for k in range(3))
    face_normals = np.cross(p1 - p0, p2 - p0)
    gap_m = radius_m - np.min(np.sum(face_normals * p0, 1) / np.linalg.norm(face_normals, axis=1))
    assert 2 * gap_m < 1e-3
    on_sphere = out.instance_id == 1
    assert np.all(hits_sphere[on_sphere])
    assert np.all(out.depth_m[on_sphere] >= depth[on_sphere] - 1e-5)
    interior = hits_sphere & (cos_incidence > 0.5)
    assert np.all(on_sphere[interior])
    np.testing.assert_allclose(out.depth_m[interior], depth[interior], atol=2 * gap_m + 1e-5, rtol=0)
    # Smooth normals follow the sphere's own within a couple of degrees.
    normals_camera = normals @ T_world_camera[:3, :3]
    assert np.all(np.sum(out.normals_camera[interior] * normals_camera[interior], -1) > np.cos(np.radians(2)))


@pytest.fixture(scope="module")
def occluded_scene():
    """A box (1) in front of a sphere (2) that it partly hides, on the table, and the camera pose."""
    objects = [
        PlacedObject(1, box([0.1, 0.1, 0.16], (0.8, 0.2, 0.2)), at(0.0, -0.12, 0.0801, angle_rad=0.3)),
        PlacedObject(2, icosphere(0.08, 3), at(0.02, 0.1, 0.0801)),
    ]
    return objects, look_at([0.05, -0.6, 0.35], [0.0, 0.0, 0.08])


def test_instance_ids_are_the_nearest_hit_and_masks_agree(camera, occluded_scene):
    objects, T_world_camera = occluded_scene
    renderer = SceneRenderer(objects, PLAIN_TABLE, BACKGROUND)
    out = render(renderer, camera, T_world_camera)

    # Each geometry alone: its depth, inf where it is not hit; the nearest one must win.
    alone = [SceneRenderer([], PLAIN_TABLE, BACKGROUND)] + [SceneRenderer([o], None, BACKGROUND) for o in objects]
    depths = np.stack([render(r, camera, T_world_camera).depth_m for r in alone])
    depths[depths == 0] = np.inf
    expected = np.where(np.isfinite(depths.min(0)), depths.argmin(0), -1)
    np.testing.assert_array_equal(out.instance_id, expected)

    for k, single in zip((1, 2), alone[1:]):
        silhouette = renderer.silhouette(camera, T_world_camera, k)
        np.testing.assert_array_equal(silhouette, render(single, camera, T_world_camera).instance_id == k)
        assert np.all(silhouette[out.instance_id == k])
    np.testing.assert_array_equal(renderer.silhouette(camera, T_world_camera, 1), out.instance_id == 1)
    visible_sphere = np.sum(out.instance_id == 2)
    assert 0 < visible_sphere < 0.8 * np.sum(renderer.silhouette(camera, T_world_camera, 2))


def test_object_coords_are_the_back_projected_depth_in_the_object_frame(camera):
    size_m = np.array([0.14, 0.1, 0.06])
    T_world_object = at(0.02, -0.01, 0.08, axis=(1.0, 0.5, 0.2), angle_rad=0.7)
    T_world_camera = look_at([-0.2, -0.35, 0.4], [0.0, 0.0, 0.06])
    renderer = SceneRenderer([PlacedObject(3, box(size_m, (0.5, 0.5, 0.5)), T_world_object)], PLAIN_TABLE, BACKGROUND)
    out = render(renderer, camera, T_world_camera)

    on_object = out.instance_id == 3
    assert on_object.sum() > 500
    points_camera = camera_rays(camera)[on_object] * out.depth_m[on_object, None]
    points_object = transform_points(invert_transform(T_world_object) @ T_world_camera, points_camera)
    np.testing.assert_allclose(out.object_coords_m[on_object], points_object, atol=1e-3, rtol=0)
    # They lie on the box's surface, and are NaN wherever the pixel shows no object.
    np.testing.assert_allclose(np.max(np.abs(out.object_coords_m[on_object]) / (size_m / 2), axis=1), 1.0, atol=1e-4)
    assert np.all(np.isnan(out.object_coords_m[~on_object]))


# --------------------------------------------------------------------------- normals and shading


def test_normals_are_unit_and_face_the_camera(camera, occluded_scene):
    objects, T_world_camera = occluded_scene
    out = render(SceneRenderer(objects, PLAIN_TABLE, BACKGROUND), camera, T_world_camera)
    hit = out.instance_id >= 0
    assert (~hit).any()
    np.testing.assert_allclose(np.linalg.norm(out.normals_camera[hit], axis=-1), 1.0, atol=1e-5)
    assert np.all(np.sum(out.normals_camera[hit] * camera_rays(camera)[hit], axis=-1) < 0)
    assert np.all(out.normals_camera[~hit] == 0) and np.all(out.depth_m[~hit] == 0)
    assert np.all(out.rgb[~hit] == BACKGROUND)


def test_surfaces_facing_the_light_are_brighter(camera):
    centre = np.array([0.0, 0.0, 0.2])
    T_world_camera = look_at([0.0, -0.5, 0.2], centre)
    light = Light(np.array([0.0, -0.6, 0.8]), intensity=0.8, ambient=0.3, shadows=False)
    renderer = SceneRenderer([PlacedObject(1, icosphere(0.1, 3), at(*centre))], None, BACKGROUND)
    out = render(renderer, camera, T_world_camera, light)

    normals_world = out.normals_camera @ T_world_camera[:3, :3].T
    n_dot_l = normals_world @ light.direction_world
    brightness = out.rgb.astype(float).mean(-1)
    on_sphere = out.instance_id == 1
    facing, away = on_sphere & (n_dot_l > 0.7), on_sphere & (n_dot_l < -0.1)
    assert facing.sum() > 100 and away.sum() > 100
    assert brightness[facing].min() > brightness[away].max() + 40


def test_shadows_darken_the_table_behind_an_object(camera):
    centre = np.array([0.0, 0.0, 0.11])
    direction = np.array([1.0, 0.0, 1.0]) / np.sqrt(2)
    T_world_camera = look_at([0.0, -0.6, 0.8], [0.0, 0.0, 0.0])
    renderer = SceneRenderer([PlacedObject(1, icosphere(0.1, 3), at(*centre))], PLAIN_TABLE, BACKGROUND)
    lit = render(renderer, camera, T_world_camera, Light(direction, 0.8, 0.3, shadows=False))
    shadowed = render(renderer, camera, T_world_camera, Light(direction, 0.8, 0.3, shadows=True))

    shadow_centre = (
        centre - centre[2] / direction[2] * direction
    )  # where the ray to the light meets the sphere's centre
    row, col = pixel_of(camera, T_world_camera, shadow_centre)
    assert shadowed.instance_id[row, col] == 0
    assert np.all(shadowed.rgb[row, col].astype(int) < lit.rgb[row, col].astype(int) - 30)
    far_row, far_col = pixel_of(camera, T_world_camera, [0.3, 0.1, 0.0])
    np.testing.assert_array_equal(shadowed.rgb[far_row, far_col], lit.rgb[far_row, far_col])


def test_random_light_and_table_follow_the_config(render_cfg):
    rng = np.random.default_rng(3)
    lighting = render_cfg.lighting
    for _ in range(20):
        light = random_light(lighting, rng)
        elevation_deg = np.degrees(np.arcsin(light.direction_world[2]))
        assert lighting.elevation_deg_range[0] - 1e-9 <= elevation_deg <= lighting.elevation_deg_range[1] + 1e-9
        assert lighting.intensity_range[0] <= light.intensity <= lighting.intensity_range[1]
        assert lighting.ambient_range[0] <= light.ambient <= lighting.ambient_range[1]
    textures = {random_table(2.0, rng).texture for _ in range(40)}
    assert textures == {"wood", "tiles", "mottled", "plain"}
    table = random_table(2.0, np.random.default_rng(5))
    xy = np.random.default_rng(0).uniform(-1, 1, (500, 2))
    np.testing.assert_array_equal(table.albedo_srgb(xy), random_table(2.0, np.random.default_rng(5)).albedo_srgb(xy))


def test_bad_arguments_name_the_shape(camera, render_cfg):
    renderer = SceneRenderer([], PLAIN_TABLE, BACKGROUND)
    with pytest.raises(ValueError, match=r"T_world_camera: expected shape \(4, 4\), got \(3, 4\)"):
        renderer.render(camera, np.eye(4)[:3], OVERHEAD_LIGHT, np.random.default_rng(0))
    with pytest.raises(ValueError, match=r"depth_m: expected shape \(120, 160\).*got \(10, 10\)"):
        apply_depth_sensor(
            np.zeros((10, 10)), np.zeros((10, 10, 3)), camera, render_cfg.sensor, np.random.default_rng(0)
        )
    with pytest.raises(ValueError, match="distinct instance ids"):
        SceneRenderer([PlacedObject(1, box([0.1] * 3, (1, 1, 1)), np.eye(4))] * 2, None, BACKGROUND)


def test_preview_scene_renders_every_object(tmp_path):
    camera = PinholeCamera(320, 240, 262.5, 262.5, 159.5, 119.5)
    T_world_camera = look_at([0.35, -0.45, 0.4], [0.0, 0.0, 0.03])
    light = Light(np.array([-0.4, -0.3, 0.866]) / np.linalg.norm([-0.4, -0.3, 0.866]), 0.85, 0.35, shadows=True)
    out = preview_scene(np.random.default_rng(7)).render(camera, T_world_camera, light, np.random.default_rng(0), 2.0)
    assert set(np.unique(out.instance_id)) == {-1, 0, 1, 2, 3, 4}
    assert (out.rgb == 255).mean() < 0.01
    path = tmp_path / "render_preview.png"
    cv2.imwrite(str(path), out.rgb[..., ::-1])
    np.testing.assert_array_equal(cv2.imread(str(path))[..., ::-1], out.rgb)


# --------------------------------------------------------------------------- the depth sensor


def overhead_plane(camera: PinholeCamera, height_m: float):
    """Exact depth and normals of the table seen straight down from ``height_m``."""
    T_world_camera = look_at([0.0, 0.0, height_m], [0.0, 0.0, 0.0], up_world=(0.0, 1.0, 0.0))
    out = render(SceneRenderer([], PLAIN_TABLE, BACKGROUND), camera, T_world_camera)
    assert np.all(out.instance_id == 0)
    return out.depth_m, out.normals_camera


def test_sensor_off_returns_the_exact_depth(camera, render_cfg):
    depth, normals = overhead_plane(camera, 0.7)
    off = dataclasses.replace(render_cfg.sensor, enabled=False)
    result = apply_depth_sensor(depth, normals, camera, off, np.random.default_rng(0))
    assert result.dtype == np.float32
    np.testing.assert_array_equal(result, depth)


def test_sensor_noise_grows_with_depth(camera, render_cfg):
    cfg = render_cfg.sensor
    measured = {}
    for height_m in (0.5, 1.5):
        depth, normals = overhead_plane(camera, height_m)
        noisy = apply_depth_sensor(depth, normals, camera, cfg, np.random.default_rng(1))
        assert np.all(noisy > 0)
        measured[height_m] = np.std(noisy - depth)
        # Rounding adds a uniform error of variance q^2 / 12 to the Gaussian axial noise.
        expected = np.sqrt(axial_noise_std_m(height_m, cfg) ** 2 + cfg.quantisation_m**2 / 12)
        assert measured[height_m] == pytest.approx(expected, rel=0.1)
    assert measured[1.5] > 2 * measured[0.5]


def test_sensor_drops_grazing_and_edge_readings_and_quantises(camera, render_cfg):
    cfg = render_cfg.sensor
    objects = [PlacedObject(1, box([0.15, 0.15, 0.1], (0.5, 0.5, 0.5)), at(0.0, 0.25, 0.0501))]
    T_world_camera = look_at([0.0, -0.6, 0.1], [0.0, 0.5, 0.0])  # low over the table: grazing far away
    out = render(SceneRenderer(objects, PLAIN_TABLE, BACKGROUND), camera, T_world_camera)
    sensed = apply_depth_sensor(out.depth_m, out.normals_camera, camera, cfg, np.random.default_rng(2))

    rays = camera_rays(camera)
    cos_incidence = -np.sum(out.normals_camera * rays, -1) / np.linalg.norm(rays, axis=-1)
    angle_deg = np.degrees(np.arccos(np.clip(cos_incidence, -1, 1)))
    grazing = (out.depth_m > 0) & (angle_deg > cfg.grazing_angle_deg)
    edges = depth_edges(out.depth_m.astype(np.float64), cfg.edge_jump_m)
    clear = (out.depth_m > 0) & (angle_deg < cfg.grazing_angle_deg - 1) & ~edges
    assert grazing.sum() > 100 and clear.sum() > 1000 and edges.sum() > 100
    assert np.all(sensed[grazing] == 0) and np.all(sensed[out.depth_m == 0] == 0)
    assert np.all(sensed[clear] > 0)
    kept_at_edges = np.mean(sensed[edges & ~grazing & (out.depth_m > 0)] > 0)
    assert kept_at_edges == pytest.approx(1 - cfg.edge_dropout_prob, abs=0.1)

    steps = sensed[sensed > 0] / cfg.quantisation_m
    np.testing.assert_allclose(steps, np.round(steps), atol=1e-3)
    np.testing.assert_array_equal(
        sensed, apply_depth_sensor(out.depth_m, out.normals_camera, camera, cfg, np.random.default_rng(2))
    )
    assert not np.array_equal(
        sensed, apply_depth_sensor(out.depth_m, out.normals_camera, camera, cfg, np.random.default_rng(3))
    )


def test_mesh_casters_keep_only_the_meshes_cast_last_and_still_cast_the_others():
    casters = MeshCasters()
    rays = np.array([[0.0, 0.0, 1.0, 0.0, 0.0, -1.0]])
    meshes = [box([0.1, 0.1, 0.1 + 0.001 * k], (0.5, 0.5, 0.5)) for k in range(MESH_CASTERS_KEPT + 5)]
    for mesh in meshes:
        casters.t_hit(mesh, np.eye(4), rays)
    assert len(casters) == MESH_CASTERS_KEPT
    # the first mesh's scene was dropped; it is built again, at the same answer
    t_first = casters.t_hit(meshes[0], np.eye(4), rays)
    assert t_first[0] == pytest.approx(1.0 - meshes[0].aabb_max_m[2], abs=1e-6)
    lifted = make_transform(np.eye(3), [0.0, 0.0, 0.2])
    assert casters.t_hit(meshes[0], lifted, rays)[0] == pytest.approx(t_first[0] - 0.2, abs=1e-6)


def test_a_textured_box_shows_its_texture_per_pixel(camera):
    """A 12-triangle box whose faces map a 4 x 4 checkerboard: the pixels of its top face take both
    squares' colours in the checkerboard's layout, where vertex colours would give one mean colour."""
    plain = box([0.2, 0.2, 0.1], (0.5, 0.5, 0.5))
    checker = np.kron((np.indices((4, 4)).sum(axis=0) % 2).astype(np.uint8), np.ones((16, 16), np.uint8))
    texture = np.where(checker[..., None] == 1, np.array([230, 40, 30], np.uint8), np.array([30, 60, 220], np.uint8))
    face_uvs = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], dtype=float)  # corners as box()'s
    textured = dataclasses.replace(plain, texture=texture, triangle_uvs=np.tile(face_uvs, (6, 1, 1)))
    T_world_camera = look_at([0.0, -0.001, 0.6], [0.0, 0.0, 0.0])
    out = render(SceneRenderer([PlacedObject(1, textured, at(0, 0, 0.05))], None, BACKGROUND), camera, T_world_camera)
    top = out.instance_id == 1
    reddish = top & (out.rgb[..., 0] > out.rgb[..., 2] + 60)
    bluish = top & (out.rgb[..., 2] > out.rgb[..., 0] + 60)
    assert reddish.sum() > 0.3 * top.sum() and bluish.sum() > 0.3 * top.sum()
    # the checkerboard's squares: along a row of the image the colour changes 3 times across the top face
    row = out.rgb[out.rgb.shape[0] // 2, top[out.rgb.shape[0] // 2]].astype(int)
    changes = np.count_nonzero(np.diff((row[:, 0] > row[:, 2]).astype(int)))
    assert changes == 3
    flat = render(SceneRenderer([PlacedObject(1, plain, at(0, 0, 0.05))], None, BACKGROUND), camera, T_world_camera)
    assert np.ptp(flat.rgb[flat.instance_id == 1].astype(int), axis=0).max() < 10
