"""Algorithm 2 composites: the pasting rule on synthetic arrays, and the COCO sets on rendered scenes."""

import dataclasses
import shutil

import numpy as np
import pytest

from shoepose.config import compose
from shoepose.errors import DataFileError
from shoepose.io.bop import read_bop_scene
from shoepose.io.coco import read_coco, rle_to_mask
from shoepose.io.don import MASKS_DIR, read_don_scene
from shoepose.io.images import read_rgb, write_mask
from shoepose.segmentation.coco_eval import coco_evaluate, detection_results
from shoepose.segmentation.composites import composite_coco, paste_composite, random_shift, shifted, train_object_ids
from shoepose.synth.objects import make_objects
from shoepose.synth.scenes import render_clutter_scenes, render_single_scenes

H, W = 24, 32


def _solid(value):
    return np.full((H, W, 3), value, dtype=np.uint8)


def _box(top, left, height, width):
    mask = np.zeros((H, W), dtype=bool)
    mask[top : top + height, left : left + width] = True
    return mask


def _check_paste(rgbs, masks, min_visible_fraction):
    """paste_composite against its definition, written pixel by pixel with plain loops."""
    composite, final, kept = paste_composite(rgbs, masks, min_visible_fraction)
    assert composite.shape == (H, W, 3) and composite.dtype == np.uint8
    covered_later = [np.zeros((H, W), dtype=bool) for _ in masks]
    for i in range(len(masks) - 2, -1, -1):
        covered_later[i] = covered_later[i + 1] | masks[i + 1]
    expected_kept = []
    for i, mask in enumerate(masks):
        left = mask & ~covered_later[i]
        if left.sum() > 0 and left.sum() >= min_visible_fraction * mask.sum():
            expected_kept.append(i)
    assert kept == expected_kept
    for i, mask in zip(kept, final):
        np.testing.assert_array_equal(mask, masks[i] & ~covered_later[i])
    assert (np.sum(final, axis=0) <= 1).all()  # no pixel in two instances
    for y in range(H):
        for x in range(W):
            on_top = [i for i, mask in enumerate(masks) if mask[y, x]]
            np.testing.assert_array_equal(composite[y, x], rgbs[on_top[-1] if on_top else 0][y, x])
    return final, kept


def test_paste_composite_random_boxes():
    rng = np.random.default_rng(7)
    for _ in range(5):
        n = int(rng.integers(1, 7))
        rgbs = [rng.integers(0, 256, (H, W, 3), dtype=np.uint8) for _ in range(n)]
        masks = [_box(*rng.integers(0, 12, 2), *rng.integers(4, 16, 2)) for _ in range(n)]
        _check_paste(rgbs, masks, 0.3)


def test_fully_covered_instance_is_dropped():
    _, kept = _check_paste([_solid(10), _solid(20)], [_box(5, 5, 4, 4), _box(4, 4, 8, 8)], 0.0)
    assert kept == [1]


def test_mostly_covered_instance_is_dropped_below_min_visible_fraction():
    background = _box(0, 0, 10, 10)  # 100 pixels
    covers_95 = _box(0, 0, 10, 10) & ~_box(0, 0, 1, 5)  # all but 5 of them
    covers_80 = _box(0, 0, 8, 10)
    _, kept = _check_paste([_solid(1), _solid(2)], [background, covers_95], 0.1)
    assert kept == [1]
    final, kept = _check_paste([_solid(1), _solid(2)], [background, covers_80], 0.1)
    assert kept == [0, 1] and final[0].sum() == 20


def test_empty_instance_is_dropped_even_at_zero_fraction():
    _, kept = _check_paste([_solid(1), _solid(2)], [np.zeros((H, W), dtype=bool), _box(0, 0, 3, 3)], 0.0)
    assert kept == [1]


def test_paste_composite_shape_errors():
    with pytest.raises(ValueError, match=r"rgbs\[1\].*\(24, 32, 3\).*\(24, 31, 3\)"):
        paste_composite([_solid(0), np.zeros((H, W - 1, 3), np.uint8)], [_box(0, 0, 2, 2)] * 2, 0.1)
    with pytest.raises(ValueError, match=r"masks\[1\].*\(24, 32\).*\(24, 33\)"):
        paste_composite([_solid(0)] * 2, [_box(0, 0, 2, 2), np.zeros((H, W + 1), bool)], 0.1)
    with pytest.raises(ValueError, match=r"rgbs\[0\].*float64"):
        paste_composite([np.zeros((H, W, 3))], [_box(0, 0, 2, 2)], 0.1)
    with pytest.raises(ValueError, match="equally long"):
        paste_composite([_solid(0)] * 2, [_box(0, 0, 2, 2)], 0.1)


