"""The rendered scenes, checked from the files on disk alone (ci profile, sensor noise off)."""

import dataclasses
import itertools

import numpy as np
import open3d as o3d
import pytest

from shoepose.config import compose
from shoepose.errors import DataFileError
from shoepose.evaluation.table3 import observed_region, oracle_descriptor_image, run_table3, select_cases
from shoepose.geometry.reprojection import reprojection_depth_error
from shoepose.geometry.transforms import invert_transform, transform_points
from shoepose.io.bop import read_bop_scene
from shoepose.io.don import GROUND_TRUTH_DIR, read_don_scene
from shoepose.io.images import read_mask, read_object_coords, read_yaml
from shoepose.pose.pipeline import ORACLE_UNIT_M
from shoepose.pose.registration import Template, subsample_template
from shoepose.synth.objects import load_objects, make_objects
from shoepose.synth.scenes import render_clutter_scenes, render_single_scenes

TABLE_TOLERANCE_M = 0.001
PENETRATION_TOLERANCE_M = 0.003


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("scenes")
    cfg = compose(
        [
            "profile=ci",
            "render.sensor.enabled=false",
            "render.camera.width=320",
            "render.camera.height=240",
            "render.camera.fx=262.5",
            "render.camera.fy=262.5",
            "render.camera.cx=159.5",
            "render.camera.cy=119.5",
            "render_clutter.objects_range=[4,6]",
        ]
    )
    make_objects(cfg.objects, root / "models", root / "models_info.json")
    single = render_single_scenes(cfg.render, cfg.render_single, root / "models", root / "single")
    clutter = render_clutter_scenes(cfg.render, cfg.render_clutter, root / "models", root / "clutter")
    return cfg, root, single, clutter


def test_single_scenes_are_multi_view_consistent(rendered):
    cfg, root, metrics, _ = rendered
    scene_dirs = sorted((root / "single").iterdir())
    assert len(scene_dirs) == cfg.render_single.num_scenes
    assert metrics["frames"] == cfg.render_single.num_scenes * cfg.render_single.views_per_scene
    for scene_dir in scene_dirs:
        scene = read_don_scene(scene_dir)
        assert list(scene.frames) == list(range(cfg.render_single.views_per_scene))
        for a, b in itertools.combinations(scene.frames, 2):
            errors = reprojection_depth_error(
                scene.camera,
                scene.depth_m(a),
                scene.frames[a].T_world_camera,
                scene.camera,
                scene.depth_m(b),
                scene.frames[b].T_world_camera,
            )
            assert len(errors) > 1000
            assert np.median(errors) < 0.001


def test_single_scene_ground_truth_agrees_with_depth(rendered):
    _, root, _, _ = rendered
    scene_dir = sorted((root / "single").iterdir())[0]
    scene = read_don_scene(scene_dir)
    truth = read_yaml(scene_dir / GROUND_TRUTH_DIR / "object.yaml")
    T_world_object = np.array(truth["T_world_object"])
    for index, frame in scene.frames.items():
        coords = read_object_coords(scene_dir / GROUND_TRUTH_DIR / f"{index:06d}_object_coords.png")
        exact = read_mask(scene_dir / GROUND_TRUTH_DIR / f"{index:06d}_exact_mask.png")
        don_mask = scene.mask(index)
        assert exact.any()
        np.testing.assert_array_equal(~np.isnan(coords[..., 0]), exact)
        # the DON-style mask is the exact mask less the pixels touching the table
        assert (don_mask & ~exact).sum() == 0
        assert don_mask.sum() > 0.8 * exact.sum()
        # object coordinates, mapped to the camera, have the rendered depth
        v, u = np.nonzero(exact)
        T_camera_object = invert_transform(frame.T_world_camera) @ T_world_object
        z = transform_points(T_camera_object, coords[v, u].astype(np.float64))[:, 2]
        assert np.median(np.abs(z - scene.depth_m(index)[v, u])) < 0.001


