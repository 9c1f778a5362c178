"""The size check (``detection.max_extent_ratio``): how long the shoes' masks are in depth, and what it
takes out on the shoe-free living-room frames.

With the demo's trained artifacts from ``results/demo/`` (it says so and writes nothing when absent):

- on the first image of each of the demo's rendered training clutter scenes (Mask R-CNN's training
  scenes, neither the test scenes nor the validation scenes of the other benchmarks), the extent
  (:func:`shoepose.pose.size_check.mask_extent_m`, in the depth without its table) of every true
  visible mask and of every Mask R-CNN + SLIC mask, those of a detection matched to a shoe (mask IoU
  at least 0.5) and the others, over the class length (:func:`class_length_m` of the templates):
  percentiles, and how many of each lie above each ratio of ``RATIOS``;
- on the five shoe-free frames of ``../shared/realdata/RGBD`` (when there): ``shoepose.predict``'s
  instances and rejected detections with the demo settings, and the instances with the check off.

Run: ``.venv/bin/python benchmarks/bench_size_check.py`` (about 4 minutes on the 2-core VM).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
from common import DEMO_RESULTS, demo_run_missing, write_result
from tqdm import tqdm

from shoepose.io.bop import read_bop_scene
from shoepose.io.images import read_depth_m, read_rgb
from shoepose.io.redwood import read_open3d_intrinsics
from shoepose.pose.observation import without_support_plane
from shoepose.pose.pipeline import registration_for_source, slic_with_k_star
from shoepose.pose.size_check import mask_extent_m
from shoepose.predict import Predictor
from shoepose.segmentation.maskrcnn import drop_duplicates, mask_iou_matrix, predict
from shoepose.segmentation.slic import refine_detection

REALDATA = Path(__file__).resolve().parents[2] / "shared" / "realdata"
RATIOS = (2.0, 2.5, 3.0, 3.5)
MATCH_IOU = 0.5


def _summary(ratios: list[float]) -> dict:
    values = np.asarray([r for r in ratios if np.isfinite(r)])
    return {
        "masks": len(values),
        "ratio_percentiles_50_90_99_max": [round(float(v), 2) for v in np.percentile(values, [50, 90, 99, 100])],
        "above": {f"{ratio:g}": int((values > ratio).sum()) for ratio in RATIOS},
    }


def training_clutter_extents(predictor: Predictor) -> dict:
    cfg = predictor.config
    slic = slic_with_k_star(cfg.slic, DEMO_RESULTS.slic_search)
    plane_settings = registration_for_source(cfg.registration, "don")
    ratios = {"true": [], "matched": [], "unmatched": []}
    scene_dirs = sorted(p for p in DEMO_RESULTS.clutter_train_scenes_dir.iterdir() if p.is_dir())
    for scene_dir in tqdm(scene_dirs, desc="bench_size_check", unit="scene"):
        scene = read_bop_scene(scene_dir)
        im_id = next(iter(scene.images))
        camera, rgb = scene.images[im_id].camera, scene.rgb(im_id)
        depth_m = without_support_plane(camera, scene.depth_m(im_id), plane_settings)
        truths = [scene.mask_visib(im_id, k) for k in range(len(scene.images[im_id].gts))]
        detections = predict(predictor.maskrcnn, rgb, cfg.detection.score_threshold, cfg.detection.mask_threshold)
        detections = drop_duplicates([d for d in detections if d.mask.any()], cfg.detection.duplicate_mask_iou)
        masks = [refine_detection(rgb, d.box_xyxy, d.mask, slic) for d in detections]
        iou = mask_iou_matrix(masks, truths)
        ratios["true"] += [mask_extent_m(camera, depth_m, m) / predictor.class_length_m for m in truths if m.any()]
        for k, mask in enumerate(masks):
            matched = iou.shape[1] > 0 and iou[k].max() >= MATCH_IOU
            ratios["matched" if matched else "unmatched"].append(
                mask_extent_m(camera, depth_m, mask) / predictor.class_length_m
            )
    return {"images": len(scene_dirs), **{name: _summary(values) for name, values in ratios.items()}}


def shoe_free_frames(predictor: Predictor) -> dict | None:
    colour_dir = REALDATA / "RGBD" / "color"
    if not colour_dir.is_dir():
        return None
    camera = read_open3d_intrinsics(REALDATA / "camera_primesense.json")
    frames = {}
    for rgb_path in sorted(colour_dir.glob("*.jpg")):
        rgb, depth_m = read_rgb(rgb_path), read_depth_m(REALDATA / "RGBD" / "depth" / f"{rgb_path.stem}.png")
        checked = predictor.predict_frame(rgb, depth_m, camera)
        detection = predictor.config.detection
        predictor.config.detection = dataclasses.replace(detection, max_extent_ratio=0.0)
        unchecked = predictor.predict_frame(rgb, depth_m, camera)
        predictor.config.detection = detection
        frames[rgb_path.name] = {
            "instances": len(checked.instances),
            "rejected_extent_ratios": [round(r.extent_m / predictor.class_length_m, 2) for r in checked.rejected],
            "rejected_scores": [round(r.detection_score, 3) for r in checked.rejected],
            "instances_without_the_check": len(unchecked.instances),
        }
    return {
        "instances": sum(f["instances"] for f in frames.values()),
        "instances_without_the_check": sum(f["instances_without_the_check"] for f in frames.values()),
        "frames": frames,
    }


def main() -> None:
    if demo_run_missing("bench_size_check"):
        return
    predictor = Predictor(DEMO_RESULTS.results_dir)
    result = {
        "max_extent_ratio": predictor.config.detection.max_extent_ratio,
        "class_length_m": round(predictor.class_length_m, 4),
        "training_clutter": training_clutter_extents(predictor),
        "shoe_free_frames": shoe_free_frames(predictor),
    }
    print(write_result("size_check", result))


if __name__ == "__main__":
    main()
