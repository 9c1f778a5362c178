"""The class template's part in the DON success rates: which shoe it is fused from, and its sampling.

The class template is the TSDF surface of one single-shoe scene (``fuse_template.scene``) resampled
to ``fuse_template.num_points`` points with the seed ``fuse_template.seed``; registration takes
``registration.don.template_points`` of them. Two parts, on the validation scenes of
``bench_don_registration`` (its first ``IMAGES`` images, every shoe counted), multi-link with DON
descriptors, success at (10 deg, 2 cm); each template is fused into a temporary folder with the
demo's descriptor network:

- ``scenes``: a template from the first single-shoe scene of each shoe (seed 0), alone (no extra
  templates), scored with the true visible masks, overall, for shoes at least 30 % visible, and
  for those among them seen from their sole's side (the camera below the shoe's mid-height plane,
  in the shoe's own frame: shoes on their side with the sole towards the camera) and the rest.
- ``seeds``: the demo's own scene fused with each of ``SEEDS``, scored with the true masks,
  Mask R-CNN's and Mask R-CNN + SLIC's; per seed the paired comparison of SLIC against Mask R-CNN
  alone (shoes only one of them gets right, McNemar's p), and over the seeds the mean, standard
  deviation and range of each: how far a difference measured with one template is the template's.

Needs ``results/demo/`` (it says so and writes nothing when absent).
Run: ``.venv/bin/python benchmarks/bench_template.py [scenes|seeds]`` (both by default, or ``make
bench``); on the 2-core VM, the scenes 6 minutes alone and the seeds 24 (a CI run beside them for
9).
"""

from __future__ import annotations

import dataclasses
import statistics
import sys
from pathlib import Path

from bench_don_registration import predict_and_evaluate, rates_row, validation_set
from common import DEMO_RESULTS, demo_run_missing, write_result

from shoepose.config import read_config
from shoepose.descriptors.scenes import scene_dirs
from shoepose.evaluation.pose_evaluation import HEADLINE, InstanceResult, paired_comparison, success_rates
from shoepose.fusion.fuse_template import fuse_template
from shoepose.io.don import GROUND_TRUTH_DIR
from shoepose.io.images import read_yaml
from shoepose.predict import Predictor

SEEDS = (0, 1, 2, 3, 4)  # 0 is the demo's own template
MASK_SOURCES = ("gt", "maskrcnn", "maskrcnn_slic")
MIN_VISIBLE = 0.3
SUCCESS = f"success_{HEADLINE.name}"


def fuse(scene: int, seed: int, out_dir: Path, extra_scenes: list[int] | None = None) -> Path:
    """The demo's single-shoe scene ``scene`` fused with sampling seed ``seed`` into ``out_dir``, with
    ``extra_scenes`` as its extra templates (None: the demo's ``fuse_template.extra_scenes``)."""
    cfg = read_config(DEMO_RESULTS.config_yaml)
    extra = cfg.fuse_template.extra_scenes if extra_scenes is None else extra_scenes
    fuse_template(
        dataclasses.replace(cfg.fuse_template, scene=scene, seed=seed, extra_scenes=extra),
        cfg.descriptors,
        DEMO_RESULTS.single_scenes_dir,
        DEMO_RESULTS.descriptors_model,
        None,
        out_dir,
    )
    return out_dir


def first_scene_of_each_shoe() -> dict[int, int]:
    """{obj_id: the index, in name order, of its first single-shoe scene}."""
    first: dict[int, int] = {}
    for index, scene_dir in enumerate(scene_dirs(DEMO_RESULTS.single_scenes_dir)):
        first.setdefault(int(read_yaml(scene_dir / GROUND_TRUTH_DIR / "object.yaml")["obj_id"]), index)
    return first


def seen_from_the_sole(images: list) -> set[tuple[int, int, int]]:
    """(scene_id, im_id, gt_index) of the shoes of ``images`` (of ``clutter_images``) whose camera
    lies below their mid-height plane."""
    keys = set()
    for scene, im_id in images:
        for g, gt in enumerate(scene.images[im_id].gts):
            camera_in_object = -gt.T_camera_model[:3, :3].T @ gt.T_camera_model[:3, 3]
            if camera_in_object[2] < 0:
                keys.add((int(scene.scene_dir.name), im_id, g))
    return keys


