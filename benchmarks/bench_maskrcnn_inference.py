"""Mask R-CNN's inference settings: the demo's trained model scored on the composite val set with each.

Each setting of ``SETTINGS`` changes, at inference only, the proposals kept per image after the
RPN's NMS (``maskrcnn.rpn_post_nms_top_n_test``), the box NMS IoU, the detections kept per image
and the lowest score COCOeval sees (``eval_maskrcnn.score_threshold``). Each is scored as
``eval_maskrcnn`` scores the composite val set (COCO bbox and segm AP, AP50, AP75; the mean
inference ms per image, which includes the masks of every detection down to that score).

Needs ``make demo``'s Mask R-CNN and composites; it says so and writes nothing when they are absent.
Run: ``.venv/bin/python benchmarks/bench_maskrcnn_inference.py [RESULTS_DIR]`` (default
``results/demo``; another ``make demo`` results folder scores its own model on its own composites;
about 30 s a setting); each folder's runs are merged into ``benchmarks/results/maskrcnn_inference.json``.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path

from common import DEMO_RESULTS, RESULTS_DIR, write_result

from shoepose.config import read_config
from shoepose.io.coco import read_coco
from shoepose.paths import ResultPaths
from shoepose.segmentation.maskrcnn import load_maskrcnn
from shoepose.segmentation.maskrcnn_eval import evaluate_set, first_images

# name -> (proposals after the RPN's NMS, box NMS IoU, detections per image, lowest score scored)
SETTINGS = {
    "kept": (300, 0.5, 100, 0.001),
    "proposals_100": (100, 0.5, 100, 0.001),
    "proposals_500": (500, 0.5, 100, 0.001),
    "proposals_1000": (1000, 0.5, 100, 0.001),
    "box_nms_0.6": (300, 0.6, 100, 0.001),
    "detections_20": (300, 0.5, 20, 0.001),
    "score_0.05": (300, 0.5, 100, 0.05),
    "previous": (100, 0.5, 20, 0.05),
}
KEPT = ("AP", "AP50", "AP75")


def main(results: ResultPaths) -> None:
    if not (results.maskrcnn_model.is_file() and results.config_yaml.is_file()):
        print(f"bench_maskrcnn_inference: skipped: {results.results_dir} has no trained Mask R-CNN (run `make demo`)")
        return
    cfg = read_config(results.config_yaml)
    model, _ = load_maskrcnn(results.maskrcnn_model)
    val_dir = results.coco_dir / "val"
    val = first_images(read_coco(val_dir / "annotations.json"), cfg.eval_maskrcnn.max_val_images)
    paths = [val_dir / image["file_name"] for image in val["images"]]
    runs = {}
    for name, (proposals, box_nms_iou, detections, score) in SETTINGS.items():
        model.rpn._post_nms_top_n["testing"] = proposals
        model.roi_heads.nms_thresh = box_nms_iou
        model.roi_heads.detections_per_img = detections
        summary, _ = evaluate_set(model, name, val, paths, score, cfg.detection.mask_threshold)
        runs[name] = {
            "proposals": proposals,
            "box_nms_iou": box_nms_iou,
            "detections_per_image": detections,
            "score_threshold": score,
            **{f"val_{kind}_{stat}": round(summary[kind][stat], 4) for kind in ("bbox", "segm") for stat in KEPT},
            "inference_ms_per_image": round(summary["inference_ms_per_image"], 1),
        }
        print(name, runs[name], flush=True)
    path = RESULTS_DIR / "maskrcnn_inference.json"
    models = json.loads(path.read_text())["models"] if path.is_file() else {}
    models[results.results_dir.name] = {"iterations": cfg.maskrcnn.iterations, "runs": runs}
    write_result("maskrcnn_inference", {"models": models})


if __name__ == "__main__":
    main(ResultPaths(Path(sys.argv[1])) if len(sys.argv) > 1 else DEMO_RESULTS)