def test_clutter_visible_fractions_match_masks(rendered):
    cfg, root, metrics, clutter = rendered
    assert 0 < clutter["mean_visible_fraction"] < 1
    for scene_dir in sorted((root / "clutter").iterdir()):
        scene = read_bop_scene(scene_dir)
        assert 1 <= len(scene.images) <= cfg.render_clutter.views_range[1]
        for im_id, image in scene.images.items():
            assert cfg.render_clutter.objects_range[0] <= len(image.gts) <= cfg.render_clutter.objects_range[1]
            coords = scene.object_coords_m(im_id)
            union = np.zeros(coords.shape[:2], dtype=bool)
            for g, info in enumerate(image.gt_info):
                mask, visib = scene.mask(im_id, g), scene.mask_visib(im_id, g)
                assert not (visib & ~mask).any()
                assert info["px_count_all"] == mask.sum()
                assert info["px_count_visib"] == visib.sum()
                if mask.sum():
                    assert info["visib_fract"] == pytest.approx(visib.sum() / mask.sum())
                assert not (union & visib).any(), "visible masks overlap"
                union |= visib
            np.testing.assert_array_equal(~np.isnan(coords[..., 0]), union)


def test_distractors_hide_shoes_but_change_nothing_else_of_the_scene(rendered, tmp_path):
    cfg, root, _, _ = rendered
    busy_cfg = dataclasses.replace(cfg.render_clutter, distractors_range=[3, 3])
    render_clutter_scenes(cfg.render, busy_cfg, root / "models", tmp_path / "clutter")
    hidden_px = changed_px = 0
    for plain_dir, busy_dir in zip(
        sorted((root / "clutter").iterdir()), sorted((tmp_path / "clutter").iterdir()), strict=True
    ):
        plain, busy = read_bop_scene(plain_dir), read_bop_scene(busy_dir)
        assert plain.images.keys() == busy.images.keys()
        for im_id, image in plain.images.items():
            other = busy.images[im_id]
            np.testing.assert_array_equal(image.T_camera_world, other.T_camera_world)
            assert [gt.obj_id for gt in image.gts] == [gt.obj_id for gt in other.gts], "distractors are not annotated"
            shoes = np.zeros(plain.mask(im_id, 0).shape, dtype=bool)
            for g, (gt, gt_busy) in enumerate(zip(image.gts, other.gts)):
                np.testing.assert_array_equal(gt.T_camera_model, gt_busy.T_camera_model)
                np.testing.assert_array_equal(plain.mask(im_id, g), busy.mask(im_id, g))
                visib, visib_busy = plain.mask_visib(im_id, g), busy.mask_visib(im_id, g)
                assert not (visib_busy & ~visib).any()
                hidden_px += int((visib & ~visib_busy).sum())
                shoes |= visib
            coords = busy.object_coords_m(im_id)
            assert not (~np.isnan(coords[..., 0]) & ~shoes).any(), "object coordinates only on the shoes"
            changed_px += int((np.abs(plain.rgb(im_id).astype(int) - busy.rgb(im_id)).sum(axis=2) > 60)[~shoes].sum())
    assert hidden_px > 0 and changed_px > 500


def test_clutter_of_unknown_shoes_is_refused(rendered, tmp_path):
    cfg, root, _, _ = rendered
    with pytest.raises(DataFileError, match=r"models.*shoes \[1, 99\].*\[99\]"):
        render_clutter_scenes(cfg.render, cfg.render_clutter, root / "models", tmp_path / "clutter", obj_ids=[99, 1])
    assert not (tmp_path / "clutter").exists()


