"""Multi-link with the demo's DON descriptors: the search and refinement of ``registration.don``, on validation scenes.

``registration`` was tuned on descriptors with the oracle's scale and noise
(``bench_registration``); DON's descriptors have another scale (its hinge margin is 0.5), far more
noise, and confuse a shoe's heel with its toe and its top with its side, so ``registration.don``
gives them their own kernel width, hypothesis search and refinement. This measures, with the demo's
trained models from ``results/demo/`` (it says so and writes nothing when absent), success at (10
deg, 2 cm) and (15 deg, 5 cm), ADD-S < 0.1 d and ms per registration for each setting of
``SETTINGS`` (keys of ``registration.don``, and the turn check's screening of ``registration``), on
the first ``IMAGES`` images of ``VALIDATION_SCENES`` clutter scenes rendered here with
``render_clutter``'s settings and seed ``VALIDATION_SEED`` (into a temporary folder: neither the
test scenes that ``estimate_poses`` scores nor Mask R-CNN's training scenes), with the true visible
masks and with Mask R-CNN + SLIC masks (every shoe in those images counts: a missed one is a
failure), and the report's Table III on those scenes (``evaluate_poses``' selection: heavily
occluded views, background left in, other shoes taken out, no initial pose): successes and median ms
of multi-link and feature ICP.
Run: ``.venv/bin/python benchmarks/bench_don_registration.py`` (or ``make bench``); 11 minutes on the
2-core VM in a fast hour (the twenty-eighth session's run).
"""

from __future__ import annotations

import contextlib
import dataclasses
import statistics
import tempfile
from collections.abc import Iterator
from pathlib import Path

from common import DEMO_RESULTS, demo_run_missing, write_result
from shoepose.config import RegistrationConfig, read_config
from shoepose.descriptors.network import load_descriptor_net
from shoepose.evaluation.evaluate_poses import model_points_and_diameters
from shoepose.evaluation.pose_evaluation import InstanceResult, evaluate_estimates, success_rates
from shoepose.evaluation.table3 import network_descriptor_images, run_table3, select_cases
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate
from shoepose.pose.pipeline import CLASS_OBJ_ID, class_templates, registration_for_source
from shoepose.predict import Predictor
from shoepose.synth.scenes import render_clutter_scenes

IMAGES = 30
VALIDATION_SCENES = 30
VALIDATION_SEED = 5  # render_clutter's own seed is 2 (the test scenes), render_clutter_train's 4
# The seventh session's search, the chosen one (conf/registration/default.yaml, registration.don),
# the chosen one with the class template alone, and some of its choices undone in turn (each with
# the one template: the extra templates triple a registration's time).
_SEVENTH = {"hypotheses": 8, "hypothesis_turns": "half_turns", "hypothesis_iterations": 30, "hypotheses_kept": 1,
            "hypothesis_voxel_size_m": 0.0, "refine": False, "extra_templates": False}
_CHOSEN = {"hypotheses": 0, "hypothesis_turns": "rotation_group", "hypothesis_iterations": 10, "hypotheses_kept": 3,
           "hypothesis_voxel_size_m": 0.015, "refine": True, "refine_method": "filterreg", "extra_templates": True}
_ONE_TEMPLATE = {**_CHOSEN, "extra_templates": False}
SETTINGS = (
    _SEVENTH,
    _CHOSEN,
    _ONE_TEMPLATE,
    {**_ONE_TEMPLATE, "hypothesis_voxel_size_m": 0.0},
    {**_ONE_TEMPLATE, "hypothesis_turns": "half_turns"},
    {**_ONE_TEMPLATE, "refine": False},
    {**_ONE_TEMPLATE, "refine_method": "icp"},
    {**_ONE_TEMPLATE, "turn_check_screen_iterations": 0},
)
MASK_SOURCES = ("gt", "maskrcnn_slic")


def render_validation_scenes(out_dir: Path) -> Path:
    """``VALIDATION_SCENES`` clutter scenes like the demo's test scenes, with another seed, in ``out_dir``."""
    cfg = read_config(DEMO_RESULTS.config_yaml)
    settings = dataclasses.replace(cfg.render_clutter, num_scenes=VALIDATION_SCENES, seed=VALIDATION_SEED)
    render_clutter_scenes(cfg.render, settings, DEMO_RESULTS.models_dir, out_dir)
    return out_dir


@contextlib.contextmanager
def validation_set() -> Iterator[tuple[Path, list, tuple]]:
    """The validation scenes rendered into a temporary folder (removed afterwards), the first ``IMAGES``
    of their images (:func:`clutter_images`) and the demo models' (points, diameters)."""
    model_points = model_points_and_diameters(DEMO_RESULTS.models_dir, DEMO_RESULTS.models_info)
    with tempfile.TemporaryDirectory() as tmp:
        scenes_dir = render_validation_scenes(Path(tmp) / "validation")
        yield scenes_dir, clutter_images(scenes_dir), model_points


