"""``shoepose predict`` with the ci pipeline's trained artifacts: rendered frames, another frame size,
a frame without shoes, another template, an extra template, the real PrimeSense frame, the DON scene
folder, and bad input."""

import dataclasses
import json
import re
import shutil

import cv2
import numpy as np
import pytest
from ci_pipeline import REALDATA, shoepose

from shoepose.config import read_config
from shoepose.errors import DataFileError
from shoepose.evaluation.pose_errors import rotation_error_deg, translation_error_cm
from shoepose.fusion.fuse_template import FusedTemplate, fuse_template, read_template, write_template
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform, rotate_vectors, transform_points
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import read_bop_results
from shoepose.io.images import read_rgb, write_json
from shoepose.pose.pipeline import oracle_descriptors
from shoepose.predict import POSED_STATUSES, Predictor, predict_frame_files, prediction_record, read_camera


@pytest.fixture(scope="module")
def results(pipeline):
    return pipeline / "results" / "ci"


@pytest.fixture(scope="module")
def predictor(results):
    return Predictor(results)


def _single_images(results):
    """The images folder of the first single-shoe DON scene."""
    return sorted((results / "scenes" / "single").glob("scene_*"))[0] / "processed" / "images"


def _scene(results):
    return read_bop_scene(results / "scenes" / "clutter" / "000000")


def _recovered(prediction, masks, truths) -> list[bool]:
    """For each true instance: is the pose of the instance predicted from its mask within 10 deg, 2 cm?"""
    by_mask = {i.mask.tobytes(): i for i in prediction.instances}
    out = []
    for mask, T_gt in zip(masks, truths):
        instance = by_mask[mask.tobytes()]
        ok = instance.status == "ok" and rotation_error_deg(instance.T_camera_model, T_gt) < 10
        out.append(ok and translation_error_cm(instance.T_camera_model, T_gt) < 2)
    return out


def _well_visible(scene, im_id):
    image = scene.images[im_id]
    keep = [k for k, info in enumerate(image.gt_info) if info["visib_fract"] >= 0.5]
    return [scene.mask_visib(im_id, k) for k in keep], [image.gts[k].T_camera_model for k in keep]


def _oracle_hits(results, predictor) -> list[bool]:
    """:func:`_recovered` for the well-visible shoes of the first clutter scene, with their true masks and
    oracle descriptors."""
    scene = _scene(results)
    hits = []
    for im_id in scene.images:
        masks, truths = _well_visible(scene, im_id)
        prediction = predictor.predict_frame(
            scene.rgb(im_id),
            scene.depth_m(im_id),
            scene.images[im_id].camera,
            masks=masks,
            descriptor_image=oracle_descriptors(scene, im_id),
            descriptor_source="oracle",
        )
        hits += _recovered(prediction, masks, truths)
    return hits


def test_predict_recovers_the_poses_of_a_rendered_frame(results, predictor):
    """With true masks and oracle descriptors (the upper bound of estimate_poses) every well-visible
    shoe's pose comes back: the predictor's frames, template and output poses are right."""
    hits = _oracle_hits(results, predictor)
    assert len(hits) >= 2 and np.mean(hits) >= 0.75, hits


def test_a_shoe_estimated_twice_is_one_pose(results, predictor):
    """The same true mask given twice registers twice to the same pose: every instance after the
    first (the second mask's, and any rest's) is a "duplicate" with its pose, and only the first is
    a pose of the frame."""
    scene = _scene(results)
    im_id = next(iter(scene.images))
    masks, _ = _well_visible(scene, im_id)
    prediction = predictor.predict_frame(
        scene.rgb(im_id),
        scene.depth_m(im_id),
        scene.images[im_id].camera,
        masks=[masks[0], masks[0]],
        descriptor_image=oracle_descriptors(scene, im_id),
        descriptor_source="oracle",
    )
    statuses = [i.status for i in prediction.instances]
    assert statuses[0] == "ok" and len(statuses) >= 2 and set(statuses[1:]) == {"duplicate"}, statuses
    assert len(prediction.poses) == 1 and np.isfinite(prediction.instances[1].T_camera_model).all()
    kept, others = prediction.instances[0], prediction.instances[1:]
    assert all(kept.score >= i.score for i in others)
    distance = predictor.config.registration.oracle.duplicate_distance_m
    assert all(np.linalg.norm(i.T_camera_model[:3, 3] - kept.T_camera_model[:3, 3]) < distance for i in others)