def test_clutter_shoes_rest_without_sinking(rendered):
    _, root, _, _ = rendered
    meshes = load_objects(root / "models")
    for scene_dir in sorted((root / "clutter").iterdir()):
        scene = read_bop_scene(scene_dir)
        image = next(iter(scene.images.values()))
        T_world_camera = invert_transform(image.T_camera_world)
        placed = [
            (meshes[gt.obj_id], transform_points(T_world_camera @ gt.T_camera_model, meshes[gt.obj_id].vertices_m))
            for gt in image.gts
        ]
        for _mesh, vertices in placed:
            assert vertices[:, 2].min() > -TABLE_TOLERANCE_M
        gaps = {}
        for (i, (_, vertices_a)), (j, (mesh_b, vertices_b)) in itertools.permutations(enumerate(placed), 2):
            body_b = o3d.t.geometry.RaycastingScene()
            body_b.add_triangles(
                o3d.core.Tensor(vertices_b.astype(np.float32)), o3d.core.Tensor(mesh_b.triangles.astype(np.uint32))
            )
            gaps[i, j] = body_b.compute_signed_distance(o3d.core.Tensor(vertices_a.astype(np.float32))).numpy().min()
            assert gaps[i, j] > -PENETRATION_TOLERANCE_M
        # every shoe rests on something: the table or another shoe
        for i, (_, vertices) in enumerate(placed):
            on_table = vertices[:, 2].min() < TABLE_TOLERANCE_M
            on_shoe = any(min(gaps[i, j], gaps[j, i]) < PENETRATION_TOLERANCE_M for j in range(len(placed)) if j != i)
            assert on_table or on_shoe


def test_table3_views_keep_their_shoe_and_the_background_but_no_other_shoe(rendered):
    cfg, root, _, _ = rendered
    evaluate = dataclasses.replace(cfg.evaluate_poses, table3_visib_fract_range=[0.0, 1.0])
    cases = select_cases(root / "clutter", evaluate)
    assert cases
    for case in cases:
        scene = read_bop_scene(case.scene_dir)
        region = observed_region(scene, case)
        x0, y0, x1, y1 = case.box_xyxy
        assert not region[:y0].any() and not region[y1:].any() and not region[:, :x0].any() and not region[:, x1:].any()
        shoes = [scene.mask_visib(case.im_id, g) for g in range(len(scene.images[case.im_id].gts))]
        target = shoes[case.gt_index]
        assert region[target].all()
        for g, mask in enumerate(shoes):
            if g != case.gt_index:
                assert not (region & mask).any()
        background = ~np.any(shoes, axis=0)
        assert (region & background).sum() == background[y0:y1, x0:x1].sum()


def test_table3_repeats_each_registration_and_keeps_its_result(rendered):
    """Repeats rerun the same registration (same hypotheses, same pose), so only its time can change."""
    cfg, root, _, _ = rendered
    evaluate = dataclasses.replace(cfg.evaluate_poses, table3_views=2, table3_visib_fract_range=[0.0, 1.0])
    cases = select_cases(root / "clutter", evaluate)
    shoe = load_objects(root / "models")[1]
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(shoe.vertices_m), o3d.utility.Vector3iVector(shoe.triangles)
    )
    mesh.compute_triangle_normals()
    o3d.utility.random.seed(0)
    cloud = mesh.sample_points_uniformly(1000, use_triangle_normal=True)
    points = np.asarray(cloud.points)
    template = subsample_template(
        Template(points, np.asarray(cloud.normals), points / ORACLE_UNIT_M, np.zeros(3)),
        cfg.registration.oracle.template_points,
    )
    once, thrice = (
        run_table3(cases, oracle_descriptor_image, [template], np.eye(4), cfg.registration.oracle, repeats=repeats)
        for repeats in (1, 3)
    )
    for method in ("feature_icp", "multilink"):
        assert once[method]["cases"] == len(cases) == 2
        np.testing.assert_array_equal(once[method]["errors_deg_cm"], thrice[method]["errors_deg_cm"])
    with pytest.raises(ValueError, match="repeats: expected at least 1"):
        run_table3(cases, oracle_descriptor_image, [template], np.eye(4), cfg.registration.oracle, repeats=0)
