"""The shoe generator, the model files and the ``objects`` stage (ci profile: 4 mm voxels)."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import open3d as o3d
import pytest

from shoepose.config import compose
from shoepose.errors import DataFileError
from shoepose.geometry.mesh import ObjectMesh
from shoepose.io.models import models_info, read_model, write_model_ply
from shoepose.synth.objects import load_objects, make_objects
from shoepose.synth.shoes import PATTERNS, draw_shoe_params, generate_shoe

SEEDS = (0, 1, 2, 5)  # 5 has a pointed toe


@pytest.fixture(scope="module")
def objects_cfg():
    return compose(["profile=ci"]).objects


@pytest.fixture(scope="module")
def shoes(objects_cfg):
    return {seed: generate_shoe(seed, objects_cfg.procedural) for seed in SEEDS}


def _box(size_m, corner_m) -> ObjectMesh:
    """An axis-aligned box with outward CCW faces: 8 vertices, 12 triangles."""
    corners = np.array([[i, j, k] for i in (0, 1) for j in (0, 1) for k in (0, 1)], dtype=np.float64)
    triangles = np.array(
        [[0, 1, 3], [0, 3, 2], [4, 6, 7], [4, 7, 5], [0, 4, 5], [0, 5, 1],
         [2, 3, 7], [2, 7, 6], [0, 2, 6], [0, 6, 4], [1, 5, 7], [1, 7, 3]]
    )  # fmt: skip
    vertices = np.asarray(corner_m) + corners * np.asarray(size_m)
    return ObjectMesh(vertices, triangles, np.tile([0.2, 0.4, 0.6], (8, 1)))


def _signed_volume(mesh: ObjectMesh) -> float:
    a, b, c = (mesh.vertices_m[mesh.triangles[:, i]] for i in range(3))
    return float(np.sum(a * np.cross(b, c)) / 6.0)


# --------------------------------------------------------------------------- the generator


@pytest.mark.parametrize("seed", SEEDS)
def test_shoe_is_closed_and_consistently_oriented_outward(shoes, seed):
    mesh = shoes[seed]
    f = mesh.triangles
    directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
    _, undirected_counts = np.unique(np.sort(directed, axis=1), axis=0, return_counts=True)
    _, directed_counts = np.unique(directed, axis=0, return_counts=True)
    assert (undirected_counts == 2).all(), "every edge must be shared by exactly two triangles"
    assert (directed_counts == 1).all(), "neighbouring triangles must traverse their shared edge oppositely"
    assert _signed_volume(mesh) > 0
    top = np.argmax(mesh.vertices_m[:, 2])  # the highest point's faces must face up
    faces_at_top = f[(f == top).any(axis=1)]
    a, b, c = (mesh.vertices_m[faces_at_top[:, i]] for i in range(3))
    assert np.cross(b - a, c - a).sum(axis=0)[2] > 0
    assert 2000 < len(f) < 40000


@pytest.mark.parametrize("seed", SEEDS)
def test_shoe_is_in_the_object_frame(shoes, objects_cfg, seed):
    mesh = shoes[seed]
    np.testing.assert_allclose(0.5 * (mesh.aabb_min_m + mesh.aabb_max_m), 0.0, atol=1e-6)
    extent = mesh.aabb_max_m - mesh.aabb_min_m
    low, high = objects_cfg.procedural.length_m_range
    assert low <= extent[0] <= high
    assert extent[0] > extent[1] and extent[0] > extent[2]
    params = draw_shoe_params(seed, objects_cfg.procedural)
    assert extent[0] == pytest.approx(params.length_m)
    assert extent[1] == pytest.approx(params.width_m, rel=0.1)
    assert extent[2] == pytest.approx(params.height_m, rel=0.1)

    z = mesh.vertices_m[:, 2]
    bottom = z < z.min() + 0.003
    top = z > z.max() - 0.003
    np.testing.assert_allclose(mesh.vertex_colors[bottom], np.tile(params.sole_rgb, (bottom.sum(), 1)))
    assert not np.isclose(mesh.vertex_colors[top], params.sole_rgb).all(axis=1).any()


def test_heel_is_at_negative_x_and_higher_than_the_toe(shoes):
    for mesh in shoes.values():
        x, z = mesh.vertices_m[:, 0], mesh.vertices_m[:, 2]
        length = np.ptp(x)
        heel_top = z[x < x.min() + 0.3 * length].max()
        toe_top = z[x > x.max() - 0.2 * length].max()
        assert heel_top > toe_top + 0.01


def test_shoe_has_an_ankle_opening(shoes):
    """Above the floor of the opening, a vertical line through the heel half meets a lining, not a roof."""
    for mesh in shoes.values():
        x, y, z = mesh.vertices_m.T
        length = np.ptp(x)
        column = (np.abs(x - (x.min() + 0.25 * length)) < 0.006) & (np.abs(y) < 0.006)
        lowest_inside = z[column].max()  # the floor: the column's only surface is below it
        assert lowest_inside < z.max() - 0.03, "the opening must go well down into the upper"
        walls = (np.abs(x - (x.min() + 0.25 * length)) < 0.006) & (z > lowest_inside + 0.01)
        assert walls.any() and (np.abs(y[walls]) > 0.01).all()


def test_shoe_is_deterministic_and_varies_with_the_seed(objects_cfg, shoes):
    again = generate_shoe(SEEDS[0], objects_cfg.procedural)
    np.testing.assert_array_equal(again.vertices_m, shoes[SEEDS[0]].vertices_m)
    np.testing.assert_array_equal(again.triangles, shoes[SEEDS[0]].triangles)
    np.testing.assert_array_equal(again.vertex_colors, shoes[SEEDS[0]].vertex_colors)
    extents = {tuple(np.round(m.aabb_max_m - m.aabb_min_m, 6)) for m in shoes.values()}
    assert len(extents) == len(SEEDS)
    params = [draw_shoe_params(seed, objects_cfg.procedural) for seed in range(40)]
    assert {p.pattern for p in params} == set(PATTERNS)
    assert {p.toe_shape for p in params} == {"round", "pointed"}
    assert {p.heel_shape for p in params} == {"round", "square"}


@pytest.mark.parametrize("seed", SEEDS)
def test_laces_area_looks_different_from_the_side_of_the_upper(shoes, seed):
    mesh = shoes[seed]
    x, y, z = mesh.vertices_m.T
    u = (x - x.min()) / np.ptp(x)
    front_half = (u > 0.5) & (u < 0.66)
    top_line = front_half & (np.abs(y) < 0.006)
    laces = top_line & (z > z[top_line].max() - 0.008)
    sole_top = z.min() + 0.05 * np.ptp(z)
    side = front_half & (y > 0.8 * y[front_half].max()) & (z > sole_top + 0.02) & (z < z[laces].min() - 0.02)
    assert laces.sum() >= 3 and side.sum() >= 3
    laces_colour = mesh.vertex_colors[laces].mean(axis=0)
    side_colour = mesh.vertex_colors[side].mean(axis=0)
    assert np.linalg.norm(laces_colour - side_colour) > 0.1


# --------------------------------------------------------------------------- model files


def test_ply_round_trip_is_in_millimetres_on_disk(shoes, tmp_path):
    mesh = shoes[SEEDS[0]]
    path = tmp_path / "obj_000001.ply"
    write_model_ply(mesh, path)
    assert [p.name for p in tmp_path.iterdir()] == [path.name], "no temporary file may be left behind"
    raw = o3d.io.read_triangle_mesh(str(path))
    np.testing.assert_allclose(np.asarray(raw.vertices), 1000.0 * mesh.vertices_m)
    assert raw.has_vertex_normals() and raw.has_vertex_colors()
    assert b"property uchar red" in path.read_bytes()[:1000]
    back = read_model(path)
    np.testing.assert_allclose(back.vertices_m, mesh.vertices_m, atol=1e-12)
    np.testing.assert_array_equal(back.triangles, mesh.triangles)
    np.testing.assert_allclose(back.vertex_colors, mesh.vertex_colors, atol=0.5 / 255 + 1e-9)


def test_models_info_of_a_box():
    size, corner = np.array([0.3, 0.1, 0.2]), np.array([-0.05, 0.02, -0.1])
    info = models_info(_box(size, corner))
    assert set(info) == {"diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z"}
    assert all(type(v) is float for v in info.values())
    assert info["diameter"] == pytest.approx(1000.0 * np.linalg.norm(size))
    assert [info[f"min_{a}"] for a in "xyz"] == pytest.approx(1000.0 * corner)
    assert [info[f"size_{a}"] for a in "xyz"] == pytest.approx(1000.0 * size)


def _write_textured_quad_box(folder, map_kd_line="map_Kd crate.png \n") -> None:
    """A unit cube as an OBJ of six quads, its MTL naming the texture with a trailing space (as public
    test meshes do); the texture's top half red, bottom half blue, the quads' corners at v 0.9 or 0.1."""
    image = np.zeros((8, 8, 3), np.uint8)
    image[:4] = [255, 0, 0]  # top half red: OBJ texture coordinate v near 1
    image[4:] = [0, 0, 255]
    assert o3d.io.write_image(str(folder / "crate.png"), o3d.geometry.Image(image))
    (folder / "crate.mtl").write_text("newmtl skin\nKd 1 1 1\n" + map_kd_line)
    corners = [(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)]
    quads = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    lines = ["mtllib crate.mtl", *(f"v {x} {y} {z}" for x, y, z in corners), "vt 0.5 0.9", "vt 0.5 0.1", "usemtl skin"]
    for i, quad in enumerate(quads):  # alternate faces take the top (red) and bottom (blue) texel
        lines.append("f " + " ".join(f"{v + 1}/{1 + i % 2}" for v in quad))
    (folder / "crate.obj").write_text("\n".join(lines) + "\n")


def test_textured_obj_of_quads_keeps_its_texture_per_triangle(tmp_path):
    _write_textured_quad_box(tmp_path)
    mesh = read_model(tmp_path / "crate.obj", scale_to_m=1.0)
    assert len(mesh.vertices_m) == 8 and len(mesh.triangles) == 12, "quads triangulated, corners merged"
    assert mesh.textured and mesh.texture.shape == (8, 8, 3)
    centroids = np.full((12, 3), 1.0 / 3.0)
    colours = mesh.surface_colors(np.arange(12), centroids)
    red = np.isclose(colours, [1.0, 0.0, 0.0]).all(axis=1)
    blue = np.isclose(colours, [0.0, 0.0, 1.0]).all(axis=1)
    assert red.sum() == 6 and blue.sum() == 6, "each quad's two triangles take its texel"
    assert np.all((mesh.vertex_colors[:, 1] == 0) & (mesh.vertex_colors.sum(axis=1) > 0.99))  # means of the two


def test_textured_model_round_trips_through_the_models_folder(tmp_path):
    _write_textured_quad_box(tmp_path)
    mesh = read_model(tmp_path / "crate.obj", scale_to_m=0.2)
    write_model_ply(mesh, tmp_path / "obj_000001.ply")
    assert sorted(p.name for p in tmp_path.glob("obj_*")) == ["obj_000001.ply", "obj_000001_texture.npz"]
    back = read_model(tmp_path / "obj_000001.ply")
    np.testing.assert_allclose(back.vertices_m, mesh.vertices_m, atol=1e-9)
    np.testing.assert_array_equal(back.texture, mesh.texture)
    np.testing.assert_allclose(back.triangle_uvs, mesh.triangle_uvs, atol=1e-6)


def _write_plain_obj(mesh: ObjectMesh, path) -> None:
    """``mesh`` as an OBJ of positions and faces only (no colours, no material)."""
    lines = [f"v {a} {b} {c}" for a, b, c in mesh.vertices_m]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in mesh.triangles]
    path.write_text("\n".join(lines) + "\n")


def test_obj_without_colour_or_texture_is_mid_grey(tmp_path):
    _write_plain_obj(_box([1.0, 2.0, 3.0], [0.0, 0.0, 0.0]), tmp_path / "plain.obj")
    mesh = read_model(tmp_path / "plain.obj", scale_to_m=0.5)
    np.testing.assert_allclose(mesh.vertex_colors, 0.5)
    np.testing.assert_allclose(mesh.aabb_max_m - mesh.aabb_min_m, [0.5, 1.0, 1.5])


POINT_CLOUD_PLY = "\n".join(
    ["ply", "format ascii 1.0", "element vertex 1", *(f"property float {a}" for a in "xyz"), "end_header", "0 0 0", ""]
)


@pytest.mark.parametrize(
    "content", [None, "not a mesh at all\n", POINT_CLOUD_PLY], ids=["missing", "garbage", "no faces"]
)
def test_bad_model_files_raise_data_file_error_naming_the_path(tmp_path, content):
    path = tmp_path / "model.ply"
    if content is not None:
        path.write_text(content)
    with pytest.raises(DataFileError) as error:
        read_model(path)
    assert error.value.path == path and str(path) in str(error.value)


# --------------------------------------------------------------------------- the objects stage


def test_make_objects_procedural_writes_bop_models(objects_cfg, tmp_path):
    models_dir, info_path = tmp_path / "models", tmp_path / "models_info.json"
    objects = make_objects(objects_cfg, models_dir, info_path)
    ids = list(range(1, objects_cfg.num_objects + 1))
    assert list(objects) == ids
    assert sorted(p.name for p in models_dir.iterdir()) == [f"obj_{i:06d}.ply" for i in ids]
    info = json.loads(info_path.read_text())
    assert list(info) == [str(i) for i in ids]
    for obj_id, mesh in objects.items():
        assert info[str(obj_id)] == pytest.approx(models_info(mesh))
    loaded = load_objects(models_dir)
    assert list(loaded) == ids
    for obj_id, mesh in objects.items():
        np.testing.assert_allclose(loaded[obj_id].vertices_m, mesh.vertices_m, atol=1e-12)
    assert len({len(m.triangles) for m in objects.values()}) == len(objects), "the shoes must differ"
    assert not (tmp_path / "models.partial").exists()
    with pytest.raises(FileExistsError, match="models"):
        make_objects(objects_cfg, models_dir, info_path)


def test_make_objects_from_a_mesh_dir(objects_cfg, tmp_path):
    mesh_dir = tmp_path / "meshes"
    mesh_dir.mkdir()
    big = _box([300.0, 100.0, 120.0], [10.0, 20.0, 30.0])  # millimetres, off-centre
    small = _box([200.0, 80.0, 90.0], [-5.0, 0.0, 0.0])
    _write_plain_obj(small, mesh_dir / "b_small.obj")
    write_model_ply(ObjectMesh(big.vertices_m / 1000.0, big.triangles, big.vertex_colors), mesh_dir / "a_big.ply")
    (mesh_dir / "notes.txt").write_text("not a mesh")
    cfg = dataclasses.replace(objects_cfg, source="mesh_dir", mesh_dir=str(mesh_dir), mesh_scale_to_m=0.001)
    objects = make_objects(cfg, tmp_path / "models", tmp_path / "models_info.json")
    assert list(objects) == [1, 2]  # sorted by name; num_objects ignored
    np.testing.assert_allclose(objects[1].aabb_max_m - objects[1].aabb_min_m, [0.3, 0.1, 0.12])
    np.testing.assert_allclose(objects[2].aabb_max_m - objects[2].aabb_min_m, [0.2, 0.08, 0.09])
    for mesh in objects.values():
        np.testing.assert_allclose(mesh.aabb_min_m + mesh.aabb_max_m, 0.0, atol=1e-12)
    info = json.loads((tmp_path / "models_info.json").read_text())
    assert info["1"]["size_x"] == pytest.approx(300.0) and info["1"]["min_x"] == pytest.approx(-150.0)
    assert info["2"]["diameter"] == pytest.approx(np.linalg.norm([200.0, 80.0, 90.0]))


def test_mesh_dir_problems_raise_data_file_error_naming_the_path(objects_cfg, tmp_path):
    def make(mesh_dir):
        cfg = dataclasses.replace(objects_cfg, source="mesh_dir", mesh_dir=str(mesh_dir))
        with pytest.raises(DataFileError) as error:
            make_objects(cfg, tmp_path / "models", tmp_path / "models_info.json")
        return error.value

    missing = tmp_path / "missing"
    assert make(missing).path == missing
    empty = tmp_path / "empty"
    empty.mkdir()
    assert make(empty).path == empty
    corrupt_dir = tmp_path / "corrupt"
    corrupt_dir.mkdir()
    (corrupt_dir / "shoe.ply").write_bytes(b"\x00\x01 definitely not a ply")
    error = make(corrupt_dir)
    assert error.path == corrupt_dir / "shoe.ply" and "shoe.ply" in str(error)
    with pytest.raises(DataFileError):
        load_objects(tmp_path / "no_models")