def success(results: list[InstanceResult]) -> float | None:
    """The headline success rate of ``results`` (``success_rates``), rounded; None for no results."""
    return round(success_rates(results)[SUCCESS], 3) if results else None


def scenes_rows(scenes_dir: Path, images: list, model_points: tuple, tmp: Path) -> list[dict]:
    sole_side = seen_from_the_sole(images)
    rows = []
    for obj_id, scene in first_scene_of_each_shoe().items():
        template_dir = fuse(scene, 0, tmp / f"scene_{scene}", extra_scenes=[])  # this shoe's template alone
        predictor = Predictor(DEMO_RESULTS.results_dir, mask_source="none", template_dir=template_dir)
        results, milliseconds, frame_ms = predict_and_evaluate(predictor, scenes_dir, images, "gt", model_points)
        visible = [r for r in results if r.visib_fract >= MIN_VISIBLE]
        from_sole = [r for r in visible if (r.scene_id, r.im_id, r.gt_index) in sole_side]
        from_above = [r for r in visible if (r.scene_id, r.im_id, r.gt_index) not in sole_side]
        rows.append(
            {
                "scene": scene,
                "obj_id": obj_id,
                **rates_row(results, milliseconds, frame_ms),
                f"{SUCCESS}_visible_{MIN_VISIBLE:g}": success(visible),
                "seen_from_the_sole": len(from_sole),
                f"{SUCCESS}_seen_from_the_sole": success(from_sole),
                f"{SUCCESS}_seen_from_above": success(from_above),
            }
        )
        print(rows[-1], flush=True)
    return rows


def spread(values: list[float]) -> dict[str, float]:
    """Mean, sample standard deviation, min and max of ``values``, rounded for the JSON."""
    return {
        "mean": round(statistics.mean(values), 3),
        "sd": round(statistics.stdev(values), 3),
        "min": min(values),
        "max": max(values),
    }


def seeds_rows(scenes_dir: Path, images: list, model_points: tuple, tmp: Path) -> tuple[list[dict], dict]:
    scene = read_config(DEMO_RESULTS.config_yaml).fuse_template.scene
    rows = []
    for seed in SEEDS:
        template_dir = fuse(scene, seed, tmp / f"seed_{seed}")
        results = {}
        for mask_source in MASK_SOURCES:
            predictor = Predictor(
                DEMO_RESULTS.results_dir,
                mask_source="none" if mask_source == "gt" else mask_source,
                template_dir=template_dir,
            )
            results[mask_source], milliseconds, frame_ms = predict_and_evaluate(
                predictor, scenes_dir, images, mask_source, model_points
            )
            rows.append(
                {
                    "scene": scene,
                    "seed": seed,
                    "masks": mask_source,
                    **rates_row(results[mask_source], milliseconds, frame_ms),
                }
            )
            print(rows[-1], flush=True)
        slic = paired_comparison(results["maskrcnn_slic"], results["maskrcnn"])
        rows.append(
            {
                "scene": scene,
                "seed": seed,
                "masks": "maskrcnn_slic vs maskrcnn",
                **{k: round(v, 3) for k, v in slic.items()},
            }
        )
        print(rows[-1], flush=True)
    over_seeds = {masks: spread([r[SUCCESS] for r in rows if r["masks"] == masks]) for masks in MASK_SOURCES}
    over_seeds["maskrcnn_slic - maskrcnn"] = spread([r["difference"] for r in rows if "difference" in r])
    return rows, over_seeds


def main(parts: list[str]) -> None:
    if demo_run_missing("bench_template"):
        return
    with validation_set() as (scenes_dir, images, model_points):
        for part in parts:
            result = {"validation_images": len(images), "method": "multilink", "descriptors": "don"}
            if part == "scenes":
                result["rows"] = scenes_rows(scenes_dir, images, model_points, scenes_dir.parent)
            else:
                result["rows"], result[f"{SUCCESS}_over_seeds"] = seeds_rows(
                    scenes_dir, images, model_points, scenes_dir.parent
                )
            print(write_result(f"template_{part}", result))


if __name__ == "__main__":
    chosen = sys.argv[1:] or ["scenes", "seeds"]
    if not set(chosen) <= {"scenes", "seeds"}:
        sys.exit(f"bench_template: expected parts among scenes, seeds, got {chosen}")
    main(chosen)
