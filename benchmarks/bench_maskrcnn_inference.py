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
from typing import NamedTuple

from common import DEMO_RESULTS, RESULTS_DIR, write_result

from shoepose.config import compose, read_config
from shoepose.io.coco import read_coco
from shoepose.paths import ResultPaths
from shoepose.segmentation.maskrcnn import DETECTIONS_PER_IMAGE, load_maskrcnn
from shoepose.segmentation.maskrcnn_eval import evaluate_set, first_images


class Inference(NamedTuple):
    proposals: int  # kept per image after the RPN's NMS
    box_nms_iou: float
    detections_per_image: int
    score_threshold: float  # the lowest score COCOeval sees


_DEMO = compose(["profile=demo"])
KEPT_INFERENCE = Inference(  # the demo's settings; box NMS is torchvision's 0.5
    _DEMO.maskrcnn.rpn_post_nms_top_n_test, 0.5, DETECTIONS_PER_IMAGE, _DEMO.eval_maskrcnn.score_threshold
)
SETTINGS = {
    "kept": KEPT_INFERENCE,
    "proposals_100": KEPT_INFERENCE._replace(proposals=100),
    "proposals_500": KEPT_INFERENCE._replace(proposals=500),
    "proposals_1000": KEPT_INFERENCE._replace(proposals=1000),
    "box_nms_0.6": KEPT_INFERENCE._replace(box_nms_iou=0.6),
    "detections_20": KEPT_INFERENCE._replace(detections_per_image=20),
    "score_0.05": KEPT_INFERENCE._replace(score_threshold=0.05),
    "previous": Inference(100, 0.5, 20, 0.05),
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
    for name, setting in SETTINGS.items():
        model.rpn._post_nms_top_n["testing"] = setting.proposals
        model.roi_heads.nms_thresh = setting.box_nms_iou
        model.roi_heads.detections_per_img = setting.detections_per_image
        summary, _ = evaluate_set(model, name, val, paths, setting.score_threshold, cfg.detection.mask_threshold)
        runs[name] = {
            **setting._asdict(),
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