def test_an_extra_template_in_a_frame_of_its_own_gives_the_same_poses(results, predictor, tmp_path):
    """An extra template that is the class template itself in another template frame (its points moved
    by D, its T_world_template by D^-1) is registered beside it with DON's descriptors: moved back
    into the first one's frame it is the same template, so every instance keeps its pose, whichever
    of the two the view score picks, and says which it was."""
    folder = tmp_path / "template"
    shutil.copytree(results / "templates", folder)
    first = read_template(folder)
    D = make_transform(axis_angle_to_matrix(np.array([1.0, 0.2, -0.4]), 2.5), np.array([-0.03, 0.08, 0.1]))
    T_world_moved = first.T_world_template @ np.linalg.inv(D)
    metadata = {**first.metadata, "T_world_template": T_world_moved.tolist()}
    write_template(
        FusedTemplate(
            transform_points(D, first.points_m),
            rotate_vectors(D, first.normals),
            first.colours,
            first.descriptors,
            T_world_moved,
            metadata,
        ),
        np.zeros((12, 16, 3), np.uint8),
        folder / "extra" / "moved",
    )
    write_json(folder / "template.json", {**first.metadata, "extra_templates": ["extra/moved"]})
    both = Predictor(results, mask_source="none", template_dir=folder)
    assert both.config.registration.don.extra_templates and len(both.templates.registration["don"]) == 2
    scene = _scene(results)
    im_id = next(iter(scene.images))
    masks, _ = _well_visible(scene, im_id)
    frame = (scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera)
    one, two = (p.predict_frame(*frame, masks=masks) for p in (predictor, both))
    statuses = [i.status for i in one.instances]
    assert [i.status for i in two.instances] == statuses and "ok" in statuses
    for a, b in zip(one.instances, two.instances):
        assert a.template == 0 and b.template in (0, 1)
        if a.status in POSED_STATUSES:
            np.testing.assert_allclose(b.T_camera_model, a.T_camera_model, atol=1e-6)
    assert [i["template"] for i in prediction_record(two, frame[2])["instances"]] == [i.template for i in two.instances]


def test_predict_with_a_template_of_its_own(results, predictor, tmp_path):
    """``template_dir``: a template fused with another sampling seed is the one registered, in its own
    template frame, and the poses still come back in the object frame."""
    cfg = read_config(results / "config.yaml")
    fuse_template(
        dataclasses.replace(cfg.fuse_template, seed=cfg.fuse_template.seed + 1),
        cfg.descriptors,
        results / "scenes" / "single",
        results / "descriptors" / "model.pt",
        None,
        tmp_path / "template",
    )
    other = Predictor(results, mask_source="none", template_dir=tmp_path / "template")
    assert not np.allclose(other.templates.points_m[0][:10], predictor.templates.points_m[0][:10])
    hits = _oracle_hits(results, other)
    assert len(hits) >= 2 and np.mean(hits) >= 0.75, hits
    with pytest.raises(DataFileError, match="missing"):
        Predictor(results, mask_source="none", template_dir=tmp_path / "missing")


def test_worker_processes_give_the_same_instances(results, predictor):
    """``workers=2`` registers a frame's detections in two processes: the same instances as one
    process (each detection draws from its own generator), within float noise (the workers' one
    torch thread sums the descriptors in another order: 1e-5 here, a wrong hypothesis is centimetres
    off)."""
    scene = _scene(results)
    im_id = next(iter(scene.images))
    masks = [m for m in (scene.mask_visib(im_id, k) for k in range(len(scene.images[im_id].gts))) if m.any()]
    assert len(masks) >= 2
    frame = (scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera)
    one = predictor.predict_frame(*frame, masks=masks, seed=3)
    with Predictor(results, workers=2) as parallel:
        two = parallel.predict_frame(*frame, masks=masks, seed=3)
        assert parallel._executor is not None  # the workers did run
    assert parallel._executor is None
    assert [i.status for i in two.instances] == [i.status for i in one.instances]
    for a, b in zip(one.instances, two.instances):
        assert np.array_equal(a.mask, b.mask) and a.rest_round == b.rest_round
        if a.status in POSED_STATUSES:
            np.testing.assert_allclose(b.T_camera_model, a.T_camera_model, atol=1e-3)
    with pytest.raises(ValueError, match="workers: expected at least 1"):
        Predictor(results, workers=0)


def test_a_detection_too_large_for_the_class_is_rejected(results):
    """The size check: with the largest extent below every mask's, each detection with depth readings
    is rejected (listed with its extent, in the record too) and not registered; with the check off
    none is."""
    predictor = Predictor(results)
    predictor.config.detection.score_threshold = 0.0  # every detection the model gives
    scene = _scene(results)
    im_id = next(iter(scene.images))
    frame = (scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera)
    predictor.config.detection.max_extent_ratio = 0.0
    unchecked = predictor.predict_frame(*frame)
    assert unchecked.rejected == [] and unchecked.instances
    predictor.config.detection.max_extent_ratio = 0.01  # 2-3 mm for a shoe of the ci class
    checked = predictor.predict_frame(*frame)
    assert checked.rejected and all(r.extent_m > 0.01 * predictor.class_length_m for r in checked.rejected)
    first_rounds = [i for i in unchecked.instances if i.rest_round == 0]
    assert len(checked.rejected) + len([i for i in checked.instances if i.rest_round == 0]) == len(first_rounds)
    record = prediction_record(checked, frame[2])
    assert [r["extent_m"] for r in record["rejected"]] == [r.extent_m for r in checked.rejected]


