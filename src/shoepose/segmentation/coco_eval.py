"""COCO evaluation of instance masks and boxes with pycocotools, laid out as the report's Tables I-II.

The twelve standard numbers of ``COCOeval.summarize`` (AP at IoU 0.50:0.95, 0.50, 0.75; AP for
small, medium, large; AR at 1, 10, 100 detections; AR for small, medium, large) are returned under
the names of :data:`STAT_NAMES`. COCO marks a number it cannot compute (no ground truth in that
area range) as -1; it is kept as -1 here and shown as "-" in the tables.
"""

from __future__ import annotations

import contextlib
import io

import numpy as np
from pycocotools.coco import COCO
from pycocotools.cocoeval import COCOeval

from shoepose.io.coco import mask_to_rle

# (metric, IoU, area, max detections), in COCOeval.stats order
STAT_ROWS: tuple[tuple[str, str, str, int], ...] = (
    ("AP", "0.50:0.95", "all", 100),
    ("AP", "0.50", "all", 100),
    ("AP", "0.75", "all", 100),
    ("AP", "0.50:0.95", "small", 100),
    ("AP", "0.50:0.95", "medium", 100),
    ("AP", "0.50:0.95", "large", 100),
    ("AR", "0.50:0.95", "all", 1),
    ("AR", "0.50:0.95", "all", 10),
    ("AR", "0.50:0.95", "all", 100),
    ("AR", "0.50:0.95", "small", 100),
    ("AR", "0.50:0.95", "medium", 100),
    ("AR", "0.50:0.95", "large", 100),
)
STAT_NAMES = ("AP", "AP50", "AP75", "AP_small", "AP_medium", "AP_large",
              "AR1", "AR10", "AR100", "AR_small", "AR_medium", "AR_large")  # fmt: skip

# The report's Tables I (bbox) and II (segm), on its composite validation set.
REPORT_TABLES = {
    "bbox": (0.844, 0.977, 0.916, 0.256, 0.726, 0.901, 0.239, 0.864, 0.866, 0.307, 0.733, 0.925),
    "segm": (0.846, 0.966, 0.907, 0.145, 0.678, 0.909, 0.239, 0.867, 0.868, 0.227, 0.720, 0.929),
}


def detection_results(
    image_id: int, scores: list[float], boxes_xyxy: list[np.ndarray], masks: list[np.ndarray]
) -> list[dict]:
    """COCO result entries (category 1) of one image's detections: a score, a (4,) box ``x0, y0, x1, y1``
    in pixels and an (H, W) bool mask each.

    bbox is scored on the boxes and segm on the masks, as Detectron (and the report's Table I) score
    Mask R-CNN: the box head's boxes, not the boxes of the thresholded masks.
    """
    if not len(scores) == len(boxes_xyxy) == len(masks):
        counts = f"{len(scores)}, {len(boxes_xyxy)}, {len(masks)}"
        raise ValueError(f"scores, boxes_xyxy, masks: expected one of each per detection, got {counts}")
    results = []
    for score, box, mask in zip(scores, boxes_xyxy, masks):
        x0, y0, x1, y1 = (float(v) for v in box)
        results.append(
            {
                "image_id": int(image_id),
                "category_id": 1,
                "score": float(score),
                "segmentation": mask_to_rle(mask),
                "bbox": [x0, y0, x1 - x0, y1 - y0],
            }
        )
    return results


def _coco(dataset: dict) -> COCO:
    coco = COCO()
    coco.dataset = dataset
    with contextlib.redirect_stdout(io.StringIO()):
        coco.createIndex()
    return coco


def coco_evaluate(ground_truth: dict, results: list[dict]) -> dict[str, dict[str, float]]:
    """The twelve COCO numbers for ``"bbox"`` and ``"segm"`` of ``results`` against ``ground_truth``.

    ``ground_truth`` is a COCO dataset dict (images, annotations, categories); ``results`` are
    COCO result entries (:func:`detection_results`). Each type is scored on its own copy of the
    results (boxes without masks, masks without boxes), so that pycocotools takes each detection's
    area from the right geometry. No results at all score 0, not an error.
    """
    gt = _coco(ground_truth)
    stats = {}
    for iou_type, dropped in (("bbox", "segmentation"), ("segm", "bbox")):
        typed = [{k: v for k, v in r.items() if k != dropped} for r in results]
        if typed:
            with contextlib.redirect_stdout(io.StringIO()):
                detections = gt.loadRes(typed)
        else:
            detections = _coco(
                {"images": ground_truth["images"], "categories": ground_truth["categories"], "annotations": []}
            )
        evaluator = COCOeval(gt, detections, iou_type)
        with contextlib.redirect_stdout(io.StringIO()):
            evaluator.evaluate()
            evaluator.accumulate()
            evaluator.summarize()
        stats[iou_type] = {name: float(value) for name, value in zip(STAT_NAMES, evaluator.stats)}
    return stats


def format_table(stats: dict[str, float], title: str, report: tuple[float, ...] | None = None) -> str:
    """A markdown table of the twelve numbers, laid out like the report's Tables I and II."""
    header = "| Metric | IoU | Area | MaxDets | Value |" + (" Report |" if report else "")
    rule = "| --- | --- | --- | --- | --- |" + (" --- |" if report else "")
    lines = [f"**{title}**", "", header, rule]
    for k, ((metric, iou, area, max_dets), name) in enumerate(zip(STAT_ROWS, STAT_NAMES)):
        value = stats[name]
        cell = "-" if value < 0 else f"{value:.3f}"
        lines.append(f"| {metric} | {iou} | {area} | {max_dets} | {cell} |" + (f" {report[k]:.3f} |" if report else ""))
    return "\n".join(lines) + "\n"
