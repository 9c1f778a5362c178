"""The two clean-ups around registration, on validation scenes: the support plane and duplicate estimates.

- ``registration.<source>.observation.support_plane_distance_m`` takes the frame's dominant plane,
  the table, out of the depth before masks are observed (:mod:`shoepose.geometry.support_plane`): a
  mask that bleeds onto the table then brings none of its points.
- ``registration.<source>.duplicate_distance_m`` keeps, of an image's estimates whose object-frame
  origins lie that close, only the best-scoring one (:mod:`shoepose.pose.duplicates`): a second
  estimate of a shoe would take another shoe's place among the n an image's score counts.

This runs ``shoepose predict``'s pipeline (:class:`~shoepose.predict.Predictor`: multi-link, the rest
of each mask) with the demo's trained models on every image of ``bench_don_registration``'s
validation scenes, for each (masks, descriptors) of ``CASES``, with the support plane kept (0) and
taken out, and with and without dropping duplicates, and measures success at (10 deg, 2 cm) (BOP's
rule; a missed shoe is a failure) of every shoe and of those at least ``MIN_VISIBLE`` visible, the
estimates the score counts from, and the median ms per registration. The duplicates are dropped
from the same registrations by :func:`~shoepose.pose.duplicates.duplicate_poses`, the rule
``Predictor`` applies.
Needs ``results/demo/`` (it says so and writes nothing when absent).
Run: ``.venv/bin/python benchmarks/bench_cleanup.py`` (or ``make bench``); 18 minutes alone on the
2-core VM.
"""

from __future__ import annotations

import dataclasses
import statistics

import numpy as np
from bench_don_registration import validation_set
from common import DEMO_RESULTS, demo_run_missing, with_changes, write_result
from tqdm import tqdm

from shoepose.evaluation.pose_evaluation import evaluate_estimates, success_rates
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate
from shoepose.pose.duplicates import duplicate_poses
from shoepose.pose.pipeline import CLASS_OBJ_ID, oracle_descriptors
from shoepose.predict import Predictor

MIN_VISIBLE = 0.3
CASES = (("maskrcnn_slic", "don"), ("maskrcnn_slic", "oracle"), ("gt", "don"), ("none", "don"))
PLANE_DISTANCES_M = (0.0, 0.01)
DUPLICATE_DISTANCE_M = 0.04


def predictions(predictor: Predictor, images: list, masks: str, descriptors: str) -> tuple[list, list[float]]:
    """(scene, im_id, FramePrediction) per image with ``masks`` (``gt``: the true visible masks) and
    ``descriptors`` (``don`` or ``oracle``), every registered instance kept (no duplicates dropped),
    and the ms of each registration."""
    out, milliseconds = [], []
    for scene, im_id in tqdm(images, desc=f"{masks}-{descriptors}", unit="image"):
        given = [scene.mask_visib(im_id, g) for g in range(len(scene.images[im_id].gts))] if masks == "gt" else None
        source = {} if descriptors == "don" else {"descriptor_image": oracle_descriptors(scene, im_id),
                                                   "descriptor_source": "oracle"}  # fmt: skip
        prediction = predictor.predict_frame(scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera,
                                             masks=given, **source)  # fmt: skip
        milliseconds += [1000 * instance.seconds for instance in prediction.instances]
        out.append((scene, im_id, prediction))
    return out, milliseconds


def score(frames: list, scenes_dir, model_points: tuple, duplicate_distance_m: float) -> dict:
    """Success rates of ``frames`` (of :func:`predictions`) with duplicates within ``duplicate_distance_m`` dropped."""
    estimates = []
    for scene, im_id, prediction in frames:
        poses = prediction.poses
        T = np.array([i.T_camera_model for i in poses]).reshape(-1, 4, 4)
        dropped = duplicate_poses(np.array([i.score for i in poses]), T, duplicate_distance_m)
        estimates += [PoseEstimate(int(scene.scene_dir.name), im_id, CLASS_OBJ_ID, i.score, i.T_camera_model, 0.0)
                      for i, d in zip(poses, dropped) if not d]  # fmt: skip
    results = evaluate_estimates(estimates, scenes_dir, *model_points)
    visible = success_rates(results, MIN_VISIBLE)
    return {
        "estimates": len(estimates), "instances": len(results),
        "success_10deg_2cm": round(success_rates(results)["success_10deg_2cm"], 3),
        "instances_visible": int(visible["instances"]),
        "success_10deg_2cm_visible": round(visible["success_10deg_2cm"], 3),
    }  # fmt: skip


def main() -> None:
    if demo_run_missing("bench_cleanup"):
        return
    predictors = {s: Predictor(DEMO_RESULTS.results_dir, mask_source=s) for s in ("maskrcnn_slic", "none")}
    predictors["gt"] = predictors["maskrcnn_slic"]  # its masks are not used: the true ones are given
    rows = []
    with validation_set() as (scenes_dir, _, model_points):
        scenes = [read_bop_scene(d) for d in sorted(p for p in scenes_dir.iterdir() if p.is_dir())]
        images = [(scene, im_id) for scene in scenes for im_id in scene.images]
        for masks, descriptors in CASES:
            predictor = predictors[masks]
            for plane_m in PLANE_DISTANCES_M:
                changes = {
                    f"{descriptors}.observation.support_plane_distance_m": plane_m,
                    f"{descriptors}.duplicate_distance_m": 0.0,
                }  # of the descriptor source's settings
                registration = with_changes(predictor.config.registration, changes)
                predictor.config = dataclasses.replace(predictor.config, registration=registration)
                frames, milliseconds = predictions(predictor, images, masks, descriptors)
                for duplicate_m in (0.0, DUPLICATE_DISTANCE_M):
                    rows.append({
                        "masks": masks, "descriptors": descriptors, "support_plane_distance_m": plane_m,
                        "duplicate_distance_m": duplicate_m, "images": len(images),
                        **score(frames, scenes_dir, model_points, duplicate_m),
                        "ms_per_registration": round(statistics.median(milliseconds), 1) if milliseconds else None,
                    })  # fmt: skip
                    print(rows[-1], flush=True)
    print(write_result("cleanup", {"method": "multilink", "min_visible": MIN_VISIBLE, "rows": rows}))


if __name__ == "__main__":
    main()
