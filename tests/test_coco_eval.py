"""COCO evaluation: exact predictions score 1, missing and wrong ones score less, none score 0."""

import numpy as np
import pytest

from shoepose.io.coco import annotation, coco_dataset
from shoepose.segmentation.coco_eval import STAT_NAMES, coco_evaluate, detection_results, format_table


def _box_of(mask):
    rows, cols = np.nonzero(mask)
    return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], dtype=np.float64)


def _results(image_id, masks, scores=None):
    """Detections of ``masks`` with their tight boxes, score 1 unless given."""
    return detection_results(image_id, scores or [1.0] * len(masks), [_box_of(m) for m in masks], masks)


def _disc(shape, centre, radius):
    v, u = np.mgrid[: shape[0], : shape[1]]
    return (u - centre[0]) ** 2 + (v - centre[1]) ** 2 < radius**2


@pytest.fixture
def ground_truth():
    shape = (120, 160)
    masks = {1: [_disc(shape, (40, 60), 25), _disc(shape, (110, 50), 20)], 2: [_disc(shape, (80, 60), 35)]}
    images = [{"id": i, "file_name": f"{i}.png", "width": 160, "height": 120} for i in masks]
    annotations, ann_id = [], 1
    for image_id, image_masks in masks.items():
        for mask in image_masks:
            annotations.append(annotation(ann_id, image_id, mask))
            ann_id += 1
    return coco_dataset(images, annotations), masks


def test_ground_truth_as_predictions_scores_one(ground_truth):
    gt, masks = ground_truth
    results = [r for image_id, ms in masks.items() for r in _results(image_id, ms)]
    stats = coco_evaluate(gt, results)
    for iou_type in ("bbox", "segm"):
        assert stats[iou_type]["AP"] == pytest.approx(1.0)
        assert stats[iou_type]["AP50"] == pytest.approx(1.0)
        assert stats[iou_type]["AR100"] == pytest.approx(1.0)
        assert set(stats[iou_type]) == set(STAT_NAMES)


def test_missing_and_shifted_predictions_score_less(ground_truth):
    gt, masks = ground_truth
    shifted = np.roll(masks[2][0], 12, axis=1)
    results = _results(1, masks[1][:1], [0.9]) + _results(2, [shifted], [0.8])
    stats = coco_evaluate(gt, results)
    assert stats["segm"]["AR100"] < 1.0
    assert 0.0 < stats["segm"]["AP"] < 1.0


def test_no_predictions_score_zero(ground_truth):
    gt, _ = ground_truth
    stats = coco_evaluate(gt, [])
    assert stats["bbox"]["AP"] == 0.0 and stats["segm"]["AR100"] == 0.0


def test_table_layout(ground_truth):
    gt, masks = ground_truth
    results = [r for image_id, ms in masks.items() for r in _results(image_id, ms)]
    table = format_table(coco_evaluate(gt, results)["segm"], "Segmentation", report=tuple(range(12)))
    assert "| AP | 0.50:0.95 | all | 100 | 1.000 | 0.000 |" in table
    assert "| AP | 0.50:0.95 | large | 100 | - |" in table  # no ground truth that large


def test_boxes_and_masks_are_scored_apart(ground_truth):
    """The box head's boxes score bbox, the masks segm: true boxes with masks shifted off the
    instances score bbox AP 1 and segm AP 0."""
    gt, masks = ground_truth
    results = []
    for image_id, ms in masks.items():
        shifted = [np.roll(m, 60, axis=1) for m in ms]
        results += detection_results(image_id, [1.0] * len(ms), [_box_of(m) for m in ms], shifted)
    stats = coco_evaluate(gt, results)
    assert stats["bbox"]["AP"] == pytest.approx(1.0)
    assert stats["segm"]["AP50"] == 0.0


def test_detection_results_need_one_box_per_mask(ground_truth):
    _, masks = ground_truth
    with pytest.raises(ValueError, match="one of each per detection, got 2, 1, 2"):
        detection_results(1, [1.0, 1.0], [_box_of(masks[1][0])], masks[1])