# --- composite_coco on rendered single-shoe scenes ---------------------------------------------


@pytest.fixture(scope="module")
def rendered(tmp_path_factory):
    root = tmp_path_factory.mktemp("composites")
    cfg = compose(
        [
            "profile=ci",
            "render.camera.width=320",
            "render.camera.height=240",
            "render.camera.fx=262.5",
            "render.camera.fy=262.5",
            "render.camera.cx=159.5",
            "render.camera.cy=119.5",
            "render_single.num_scenes=3",
            "composite_coco.num_train=24",
            "composite_coco.num_val=8",
            "composite_coco.photo_backgrounds=0",
            "composite_coco.photo_negatives=0",
        ]
    )
    make_objects(cfg.objects, root / "models", root / "models_info.json")
    render_single_scenes(cfg.render, cfg.render_single, root / "models", root / "single")
    (root / "single" / ".snakemake_timestamp").touch()  # as Snakemake leaves it
    metrics = composite_coco(root / "single", cfg.composite_coco, root / "coco")
    return cfg.composite_coco, root, metrics


def _splits(root):
    return {split: read_coco(root / "coco" / split / "annotations.json") for split in ("train", "val")}


def test_annotations_are_the_pasted_masks_of_the_sources(rendered):
    cfg, root, metrics = rendered
    scenes = {d.name: read_don_scene(d) for d in (root / "single").iterdir() if d.is_dir()}
    for split, coco in _splits(root).items():
        assert len(coco["images"]) == metrics[f"{split}_images"]
        masks_of = {image["id"]: [] for image in coco["images"]}
        for ann in coco["annotations"]:
            masks_of[ann["image_id"]].append(rle_to_mask(ann["segmentation"]))
        for image in coco["images"]:
            assert image["file_name"] == f"images/{image['id']:06d}.png"
            sources = [(s["scene"], s["frame"]) for s in image["sources"]]
            assert len(set(sources)) == len(sources)
            shifts = [s.get("shift", [0, 0]) for s in image["sources"]]
            composite, final, kept = paste_composite(
                [shifted(scenes[s].rgb(i), *shift) for (s, i), shift in zip(sources, shifts)],
                [shifted(scenes[s].mask(i), *shift) for (s, i), shift in zip(sources, shifts)],
                cfg.min_visible_fraction,
            )
            np.testing.assert_array_equal(read_rgb(root / "coco" / split / image["file_name"]), composite)
            assert 1 <= len(masks_of[image["id"]]) == len(final)
            for got, expected in zip(masks_of[image["id"]], final):
                np.testing.assert_array_equal(got, expected)
            assert (np.sum(masks_of[image["id"]], axis=0) <= 1).all()


def test_annotation_ids_are_unique_and_ground_truth_scores_ap_one(rendered):
    _, root, _ = rendered
    for split, coco in _splits(root).items():
        assert [a["id"] for a in coco["annotations"]] == list(range(1, len(coco["annotations"]) + 1))
        results = detection_results_of_ground_truth(coco)
        stats = coco_evaluate(coco, results)
        assert stats["segm"]["AP"] == pytest.approx(1.0) and stats["bbox"]["AP50"] == pytest.approx(1.0), split


def detection_results_of_ground_truth(coco):
    """Every ground-truth instance (its box and mask) as a detection of score 1."""
    by_image = {}
    for ann in coco["annotations"]:
        x, y, w, h = ann["bbox"]
        by_image.setdefault(ann["image_id"], []).append(
            (np.array([x, y, x + w, y + h]), rle_to_mask(ann["segmentation"]))
        )
    results = []
    for image_id, pairs in by_image.items():
        boxes, masks = zip(*pairs)
        results += detection_results(image_id, [1.0] * len(pairs), list(boxes), list(masks))
    return results


def test_instance_counts_and_metrics(rendered):
    cfg, root, metrics = rendered
    lo, hi = cfg.instances_range
    frames_in = {"train": 8, "val": 4}  # 2 train scenes and 1 val scene of 4 views
    num_annotations = 0
    for split, coco in _splits(root).items():
        counts = [len(image["sources"]) for image in coco["images"]]
        assert lo <= min(counts) and max(counts) <= min(hi, frames_in[split])
        assert max(counts) > 2
        num_annotations += len(coco["annotations"])
    num_images = metrics["train_images"] + metrics["val_images"]
    assert metrics["instances_per_image"] == pytest.approx(num_annotations / num_images)
    assert metrics["train_scenes"] == 2 and metrics["val_scenes"] == 1 and metrics["empty_mask_frames"] == 0
    assert metrics["images_per_second"] > 0