def clutter_images(scenes_dir: Path) -> list:
    scenes = [read_bop_scene(d) for d in sorted(p for p in scenes_dir.iterdir() if p.is_dir())]
    return [(scene, im_id) for scene in scenes for im_id in scene.images][:IMAGES]


def with_setting(registration: RegistrationConfig, setting: dict) -> RegistrationConfig:
    """``registration`` with ``setting``: its keys of ``registration.don`` there, the others (the turn
    check's screening, which only DON's check uses) in ``registration`` itself."""
    don_keys = {f.name for f in dataclasses.fields(registration.don)}
    don = {key: value for key, value in setting.items() if key in don_keys}
    rest = {key: value for key, value in setting.items() if key not in don_keys}
    return dataclasses.replace(registration, don=dataclasses.replace(registration.don, **don), **rest)


def predict_and_evaluate(
    predictor: Predictor, scenes_dir: Path, images: list, mask_source: str, model_points: tuple
) -> tuple[list[InstanceResult], list[float]]:
    """The results of ``predictor`` on ``images`` (of :func:`clutter_images`) with ``mask_source``'s
    masks (``gt``: the true visible masks; else the predictor's own), every shoe of those images
    counted, and the ms of each registration; ``model_points``: (points, diameters) of
    :func:`model_points_and_diameters`."""
    estimates, milliseconds = [], []
    for scene, im_id in images:
        masks = None
        if mask_source == "gt":
            masks = [scene.mask_visib(im_id, g) for g in range(len(scene.images[im_id].gts))]
        prediction = predictor.predict_frame(scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera, masks=masks)
        milliseconds += [1000 * instance.seconds for instance in prediction.instances]
        estimates += [
            PoseEstimate(int(scene.scene_dir.name), im_id, CLASS_OBJ_ID, instance.score, instance.T_camera_model, 0.0)
            for instance in prediction.poses
        ]
    seen = {(int(scene.scene_dir.name), im_id) for scene, im_id in images}
    results = evaluate_estimates(estimates, scenes_dir, *model_points)
    return [r for r in results if (r.scene_id, r.im_id) in seen], milliseconds


def rates_row(results: list[InstanceResult], milliseconds: list[float]) -> dict:
    """The success rates of ``results`` and the median of ``milliseconds``, rounded for the JSON."""
    rates = success_rates(results)
    return {
        "instances": len(results),
        **{name: round(rates[name], 3) for name in ("success_10deg_2cm", "success_15deg_5cm", "success_adds_0.1d")},
        "ms_per_registration": round(statistics.median(milliseconds), 1) if milliseconds else None,
    }


def run_setting(
    predictor: Predictor, scenes_dir: Path, images: list, mask_source: str, setting: dict, model_points: tuple
) -> dict:
    """:func:`rates_row` of ``predictor`` with ``setting`` in its ``registration.don``."""
    registration = with_setting(predictor.config.registration, setting)
    predictor.config = dataclasses.replace(predictor.config, registration=registration)
    results, milliseconds = predict_and_evaluate(predictor, scenes_dir, images, mask_source, model_points)
    return {"masks": mask_source, **setting, **rates_row(results, milliseconds)}


def table3_counts(table: dict[str, dict], prefix: str = "") -> dict:
    """``run_table3``'s ``table`` flattened for a result row: each method's successes, cases and
    median ms (to 0.1 ms), keyed ``<prefix><method>_<key>``."""
    return {f"{prefix}{method}_{key}": (round(row[key], 1) if key == "median_ms" else row[key])
            for method, row in table.items() for key in ("successes", "cases", "median_ms")}


def table3_rows(scenes_dir: Path) -> list[dict]:
    cfg = read_config(DEMO_RESULTS.config_yaml)
    network = load_descriptor_net(DEMO_RESULTS.descriptors_model, expected_cfg=cfg.descriptors)
    descriptor_image_of = network_descriptor_images(network)  # the same 30 views for every setting
    cases = select_cases(scenes_dir, cfg.evaluate_poses)
    rows = []
    for setting in SETTINGS:
        registration = with_setting(cfg.registration, setting)
        templates = class_templates(DEMO_RESULTS.templates_dir, DEMO_RESULTS.single_scenes_dir, registration)
        table = run_table3(cases, descriptor_image_of, templates.registration["don"], templates.T_template_model,
                           registration_for_source(registration, "don"))
        rows.append({**setting, **table3_counts(table)})
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    if demo_run_missing("bench_don_registration"):
        return
    with validation_set() as (scenes_dir, images, model_points):
        rows = []
        for mask_source in MASK_SOURCES:
            predictor = Predictor(DEMO_RESULTS.results_dir, mask_source="none" if mask_source == "gt" else mask_source)
            for setting in SETTINGS:
                rows.append(run_setting(predictor, scenes_dir, images, mask_source, setting, model_points))
                print(rows[-1], flush=True)
        table3 = table3_rows(scenes_dir)
    result = {"validation_scenes": {"count": VALIDATION_SCENES, "seed": VALIDATION_SEED}, "images": len(images),
              "method": "multilink", "rows": rows, "table3": table3}
    print(write_result("don_registration", result))


if __name__ == "__main__":
    main()
