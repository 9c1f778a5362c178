"""Why the demo Mask R-CNN falls short: does it fail to generalise, or fail to fit?

Needs ``results/demo/`` from ``make demo`` (it says so and writes nothing when absent). Measured:

- the demo model's COCO AP50 (bbox, segm) on the first ``SCORED`` training composites against the
  first ``SCORED`` val composites (seen against unseen shoes);
- a fit test: each backbone of ``FIT_BACKBONES`` trained from random weights with the demo
  settings for ``FIT_ITERATIONS`` iterations on only the first ``FIT_IMAGES`` training composites
  (``FIT_ITERATIONS * batch / FIT_IMAGES`` passes over each), then scored on those same images,
  with its seconds per iteration and its final losses (means over the last 20 iterations).

A network that cannot fit eight images in 75 passes is limited by how fast it learns from random
weights, which more data or augmentation cannot fix.
Run: ``.venv/bin/python benchmarks/bench_maskrcnn_fit.py`` (or ``make bench``); about 10 minutes.
"""

from __future__ import annotations

import dataclasses
import json
import tempfile
from pathlib import Path

import torch

from common import DEMO_RESULTS, demo_run_missing, write_result
from shoepose.config import read_config
from shoepose.io.coco import read_coco
from shoepose.segmentation.maskrcnn import load_maskrcnn, train_maskrcnn
from shoepose.segmentation.maskrcnn_eval import evaluate_set, first_images

SCORED = 100
FIT_IMAGES = 8
FIT_ITERATIONS = 150
FIT_BACKBONES = (("mobilenet_v3_fpn", "group_norm"), ("resnet18_fpn", "batch_norm"))


def first_composites(split_dir: Path, count: int) -> dict:
    """The COCO dataset of ``split_dir`` cut to its first ``count`` images."""
    return first_images(read_coco(split_dir / "annotations.json"), count)


def ap50(model_path: Path, split_dir: Path, dataset: dict, cfg) -> dict[str, float]:
    """bbox and segm AP50 of the model file on ``dataset`` (images under ``split_dir``), scored as
    ``eval_maskrcnn`` scores."""
    model, _ = load_maskrcnn(model_path)
    paths = [split_dir / image["file_name"] for image in dataset["images"]]
    summary, _ = evaluate_set(model, split_dir.name, dataset, paths, cfg.eval_maskrcnn.score_threshold, cfg.detection.mask_threshold)
    return {"bbox_AP50": round(summary["bbox"]["AP50"], 3), "segm_AP50": round(summary["segm"]["AP50"], 3)}


def fit_test(cfg, backbone: str, norm: str, tmp: Path) -> dict:
    """Train on the first FIT_IMAGES training composites only, score on them."""
    split_dir = tmp / "fit"
    (split_dir / "images").mkdir(parents=True, exist_ok=True)
    dataset = first_composites(DEMO_RESULTS.coco_dir / "train", FIT_IMAGES)
    for image in dataset["images"]:
        target = split_dir / image["file_name"]
        if not target.exists():
            target.symlink_to(DEMO_RESULTS.coco_dir / "train" / image["file_name"])
    (split_dir / "annotations.json").write_text(json.dumps(dataset))
    settings = dataclasses.replace(cfg.maskrcnn, backbone=backbone, norm=norm, iterations=FIT_ITERATIONS,
                                   lr_steps=[FIT_ITERATIONS - 10], checkpoint_every=FIT_ITERATIONS, weights=None)
    out_dir = tmp / f"{backbone}_{norm}"
    metrics = train_maskrcnn(settings, split_dir, out_dir)
    return {
        "backbone": backbone,
        "norm": norm,
        "seconds_per_iteration": round(metrics["seconds"] / FIT_ITERATIONS, 2),
        "final_losses": {name: round(metrics[name], 3) for name in ("loss_mask", "loss_box_reg", "loss_classifier")},
        "fit_on_its_training_images": ap50(out_dir / "model.pt", split_dir, dataset, cfg),
    }


def main() -> None:
    if demo_run_missing("bench_maskrcnn_fit"):
        return
    torch.manual_seed(0)
    cfg = read_config(DEMO_RESULTS.config_yaml)
    demo_model = {
        split: ap50(DEMO_RESULTS.maskrcnn_model, DEMO_RESULTS.coco_dir / split, first_composites(DEMO_RESULTS.coco_dir / split, SCORED), cfg)
        for split in ("train", "val")
    }
    with tempfile.TemporaryDirectory() as tmp:
        fits = [fit_test(cfg, backbone, norm, Path(tmp)) for backbone, norm in FIT_BACKBONES]
    result = {
        "threads": torch.get_num_threads(),
        "demo_model_on_first_composites": {"images_per_split": SCORED, **demo_model},
        "fit_test": {"images": FIT_IMAGES, "iterations": FIT_ITERATIONS, "runs": fits},
    }
    print(write_result("maskrcnn_fit", result))


if __name__ == "__main__":
    main()