def test_train_and_val_use_disjoint_scenes(rendered):
    _, root, _ = rendered
    used = {
        split: {s["scene"] for image in coco["images"] for s in image["sources"]}
        for split, coco in _splits(root).items()
    }
    names = sorted(d.name for d in (root / "single").iterdir() if d.is_dir())
    assert used["val"] == {names[-1]}
    assert used["train"] == set(names[:-1])


def test_composites_are_deterministic_for_a_seed(rendered, tmp_path):
    cfg, root, _ = rendered
    composite_coco(root / "single", cfg, tmp_path / "again")
    composite_coco(root / "single", dataclasses.replace(cfg, seed=cfg.seed + 1), tmp_path / "other")
    for split in ("train", "val"):
        original = (root / "coco" / split / "annotations.json").read_bytes()
        assert (tmp_path / "again" / split / "annotations.json").read_bytes() == original
        assert (tmp_path / "other" / split / "annotations.json").read_bytes() != original
        for png in (root / "coco" / split / "images").iterdir():
            assert (tmp_path / "again" / split / "images" / png.name).read_bytes() == png.read_bytes()


def test_frames_with_an_empty_mask_are_skipped(rendered, tmp_path):
    cfg, root, _ = rendered
    shutil.copytree(root / "single", tmp_path / "single")
    scene_dir = sorted(d for d in (tmp_path / "single").iterdir() if d.is_dir())[0]
    write_mask(scene_dir / MASKS_DIR / "000001_mask.png", np.zeros((240, 320), dtype=bool), value=1)
    metrics = composite_coco(tmp_path / "single", cfg, tmp_path / "coco")
    assert metrics["empty_mask_frames"] == 1
    train = read_coco(tmp_path / "coco" / "train" / "annotations.json")
    sources = {(s["scene"], s["frame"]) for image in train["images"] for s in image["sources"]}
    assert (scene_dir.name, 1) not in sources and len(sources) == 7


def test_errors_for_too_few_scenes_and_an_existing_output(rendered, tmp_path):
    cfg, root, _ = rendered
    first = sorted(d for d in (root / "single").iterdir() if d.is_dir())[0]
    shutil.copytree(first, tmp_path / "one" / first.name)
    with pytest.raises(DataFileError, match="one.*at least 2 DON scene folders"):
        composite_coco(tmp_path / "one", cfg, tmp_path / "coco")
    assert not (tmp_path / "coco").exists() and not (tmp_path / "coco.partial").exists()
    with pytest.raises(FileExistsError):
        composite_coco(root / "single", cfg, root / "coco")


# --- rendered clutter scenes in the train split -----------------------------------------------


def test_train_object_ids_are_the_train_scenes_shoes(rendered):
    cfg, root, _ = rendered
    # ci: 3 shoes, one per scene; the last scene (shoe 3) is the val split
    assert train_object_ids(root / "single", cfg.val_scene_fraction) == [1, 2]


def test_rendered_clutter_images_follow_the_composites_in_train(rendered, tmp_path):
    cfg, root, metrics = rendered
    full = compose(
        [
            "profile=ci",
            "render.camera.width=320",
            "render.camera.height=240",
            "render.camera.fx=262.5",
            "render.camera.fy=262.5",
            "render.camera.cx=159.5",
            "render.camera.cy=119.5",
            "render_clutter_train.num_scenes=2",
            "render_clutter_train.objects_range=[3,5]",
        ]
    )
    obj_ids = train_object_ids(root / "single", cfg.val_scene_fraction)
    render_clutter_scenes(full.render, full.render_clutter_train, root / "models", tmp_path / "clutter", obj_ids)
    mixed = composite_coco(root / "single", cfg, tmp_path / "coco", tmp_path / "clutter")
    train = read_coco(tmp_path / "coco" / "train" / "annotations.json")
    scenes = {d.name: read_bop_scene(d) for d in sorted((tmp_path / "clutter").iterdir())}
    rendered_images = [(name, im_id) for name, scene in scenes.items() for im_id in scene.images]
    assert mixed["train_clutter_images"] == len(rendered_images) > 0
    assert mixed["train_images"] == cfg.num_train + len(rendered_images)
    assert (tmp_path / "coco" / "val" / "annotations.json").read_bytes() == (
        root / "coco" / "val" / "annotations.json"
    ).read_bytes()
    masks_of = {}
    for ann in train["annotations"]:
        masks_of.setdefault(ann["image_id"], []).append(rle_to_mask(ann["segmentation"]))
    kept = dropped = 0
    for image, (name, im_id) in zip(train["images"][cfg.num_train :], rendered_images):
        assert image["sources"] == [{"bop_scene": name, "im_id": im_id}]
        scene = scenes[name]
        assert {gt.obj_id for gt in scene.images[im_id].gts} <= set(obj_ids)
        assert np.array_equal(read_rgb(tmp_path / "coco" / "train" / image["file_name"]), scene.rgb(im_id))
        expected = [
            scene.mask_visib(im_id, k)
            for k, info in enumerate(scene.images[im_id].gt_info)
            if info["visib_fract"] >= cfg.min_visible_fraction and scene.mask_visib(im_id, k).any()
        ]
        got = masks_of.get(image["id"], [])
        assert len(got) == len(expected) and all(np.array_equal(a, b) for a, b in zip(got, expected))
        kept += len(expected)
        dropped += len(scene.images[im_id].gts) - len(expected)
    assert kept > 0
    assert mixed["dropped_instances"] == metrics["dropped_instances"] + dropped


