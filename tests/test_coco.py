"""COCO annotations: RLE encoding, the file format, and the clutter scenes as COCO ground truth."""

import contextlib
import io
import json

import numpy as np
import pytest
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from shoepose.config import compose
from shoepose.errors import DataFileError
from shoepose.io.bop import read_bop_scene
from shoepose.io.coco import (
    SHOE_CATEGORY,
    annotation,
    bop_scenes_to_coco,
    mask_to_rle,
    read_coco,
    rle_to_mask,
    write_coco,
)
from shoepose.synth.objects import make_objects
from shoepose.synth.scenes import render_clutter_scenes


@pytest.fixture(scope="module")
def clutter_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("coco")
    cfg = compose(["profile=ci", "render_clutter.objects_range=[4,6]"])
    make_objects(cfg.objects, root / "models", root / "models_info.json")
    render_clutter_scenes(cfg.render, cfg.render_clutter, root / "models", root / "clutter")
    (root / "clutter" / ".snakemake_timestamp").touch()
    return root / "clutter"


def test_rle_round_trip_is_exact_and_json(tmp_path):
    rng = np.random.default_rng(0)
    mask = rng.random((13, 21)) < 0.3
    mask[:, 0] = True  # a column and a row that tell Fortran from C order apart
    mask[12, :] = False
    rle = mask_to_rle(mask)
    assert isinstance(rle["counts"], str)
    assert rle["size"] == [13, 21]
    np.testing.assert_array_equal(rle_to_mask(rle), mask)
    write_coco(
        tmp_path / "a.json", [{"id": 1, "file_name": "x.png", "width": 21, "height": 13}], [annotation(1, 1, mask)]
    )
    loaded = json.loads((tmp_path / "a.json").read_text())
    np.testing.assert_array_equal(rle_to_mask(loaded["annotations"][0]["segmentation"]), mask)
    assert loaded["categories"] == [SHOE_CATEGORY]


def test_annotation_area_and_bbox():
    mask = np.zeros((10, 12), dtype=bool)
    mask[2:5, 3:9] = True  # rows 2..4, columns 3..8
    mask[7, 10] = True
    ann = annotation(5, 2, mask)
    assert ann["id"] == 5 and ann["image_id"] == 2 and ann["category_id"] == 1 and ann["iscrowd"] == 0
    assert ann["area"] == 19 and isinstance(ann["area"], int)
    assert ann["bbox"] == [3.0, 2.0, 8.0, 6.0]
    assert all(isinstance(v, float) for v in ann["bbox"])


def test_read_coco_errors(tmp_path):
    with pytest.raises(DataFileError, match="missing.json"):
        read_coco(tmp_path / "missing.json")
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(DataFileError, match="bad.json.*invalid JSON"):
        read_coco(tmp_path / "bad.json")
    (tmp_path / "no_images.json").write_text(json.dumps({"annotations": [], "categories": []}))
    with pytest.raises(DataFileError, match="no_images.json.*'images'"):
        read_coco(tmp_path / "no_images.json")
    write_coco(
        tmp_path / "ok.json",
        [{"id": 1, "file_name": "x.png", "width": 4, "height": 3}],
        [annotation(1, 1, np.ones((3, 4), dtype=bool))],
    )
    dataset = read_coco(tmp_path / "ok.json")
    del dataset["annotations"][0]["bbox"]
    (tmp_path / "no_bbox.json").write_text(json.dumps(dataset))
    with pytest.raises(DataFileError, match=r"no_bbox.json.*annotations\[0\].*'bbox'"):
        read_coco(tmp_path / "no_bbox.json")
    # pycocotools would silently keep one of two annotations that share an id
    dataset = read_coco(tmp_path / "ok.json")
    dataset["annotations"].append(dict(dataset["annotations"][0]))
    (tmp_path / "repeated.json").write_text(json.dumps(dataset))
    with pytest.raises(DataFileError, match=r"repeated.json.*annotations: id 1 is used more than once"):
        read_coco(tmp_path / "repeated.json")
    with pytest.raises(ValueError, match=r"annotations: id 1 is used more than once"):
        write_coco(tmp_path / "repeated_out.json", dataset["images"], dataset["annotations"])
    assert not (tmp_path / "repeated_out.json").exists()


def test_bop_scenes_to_coco_matches_mask_visib_and_skips_tiny(clutter_dir):
    visible = {}  # (scene, im_id, gt_index) -> mask_visib
    for scene_dir in sorted(p for p in clutter_dir.iterdir() if p.is_dir()):
        scene = read_bop_scene(scene_dir)
        for im_id, image in scene.images.items():
            for g in range(len(image.gts)):
                visible[scene_dir.name, im_id, g] = scene.mask_visib(im_id, g)
    counts = sorted(int(m.sum()) for m in visible.values())
    threshold = counts[len(counts) // 2]
    coco, paths = bop_scenes_to_coco(clutter_dir, threshold)
    assert [image["id"] for image in coco["images"]] == list(range(1, len(paths) + 1))
    assert [image["file_name"] for image in coco["images"]] == [str(p) for p in paths]
    assert all(p.is_absolute() and p.is_file() for p in paths)
    assert [a["id"] for a in coco["annotations"]] == list(range(1, len(coco["annotations"]) + 1))
    by_image = {image["id"]: image for image in coco["images"]}
    expected = [m for m in visible.values() if m.sum() >= threshold]
    assert 0 < len(expected) < len(visible)
    got = []
    for ann in coco["annotations"]:
        image = by_image[ann["image_id"]]
        mask = rle_to_mask(ann["segmentation"])
        assert mask.shape == (image["height"], image["width"])
        assert ann["area"] == mask.sum() >= threshold
        got.append(mask)
    # annotations follow (scene, im_id, gt_index) order, as the dict does
    assert len(got) == len(expected)
    for a, b in zip(got, expected):
        np.testing.assert_array_equal(a, b)
    nonempty = [m for m in visible.values() if m.any()]
    assert len(bop_scenes_to_coco(clutter_dir, 0)[0]["annotations"]) == len(nonempty)


def test_bop_scenes_to_coco_missing_folder(tmp_path):
    with pytest.raises(DataFileError, match="nowhere"):
        bop_scenes_to_coco(tmp_path / "nowhere", 1)


def _coco(dataset):
    coco = COCO()
    coco.dataset = dataset
    coco.createIndex()
    return coco


@pytest.mark.parametrize("iou_type", ["bbox", "segm"])
def test_ground_truth_as_predictions_has_ap_one(clutter_dir, iou_type):
    dataset, _ = bop_scenes_to_coco(clutter_dir, 1)
    key = "bbox" if iou_type == "bbox" else "segmentation"
    predictions = [
        {"image_id": a["image_id"], "category_id": a["category_id"], key: a[key], "score": 1.0}
        for a in dataset["annotations"]
    ]
    with contextlib.redirect_stdout(io.StringIO()):
        gt = _coco(dataset)
        evaluation = COCOeval(gt, gt.loadRes(predictions), iou_type)
        evaluation.evaluate()
        evaluation.accumulate()
        evaluation.summarize()
    assert evaluation.stats[0] == pytest.approx(1.0)  # AP at IoU 0.50:0.95
    assert evaluation.stats[1] == pytest.approx(1.0)  # AP at IoU 0.50
