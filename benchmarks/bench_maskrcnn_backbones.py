"""Which Mask R-CNN backbone and schedule: each setting of ``SETTINGS`` trained on the demo's data, scored.

Each setting is a list of Hydra overrides on top of the ``demo`` profile. It trains on the demo's
composite train split; a setting whose ``render_clutter_train`` differs from the one the demo's
scenes were rendered with (``results/demo/config.yaml``) first renders its own training clutter, and
one that changes either that or ``composite_coco`` writes its own composites from the demo's
single-shoe scenes. Then it is scored as ``eval_maskrcnn`` scores: COCO
AP on the composite val set and on the rendered clutter scenes, inference time, and the detections
on the shoe-free frames of ``../shared/realdata/RGBD/color`` when that folder is there. Reports
seconds per training iteration and the whole training's wall time.

Needs the demo's rendered scenes and composites (``make demo``, or its stages up to
``composite_coco``); it says so and writes nothing when they are absent.
Run: ``.venv/bin/python benchmarks/bench_maskrcnn_backbones.py [NAME ...]`` (the named settings only;
each result is merged into ``benchmarks/results/maskrcnn_backbones.json``); all of them take about
two hours.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import tempfile
import time
from pathlib import Path

from common import DEMO_RESULTS, RESULTS_DIR, write_result
from omegaconf import OmegaConf

from shoepose.config import as_dict, compose
from shoepose.segmentation.composites import composite_coco, train_object_ids
from shoepose.segmentation.maskrcnn import train_maskrcnn
from shoepose.segmentation.maskrcnn_eval import evaluate_maskrcnn
from shoepose.synth.scenes import render_clutter_scenes

SHOE_FREE_DIR = Path(__file__).resolve().parents[2] / "shared" / "realdata" / "RGBD" / "color"
SHORT = ["maskrcnn.iterations=600", "maskrcnn.lr_steps=[450,550]"]
REPORT_COMPOSITES = [
    "composite_coco.max_shift=0",
    "composite_coco.photo_backgrounds=0",
    "composite_coco.photo_negatives=0",
]
# the 1,000-iteration schedule of the rows measured before channels-last convolutions made room for 1,200
DEMO_1000 = ["maskrcnn.iterations=1000", "maskrcnn.lr_steps=[750,900]", "maskrcnn.rpn_post_nms_top_n_train=1000"]
# the inference of the rows before 300 test proposals (they also kept 20 detections per image, not 100)
PREVIOUS_INFERENCE = ["maskrcnn.rpn_post_nms_top_n_test=100", "eval_maskrcnn.score_threshold=0.05"]
DEMO_1200 = [*PREVIOUS_INFERENCE, "maskrcnn.iterations=1200", "maskrcnn.lr_steps=[900,1080]"]
DEMO_1800 = ["maskrcnn.iterations=1800", "maskrcnn.lr_steps=[1350,1620]"]  # the kept schedule before 2,400
SETTINGS = {
    "lite0_frozen3_600": [*PREVIOUS_INFERENCE, *SHORT, *REPORT_COMPOSITES],
    "lite0_frozen3_600_photos": [*PREVIOUS_INFERENCE, *SHORT, "composite_coco.photo_negatives=600"],
    "lite0_frozen3_600_negatives3000": [*PREVIOUS_INFERENCE, *SHORT, "composite_coco.photo_negatives=3000"],
    "demo": [],
    "demo_no_distractors": [
        *PREVIOUS_INFERENCE,
        *DEMO_1000,
        "maskrcnn.roi_sampling_ratio=2",
        "maskrcnn.colour_jitter_prob=0",
        "render_clutter_train.distractors_range=[0,0]",
    ],
    "demo_roi_sampling1": [*PREVIOUS_INFERENCE, *DEMO_1000, "maskrcnn.colour_jitter_prob=0"],
    "demo_colour_jitter": [*PREVIOUS_INFERENCE, *DEMO_1000],
    "demo_negatives2000": [*DEMO_1200, "composite_coco.photo_negatives=2000"],
    "demo_trainable4": [*DEMO_1200, "maskrcnn.trainable_layers=4"],
    "demo_1400": [*PREVIOUS_INFERENCE, "maskrcnn.iterations=1400", "maskrcnn.lr_steps=[1050,1260]"],
    "demo_1800_proposals100": [*PREVIOUS_INFERENCE, *DEMO_1800],
    "demo_1800": DEMO_1800,
}
KEPT = ("AP", "AP50", "AP75")


def _demo_section(name: str) -> dict:
    """The config section ``name`` that the demo's results were made with."""
    return OmegaConf.to_container(OmegaConf.load(DEMO_RESULTS.results_dir / "config.yaml")[name], resolve=True)