def test_a_missing_clutter_folder_is_named(rendered, tmp_path):
    cfg, root, _ = rendered
    with pytest.raises(DataFileError, match="nowhere.*render_clutter_train"):
        composite_coco(root / "single", cfg, tmp_path / "coco", tmp_path / "nowhere")
    assert not (tmp_path / "coco").exists() and not (tmp_path / "coco.partial").exists()


def test_photo_backgrounds_and_negatives_join_the_train_split_only(rendered, tmp_path):
    cfg, root, _ = rendered
    photos_cfg = dataclasses.replace(cfg, photo_backgrounds=0.5, photo_negatives=3)
    metrics = composite_coco(root / "single", photos_cfg, tmp_path / "coco")
    train = read_coco(tmp_path / "coco" / "train" / "annotations.json")
    val = read_coco(tmp_path / "coco" / "val" / "annotations.json")
    assert val == _splits(root)["val"]  # val stays the report's composites
    assert metrics["train_images"] == cfg.num_train + 3 and metrics["train_photo_negatives"] == 3
    annotated = {a["image_id"] for a in train["annotations"]}
    negatives = train["images"][cfg.num_train :]
    assert all(image["sources"] == [{"photo": True}] and image["id"] not in annotated for image in negatives)
    on_photo = [image for image in train["images"][: cfg.num_train] if image["sources"][0] == {"photo": True}]
    assert 0 < len(on_photo) < cfg.num_train
    scenes = {d.name: read_don_scene(d) for d in (root / "single").iterdir() if d.is_dir()}
    for image in on_photo:
        sources = [(s["scene"], s["frame"], s.get("shift", [0, 0])) for s in image["sources"][1:]]
        rgb = read_rgb(tmp_path / "coco" / "train" / image["file_name"])
        shoes = [shifted(scenes[name].mask(i), *shift) for name, i, shift in sources]
        background = ~np.any(shoes, axis=0)
        first_frame = scenes[sources[0][0]].rgb(sources[0][1])
        assert np.mean(rgb[background] != first_frame[background]) > 0.5  # not the first frame's table
        masks = [rle_to_mask(a["segmentation"]) for a in train["annotations"] if a["image_id"] == image["id"]]
        assert 1 <= len(masks) <= len(sources) and not np.any(np.sum(masks, axis=0) > 1)
        assert all(np.all(mask <= ~background) for mask in masks)  # every annotation lies on a pasted shoe


def test_shifts_keep_the_shoe_in_the_image_and_spread_it():
    mask = _box(8, 10, 6, 8)  # rows 8-13, columns 10-17 of 24 x 32
    rng = np.random.default_rng(0)
    moves = [random_shift(mask, 1.0, rng) for _ in range(200)]
    for dx, dy in moves:
        moved = shifted(mask, dx, dy)
        assert moved.sum() == mask.sum()  # nothing leaves the image
    dxs, dys = np.array(moves).T
    assert dxs.min() <= -8 and dxs.max() >= 12 and dys.min() <= -6 and dys.max() >= 8
    assert all(abs(dx) <= 7 and abs(dy) <= 5 for dx, dy in (random_shift(mask, 0.5, rng) for _ in range(50)))
    assert random_shift(mask, 0.0, rng) == (0, 0) and random_shift(np.zeros((H, W), bool), 1.0, rng) == (0, 0)
    rgb = np.arange(H * W * 3, dtype=np.uint8).reshape(H, W, 3)
    np.testing.assert_array_equal(shifted(rgb, 3, -2)[:-2, 3:], rgb[2:, :-3])
    assert not shifted(rgb, 3, -2)[-2:].any() and not shifted(rgb, 3, -2)[:, :3].any()