def test_predict_at_twice_the_training_size(results, predictor):
    """A frame larger than training: the networks see it at the training size, the masks and poses
    are at the frame's; the poses still come back."""
    scene = _scene(results)
    im_id = next(iter(scene.images))
    camera = scene.images[im_id].camera
    big = camera.scaled(2.0)
    size = (big.width, big.height)
    rgb = cv2.resize(scene.rgb(im_id), size, interpolation=cv2.INTER_LINEAR)
    depth_m = cv2.resize(scene.depth_m(im_id), size, interpolation=cv2.INTER_NEAREST)
    oracle = cv2.resize(oracle_descriptors(scene, im_id), size, interpolation=cv2.INTER_NEAREST)
    masks, truths = _well_visible(scene, im_id)
    masks = [cv2.resize(m.astype(np.uint8), size, interpolation=cv2.INTER_NEAREST).astype(bool) for m in masks]
    prediction = predictor.predict_frame(
        rgb, depth_m, big, masks=masks, descriptor_image=oracle, descriptor_source="oracle"
    )
    assert prediction.network_size == (camera.width, camera.height)
    assert np.mean(_recovered(prediction, masks, truths)) >= 0.75
    own = predictor.predict_frame(rgb, depth_m, big)  # the trained networks at the other size
    for instance in own.instances:  # masks and boxes at the frame's size, each box around its mask
        assert instance.mask.shape == (big.height, big.width)
        rows, cols = np.nonzero(instance.mask)
        x0, y0, x1, y1 = instance.box_xyxy
        assert -1 <= x0 <= cols.min() + 2 and cols.max() - 2 <= x1 <= big.width + 1
        assert -1 <= y0 <= rows.min() + 2 and rows.max() - 2 <= y1 <= big.height + 1


def test_a_frame_without_shoes_gives_an_empty_result(results, tmp_path):
    """No detection (every score under the threshold) gives no instance and an empty CSV; a frame
    without any depth gives no pose (each detection is "too_few_points")."""
    predictor = Predictor(results)
    images = _single_images(results)
    camera = predictor.config.render.camera
    everywhere = [np.ones((camera.height, camera.width), bool)]
    no_depth = predictor.predict_frame(
        read_rgb(images / "000000_rgb.png"),
        np.full((camera.height, camera.width), np.nan, np.float32),
        read_camera(images / "camera_info.yaml"),
        masks=everywhere,
    )
    assert [i.status for i in no_depth.instances] == ["too_few_points"] and no_depth.poses == []
    predictor.config.detection.score_threshold = float("inf")  # above every score the model gives
    prediction = predict_frame_files(
        predictor,
        images / "000000_rgb.png",
        images / "000000_depth.png",
        images / "camera_info.yaml",
        tmp_path / "empty",
    )
    assert prediction.instances == []
    assert json.loads((tmp_path / "empty" / "frame.json").read_text())["instances"] == []
    assert read_bop_results(tmp_path / "empty" / "poses.csv") == []
    assert (tmp_path / "empty" / "frame_overlay.png").is_file()


