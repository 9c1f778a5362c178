"""Per-stage throughput and the end-to-end latency of one frame, with the demo profile's trained artifacts.

Needs ``results/demo/`` from ``make demo`` (it says so and writes nothing when absent). Measured:

- composites per second (Algorithm 2: read the frames, paste, write PNG and annotations), on the
  demo's single-shoe scenes;
- Mask R-CNN training images per second (``TRAIN_ITERATIONS`` iterations of the demo settings on
  the demo's composites) and inference ms per image (the demo model on val composites);
- descriptor inference ms per image at the demo size (320x240) and at 640x480 (a crop network's:
  per object, one shoe-sized box at the image centre, its crop and the way back to the image);
- end to end, ``shoepose.predict.Predictor`` on ``FRAMES`` clutter frames at the demo size and
  upscaled to 640x480 (the networks see the demo size either way, registration uses every depth
  pixel): segmentation + SLIC, descriptors, observation + registration of every instance, per
  frame, for each registration method, in one process and with the detections registered in one
  worker process per core (``Predictor(workers=...)``); and the ms per instance (its observation and
  registration).

Each timed call runs after one warm-up call (and the end-to-end runs after a warm-up pass over every
configuration); medians over the frames.
Run: ``.venv/bin/python benchmarks/bench_pipeline.py`` (or ``make bench``).
"""

from __future__ import annotations

import dataclasses
import os
import statistics
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
import torch
from common import DEMO_RESULTS, demo_run_missing, write_result

from shoepose.config import read_config
from shoepose.descriptors.network import compute_descriptors, load_descriptor_net
from shoepose.io.bop import read_bop_scene
from shoepose.io.coco import read_coco
from shoepose.io.images import read_rgb
from shoepose.predict import Predictor
from shoepose.segmentation.composites import composite_coco
from shoepose.segmentation.maskrcnn import load_maskrcnn, predict, train_maskrcnn

FRAMES = 10
TRAIN_ITERATIONS = 8
COMPOSITES = 40


def _median_ms(seconds: list[float]) -> float:
    return round(1000 * statistics.median(seconds), 1)


def composites_per_second(cfg, tmp: Path) -> float:
    settings = dataclasses.replace(cfg.composite_coco, num_train=COMPOSITES, num_val=10)
    return round(composite_coco(DEMO_RESULTS.single_scenes_dir, settings, tmp / "coco")["images_per_second"], 2)


def maskrcnn_numbers(cfg, tmp: Path) -> dict[str, float]:
    settings = dataclasses.replace(
        cfg.maskrcnn,
        iterations=TRAIN_ITERATIONS,
        lr_steps=[],
        warmup_iterations=0,
        checkpoint_every=TRAIN_ITERATIONS,
        weights=None,
    )
    trained = train_maskrcnn(settings, DEMO_RESULTS.coco_dir / "train", tmp / "maskrcnn")
    model, _ = load_maskrcnn(DEMO_RESULTS.maskrcnn_model, expected_cfg=cfg.maskrcnn)
    val = read_coco(DEMO_RESULTS.coco_dir / "val" / "annotations.json")
    images = [read_rgb(DEMO_RESULTS.coco_dir / "val" / entry["file_name"]) for entry in val["images"][: FRAMES + 1]]
    seconds = []
    for rgb in images:
        start = time.perf_counter()
        predict(model, rgb, cfg.detection.score_threshold, cfg.detection.mask_threshold)
        seconds.append(time.perf_counter() - start)
    return {
        "train_images_per_second": round(trained["images_per_second"], 2),
        "inference_ms_per_image": _median_ms(seconds[1:]),
    }


def descriptor_ms(cfg) -> dict[str, float]:
    network = load_descriptor_net(DEMO_RESULTS.descriptors_model, expected_cfg=cfg.descriptors)
    rng = np.random.default_rng(0)
    out = {}
    for width, height in ((cfg.render.camera.width, cfg.render.camera.height), (640, 480)):
        rgb = rng.integers(0, 256, (height, width, 3), dtype=np.uint8)
        mask = None
        if network.crop_size:  # one object: a shoe-sized box (a quarter of the width) at the centre
            mask = np.zeros((height, width), bool)
            mask[3 * height // 8 : 5 * height // 8, 3 * width // 8 : 5 * width // 8] = True
        seconds = []
        for _ in range(FRAMES + 1):
            start = time.perf_counter()
            compute_descriptors(network, rgb, mask)
            seconds.append(time.perf_counter() - start)
        out[f"{width}x{height}"] = _median_ms(seconds[1:])
    return out


def clutter_frames(scale: float) -> list[tuple]:
    """(rgb, depth_m, camera) of the first FRAMES clutter images, resized by ``scale``."""
    frames = []
    for scene_dir in sorted(p for p in DEMO_RESULTS.clutter_scenes_dir.iterdir() if p.is_dir()):
        scene = read_bop_scene(scene_dir)
        for im_id in scene.images:
            camera = scene.images[im_id].camera.scaled(scale)
            size = (camera.width, camera.height)
            rgb, depth_m = scene.rgb(im_id), scene.depth_m(im_id)
            if scale != 1:
                rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_LINEAR)
                depth_m = cv2.resize(depth_m, size, interpolation=cv2.INTER_NEAREST)
            frames.append((rgb, depth_m, camera))
            if len(frames) == FRAMES + 1:
                return frames
    return frames


def end_to_end(method: str, workers: int, frames: list[tuple]) -> dict[str, float]:
    timings, registrations = [], []
    with Predictor(DEMO_RESULTS.results_dir, mask_source="maskrcnn_slic", method=method, workers=workers) as predictor:
        for k, (rgb, depth_m, camera) in enumerate(frames):
            prediction = predictor.predict_frame(rgb, depth_m, camera, seed=k)
            if k:  # the first frame is the warm-up (and starts the workers)
                timings.append(prediction.seconds)
                registrations += [i.seconds for i in prediction.instances]
    return {
        "frames": len(timings),
        "instances_per_frame": round(len(registrations) / len(timings), 1),
        **{
            f"{step}_ms": _median_ms([t[step] for t in timings])
            for step in ("masks", "descriptors", "registration", "total")
        },
        "ms_per_instance": _median_ms(registrations) if registrations else None,
    }


def main() -> None:
    if demo_run_missing("bench_pipeline"):
        return
    torch.manual_seed(0)
    cfg = read_config(DEMO_RESULTS.config_yaml)
    with tempfile.TemporaryDirectory() as tmp:
        result = {
            "threads": torch.get_num_threads(),
            "composites_per_second": composites_per_second(cfg, Path(tmp)),
            "maskrcnn": maskrcnn_numbers(cfg, Path(tmp)),
            "descriptor_inference_ms": descriptor_ms(cfg),
        }
    demo_size = f"{cfg.render.camera.width}x{cfg.render.camera.height}"
    sizes = {demo_size: clutter_frames(1.0), "640x480": clutter_frames(640 / cfg.render.camera.width)}
    workers = sorted({1, os.cpu_count() or 1})
    configurations = [(size, method, w) for size in sizes for method in ("multilink", "feature_icp") for w in workers]
    for size, method, w in configurations:  # a first pass warms every code path up; the second is timed
        end_to_end(method, w, sizes[size][:2])
    result["end_to_end"] = [
        {"size": size, "method": method, "workers": w, **end_to_end(method, w, sizes[size])}
        for size, method, w in configurations
    ]
    print(write_result("pipeline", result))


if __name__ == "__main__":
    main()