def run_setting(overrides: list[str], tmp: Path) -> dict:
    cfg = compose(["profile=demo", *overrides])
    clutter_dir, coco_dir = DEMO_RESULTS.clutter_train_scenes_dir, DEMO_RESULTS.coco_dir
    if as_dict(cfg.render_clutter_train) != _demo_section("render_clutter_train"):
        clutter_dir = tmp / "clutter_train"
        obj_ids = train_object_ids(DEMO_RESULTS.single_scenes_dir, cfg.composite_coco.val_scene_fraction)
        render_clutter_scenes(cfg.render, cfg.render_clutter_train, DEMO_RESULTS.models_dir, clutter_dir, obj_ids)
    if clutter_dir != DEMO_RESULTS.clutter_train_scenes_dir or as_dict(cfg.composite_coco) != _demo_section(
        "composite_coco"
    ):
        coco_dir = tmp / "coco"
        composite_coco(DEMO_RESULTS.single_scenes_dir, cfg.composite_coco, coco_dir, clutter_dir)
    eval_cfg = cfg.eval_maskrcnn
    if SHOE_FREE_DIR.is_dir():
        eval_cfg = dataclasses.replace(eval_cfg, shoe_free_dir=str(SHOE_FREE_DIR))
    start = time.perf_counter()
    trained = train_maskrcnn(cfg.maskrcnn, coco_dir / "train", tmp / "model")
    wall = time.perf_counter() - start
    metrics = evaluate_maskrcnn(
        tmp / "model" / "model.pt",
        cfg.maskrcnn,
        cfg.detection,
        eval_cfg,
        coco_dir / "val",
        DEMO_RESULTS.clutter_scenes_dir,
        tmp / "eval",
    )
    shoe_free = json.loads((tmp / "eval" / "shoe_free.json").read_text())
    return {
        "overrides": overrides,
        "train_minutes": round(wall / 60, 1),
        "seconds_per_iteration": round(trained["seconds"] / cfg.maskrcnn.iterations, 2),
        **{
            f"{split}_{kind}_{stat}": round(metrics[f"{split}_{kind}_{stat}"], 3)
            for split in ("val", "clutter")
            for kind in ("bbox", "segm")
            for stat in KEPT
        },
        "inference_ms_per_image": round(metrics["val_inference_ms_per_image"], 1),
        "shoe_free_detections": shoe_free["detections"] if SHOE_FREE_DIR.is_dir() else None,
        "shoe_free_scores": shoe_free["images"],
    }


def main(names: list[str]) -> None:
    needed = [DEMO_RESULTS.coco_dir / "val" / "annotations.json", DEMO_RESULTS.clutter_scenes_dir]
    if not all(path.exists() for path in needed):
        print(
            f"bench_maskrcnn_backbones: skipped: {DEMO_RESULTS.results_dir} has no demo composites (run `make demo` first)"
        )
        return
    unknown = sorted(set(names) - set(SETTINGS))
    if unknown:
        raise SystemExit(f"bench_maskrcnn_backbones: unknown settings {unknown}; expected some of {sorted(SETTINGS)}")
    path = RESULTS_DIR / "maskrcnn_backbones.json"
    runs = json.loads(path.read_text())["runs"] if path.is_file() else {}
    for name in names or list(SETTINGS):
        with tempfile.TemporaryDirectory() as tmp:
            runs[name] = run_setting(SETTINGS[name], Path(tmp))
        print(name, json.dumps(runs[name]), flush=True)
        write_result("maskrcnn_backbones", {"runs": runs})


if __name__ == "__main__":
    main(sys.argv[1:])