def test_predict_cli_on_a_frame_and_on_a_don_scene(results, tmp_path):
    images = _single_images(results)
    single = images.parents[1]
    out = tmp_path / "frame"
    result = shoepose(
        "predict",
        str(results),
        "--rgb",
        str(images / "000000_rgb.png"),
        "--depth",
        str(images / "000000_depth.png"),
        "--camera",
        str(images / "camera_info.yaml"),
        "--out",
        str(out),
    )
    assert result.returncode == 0, result.stderr
    record = json.loads((out / "frame.json").read_text())
    assert record["image_size"] == [160, 120] and record["mask_source"] == "maskrcnn_slic"
    said = re.search(
        r"median seconds per frame: masks ([\d.]+), descriptors ([\d.]+), registration ([\d.]+), "
        r"total ([\d.]+)",
        result.stdout,
    )  # the per-step times, as the JSON has them
    assert said and float(said[4]) == pytest.approx(record["seconds"]["total"], abs=1e-3), result.stdout
    don = read_config(results / "config.yaml").registration.don  # multilink with DON: the template's size fitted
    assert all((i["scale"] is None) == (i["status"] not in POSED_STATUSES) for i in record["instances"])
    written = read_bop_results(out / "poses.csv")  # with the scales of its sidecar, in the JSON's order
    assert [e.scale for e in written] == pytest.approx([i["scale"] for i in record["instances"] if i["status"] == "ok"])
    assert all(
        don.multilink.scale_min <= i["scale"] <= don.multilink.scale_max
        for i in record["instances"]
        if i["status"] == "ok"
    )
    assert cv2.imread(str(out / "frame_overlay.png")).shape == (120, 160, 3)
    again = shoepose(
        "predict",
        str(results),
        "--rgb",
        str(images / "000000_rgb.png"),
        "--depth",
        str(images / "000000_depth.png"),
        "--camera",
        str(images / "camera_info.yaml"),
        "--out",
        str(out),
    )
    assert again.returncode == 2 and "already exists" in again.stderr

    result = shoepose(
        "predict",
        str(results),
        "--scene",
        str(single),
        "--out",
        str(tmp_path / "scene"),
        "--masks",
        "maskrcnn",
        "--method",
        "feature_icp",
        "--template",
        str(results / "templates"),
        "--workers",
        "2",
    )
    assert result.returncode == 0, result.stderr
    frames = sorted((tmp_path / "scene").glob("[0-9]*.json"))
    assert len(frames) == 4 and len(list((tmp_path / "scene").glob("*_overlay.png"))) == 4
    scales = [i["scale"] for f in frames for i in json.loads(f.read_text())["instances"] if i["status"] == "ok"]
    # fitted by the geometric refinement
    assert all(don.multilink.scale_min <= s <= don.multilink.scale_max for s in scales)
    assert {e.im_id for e in read_bop_results(tmp_path / "scene" / "poses.csv")} <= {int(f.stem) for f in frames}
    assert not list(tmp_path.glob("*.partial"))


def test_predict_rejects_bad_input(results, predictor, tmp_path):
    scene = _scene(results)
    im_id = next(iter(scene.images))
    camera = scene.images[im_id].camera
    rgb, depth_m = scene.rgb(im_id), scene.depth_m(im_id)
    with pytest.raises(ValueError, match="rgb: expected an"):
        predictor.predict_frame(rgb.astype(np.float32), depth_m, camera)
    with pytest.raises(ValueError, match="depth_m: expected a float array"):
        predictor.predict_frame(rgb, depth_m[:-1], camera)
    with pytest.raises(ValueError, match="camera: expected intrinsics"):
        predictor.predict_frame(rgb, depth_m, camera.scaled(0.5))
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes(b"not a png")
    images = _single_images(results)
    with pytest.raises(DataFileError, match="corrupt.png"):
        predict_frame_files(
            predictor, corrupt, images / "000000_depth.png", images / "camera_info.yaml", tmp_path / "out"
        )
    with pytest.raises(DataFileError, match="config.yaml"):
        Predictor(tmp_path)
    result = shoepose("predict", str(results), "--rgb", str(images / "000000_rgb.png"), "--out", str(tmp_path / "x"))
    assert result.returncode == 2 and "give either --scene" in result.stderr
    result = shoepose(
        "predict",
        str(results),
        "--scene",
        str(images.parents[1]),
        "--out",
        str(tmp_path / "y"),
        "--template",
        str(tmp_path / "no_template"),
    )
    assert result.returncode == 2 and "no_template" in result.stderr and not (tmp_path / "y").exists()


def test_predict_on_the_real_primesense_frame(results, predictor, tmp_path):
    """A real 640x480 indoor frame without shoes: runs at the training size, returns without error."""
    rgb_path, depth_path = REALDATA / "RGBD" / "color" / "00000.jpg", REALDATA / "RGBD" / "depth" / "00000.png"
    if not rgb_path.is_file():
        pytest.skip(f"real RGB-D test data not found: {rgb_path}")
    prediction = predict_frame_files(
        predictor, rgb_path, depth_path, REALDATA / "camera_primesense.json", tmp_path / "real"
    )
    assert prediction.network_size == (160, 120)
    record = json.loads((tmp_path / "real" / "frame.json").read_text())
    assert record["image_size"] == [640, 480] and len(record["instances"]) == len(prediction.instances)
    for instance in prediction.instances:
        assert instance.mask.shape == (480, 640)
        assert instance.status != "ok" or np.isfinite(instance.T_camera_model).all()
    max_extent_m = predictor.config.detection.max_extent_ratio * predictor.class_length_m
    assert all(r.extent_m > max_extent_m for r in prediction.rejected)  # what the check took out was too long
    assert len(record["rejected"]) == len(prediction.rejected)
