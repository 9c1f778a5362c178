"""The parts of DON's registration that compensate for ambiguous descriptors, each removed in turn, on validation scenes.

``registration.don`` gives the network's descriptors (another scale than the oracle's, far more
noise, heel and toe confused) their own kernel widths and a search that the oracle's descriptors do
not need: the 24 turned hypotheses (``hypotheses.turns: rotation_group``), the turn check, the
fuse_template's extra templates, the scale fit and, for every descriptor source, the second
registration of a mask's rest. This measures each part's worth with the demo's trained models from
``results/demo/`` (it says so and writes nothing when absent): every setting of ``SETTINGS`` (dotted
keys of ``registration.don``) changes the demo's configuration in one way, and
``lean`` drops every part at once. For each: success at (10 deg, 2 cm) and (15 deg, 5 cm), ADD-S <
0.1 d, median ms per registration and per frame, on the first ``IMAGES`` images of
``VALIDATION_SCENES`` clutter scenes rendered here with ``render_clutter``'s settings and seed
``VALIDATION_SEED`` (into a temporary folder: neither the test scenes that ``estimate_poses`` scores
nor Mask R-CNN's training scenes), with the true visible masks and with Mask R-CNN + SLIC masks
(every shoe in those images counts: a missed one is a failure; the rates also for shoes at least
30 % visible), and the report's Table III on those scenes (``evaluate_poses``' selection: heavily
occluded views, background left in, other shoes taken out, no initial pose): successes and median
ms of multi-link and feature ICP.
Run: ``.venv/bin/python benchmarks/bench_don_registration.py [name ...] [--masks gt maskrcnn_slic none]
[--no-table3] [--table3-views N] [--name FILE] [--results DIR]`` (or ``make bench``: every setting,
true and Mask R-CNN + SLIC masks, Table III); about 40 minutes on the 2-core VM. ``--results``
measures another results folder's descriptor network, templates and settings (one that
``bench_object_coordinates.trained_results`` made) on the same scenes. ``none`` registers the whole
image (the ablation's row without masks); ``--masks`` with no source runs Table III alone, about a
minute a setting on all 56 validation views (``--table3-views 1000``).
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import statistics
import tempfile
from collections.abc import Iterator
from pathlib import Path

from common import DEMO_RESULTS, demo_run_missing, with_changes, write_result

from shoepose.config import RegistrationSourcesConfig, read_config
from shoepose.descriptors.network import load_descriptor_net
from shoepose.evaluation.evaluate_poses import models_for_scoring
from shoepose.evaluation.pose_evaluation import InstanceResult, evaluate_estimates, success_rates
from shoepose.evaluation.table3 import network_descriptor_images, run_table3, select_cases
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate
from shoepose.paths import ResultPaths
from shoepose.pose.pipeline import CLASS_OBJ_ID, class_templates, registration_for_source
from shoepose.predict import Predictor
from shoepose.synth.scenes import render_clutter_scenes

IMAGES = 30
VALIDATION_SCENES = 30
VALIDATION_SEED = 5  # render_clutter's own seed is 2 (the test scenes), render_clutter_train's 4
_LEAN = {
    "hypotheses.turns": "none",
    "turn_check.turns": "none",
    "extra_templates": False,
    "mask_rest.rounds": 0,
    "multilink.scale_min": 1.0,
    "multilink.scale_max": 1.0,
}
SETTINGS = {  # name -> changes of registration.don (dotted keys below it)
    "demo": {},
    "no_turn_check": {"turn_check.turns": "none"},
    "turn_check_length_axis": {"turn_check.turns": "length_axis"},
    "turn_check_kept3": {"turn_check.kept": 3},
    "turn_check_kept5": {"turn_check.kept": 5},
    "hypotheses_half_turns": {"hypotheses.turns": "half_turns"},
    "hypotheses_unturned": {"hypotheses.turns": "none"},
    "one_template": {"extra_templates": False},
    "one_template_no_turn_check": {"extra_templates": False, "turn_check.turns": "none"},
    "no_mask_rest": {"mask_rest.rounds": 0},
    "rigid": {"multilink.scale_min": 1.0, "multilink.scale_max": 1.0},
    "scale_min_0.85": {"multilink.scale_min": 0.85},
    "scale_min_0.95": {"multilink.scale_min": 0.95},
    "lean": _LEAN,
    "lean_turn_check": {**_LEAN, "turn_check.turns": "rotation_group"},
    "lean_hypotheses": {**_LEAN, "hypotheses.turns": "rotation_group"},
    "sigma_descriptor_0.1": {"multilink.sigma_descriptor": 0.1},
    "sigma_descriptor_0.15": {"multilink.sigma_descriptor": 0.15},
    "sigma_descriptor_0.25": {"multilink.sigma_descriptor": 0.25},
    "outlier_weight_0.6": {"multilink.outlier_weight": 0.6},
    "outlier_weight_0.7": {"multilink.outlier_weight": 0.7},
    "outlier_weight_0.9": {"multilink.outlier_weight": 0.9},
    "outlier_weight_0.95": {"multilink.outlier_weight": 0.95},
    "sigma_init_0.05": {"multilink.sigma_init_m": 0.05},
    "sigma_init_0.15": {"multilink.sigma_init_m": 0.15},
    "sigma_min_0.003": {"multilink.sigma_min_m": 0.003},
    "sigma_min_0.006": {"multilink.sigma_min_m": 0.006},
    "refine_sigma_init_0.005": {"refine.sigma_init_m": 0.005},
    "refine_sigma_init_0.02": {"refine.sigma_init_m": 0.02},
    "agreement_weight_2": {"turn_check.agreement_weight": 2.0},
    "agreement_weight_3": {"turn_check.agreement_weight": 3.0},
    "agreement_weight_5": {"turn_check.agreement_weight": 5.0},
    "agreement_weight_10": {"turn_check.agreement_weight": 10.0},
    "inlier_distance_0.005": {"score.inlier_distance_m": 0.005},
    "inlier_distance_0.015": {"score.inlier_distance_m": 0.015},
    "hypotheses_iterations_20": {"hypotheses.iterations": 20},
    "hypotheses_kept_6": {"hypotheses.kept": 6},
    "hypotheses_kept_24": {"hypotheses.kept": 24},
    "hypotheses_kept_24_iterations_10": {"hypotheses.kept": 24, "multilink.iterations": 10},
    **{f"multilink_iterations_{n}": {"multilink.iterations": n} for n in (10, 15, 20)},
    "hypotheses_voxel_0.02": {"hypotheses.voxel_size_m": 0.02},
    "hypotheses_voxel_0.03": {"hypotheses.voxel_size_m": 0.03},
    "hypotheses_voxel_0.04": {"hypotheses.voxel_size_m": 0.04},
    "hypotheses_voxel_0.03_template_points_150": {"hypotheses.voxel_size_m": 0.03, "template_points": 150},
    "template_points_150": {"template_points": 150},
    "template_points_300": {"template_points": 300},
    "no_foreground": {"observation.foreground_distance_m": 0.0},
    **{f"foreground_{d}": {"observation.foreground_distance_m": d} for d in (0.2, 0.3, 0.35, 0.4, 0.45, 0.5)},
}
MASK_SOURCES = ("gt", "maskrcnn_slic", "none")  # true masks, the predictor's, the whole image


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
    model_points = models_for_scoring(DEMO_RESULTS.models_dir, DEMO_RESULTS.models_info)
    with tempfile.TemporaryDirectory() as tmp:
        scenes_dir = render_validation_scenes(Path(tmp) / "validation")
        yield scenes_dir, clutter_images(scenes_dir), model_points


def clutter_images(scenes_dir: Path) -> list:
    scenes = [read_bop_scene(d) for d in sorted(p for p in scenes_dir.iterdir() if p.is_dir())]
    return [(scene, im_id) for scene in scenes for im_id in scene.images][:IMAGES]


def with_setting(registration: RegistrationSourcesConfig, setting: dict) -> RegistrationSourcesConfig:
    """``registration`` with ``setting`` (of ``SETTINGS``) in DON's settings, ``registration.don``."""
    return dataclasses.replace(registration, don=with_changes(registration.don, setting))


def predict_and_evaluate(
    predictor: Predictor, scenes_dir: Path, images: list, mask_source: str, model_points: tuple
) -> tuple[list[InstanceResult], list[float], list[float]]:
    """The results of ``predictor`` on ``images`` (of :func:`clutter_images`) with ``mask_source``'s
    masks (``gt``: the true visible masks; else the predictor's own), every shoe of those images
    counted, the ms of each registration and the ms of each frame; ``model_points``: (points,
    diameters, symmetries) of :func:`models_for_scoring`."""
    estimates, registration_ms, frame_ms = [], [], []
    for scene, im_id in images:
        masks = None
        if mask_source == "gt":
            masks = [scene.mask_visib(im_id, g) for g in range(len(scene.images[im_id].gts))]
        prediction = predictor.predict_frame(
            scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera, masks=masks
        )
        registration_ms += [1000 * instance.seconds for instance in prediction.instances]
        frame_ms.append(1000 * prediction.seconds["total"])
        estimates += [
            PoseEstimate(int(scene.scene_dir.name), im_id, CLASS_OBJ_ID, instance.score, instance.T_camera_model, 0.0)
            for instance in prediction.poses
        ]
    seen = {(int(scene.scene_dir.name), im_id) for scene, im_id in images}
    results = evaluate_estimates(estimates, scenes_dir, *model_points)
    return [r for r in results if (r.scene_id, r.im_id) in seen], registration_ms, frame_ms


def rates_row(results: list[InstanceResult], registration_ms: list[float], frame_ms: list[float]) -> dict:
    """The success rates of ``results`` (all shoes, and those at least 30 % visible) and the median
    ms per registration and per frame, rounded for the JSON."""
    row: dict = {}
    for suffix, min_visib_fract in (("", 0.0), ("_visible_0.3", 0.3)):
        rates = success_rates(results, min_visib_fract)
        row[f"instances{suffix}"] = int(rates["instances"])
        for name in ("success_10deg_2cm", "success_15deg_5cm", "success_adds_0.1d"):
            row[f"{name}{suffix}"] = round(rates[name], 3)
    row["ms_per_registration"] = round(statistics.median(registration_ms), 1) if registration_ms else None
    row["ms_per_frame"] = round(statistics.median(frame_ms), 1)
    return row


def run_setting(
    predictor: Predictor,
    base: RegistrationSourcesConfig,
    scenes_dir: Path,
    images: list,
    mask_source: str,
    name: str,
    model_points: tuple,
) -> dict:
    """:func:`rates_row` of ``predictor`` with ``SETTINGS[name]`` in the demo's ``registration``, ``base``."""
    predictor.config = dataclasses.replace(predictor.config, registration=with_setting(base, SETTINGS[name]))
    results, registration_ms, frame_ms = predict_and_evaluate(predictor, scenes_dir, images, mask_source, model_points)
    return {"setting": name, "masks": mask_source, **SETTINGS[name], **rates_row(results, registration_ms, frame_ms)}


def table3_counts(table: dict[str, dict], prefix: str = "") -> dict:
    """``run_table3``'s ``table`` flattened for a result row: each method's successes, cases and
    median ms (to 0.1 ms), keyed ``<prefix><method>_<key>``."""
    return {
        f"{prefix}{method}_{key}": (round(row[key], 1) if key == "median_ms" else row[key])
        for method, row in table.items()
        for key in ("successes", "cases", "median_ms")
    }


def table3_tables(
    paths: ResultPaths, scenes_dir: Path, registrations: dict[str, RegistrationSourcesConfig], views: int | None = None
) -> dict[str, dict]:
    """``run_table3``'s table of the network of ``paths`` with each named registration of
    ``registrations``, on ``views`` views of ``scenes_dir`` (None: ``evaluate_poses.table3_views``)
    drawn as ``evaluate_poses`` draws them; the views' descriptors are computed once for all."""
    cfg = read_config(paths.config_yaml)
    network = load_descriptor_net(paths.descriptors_model, expected_cfg=cfg.descriptors)
    descriptor_image_of = network_descriptor_images(network)
    selection = cfg.evaluate_poses if views is None else dataclasses.replace(cfg.evaluate_poses, table3_views=views)
    cases = select_cases(scenes_dir, selection)
    tables = {}
    for name, registration in registrations.items():
        templates = class_templates(paths.templates_dir, paths.single_scenes_dir, registration)
        tables[name] = run_table3(
            cases,
            descriptor_image_of,
            templates.registration["don"],
            templates.T_template_model,
            registration_for_source(registration, "don"),
            network=network,
        )
    return tables


def table3_rows(paths: ResultPaths, scenes_dir: Path, names: list[str], views: int | None = None) -> list[dict]:
    """:func:`table3_tables` of the results folder ``paths`` with each setting of ``names`` in its
    ``registration``, one result row each."""
    base = read_config(paths.config_yaml).registration
    registrations = {name: with_setting(base, SETTINGS[name]) for name in names}
    rows = []
    for name, table in table3_tables(paths, scenes_dir, registrations, views).items():
        rows.append({"setting": name, **SETTINGS[name], **table3_counts(table)})
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="*", help=f"some of {', '.join(SETTINGS)} (default: all)")
    parser.add_argument(
        "--masks", nargs="*", choices=MASK_SOURCES, default=list(MASK_SOURCES[:2]), help="none given: Table III alone"
    )
    parser.add_argument("--no-table3", action="store_true", help="leave Table III out")
    parser.add_argument("--table3-views", type=int, help="Table III's views (default: evaluate_poses.table3_views)")
    parser.add_argument("--name", help="the result file's name (default: don_registration[_<masks>])")
    parser.add_argument(
        "--results",
        type=Path,
        default=DEMO_RESULTS.results_dir,
        help="the results folder whose descriptor network, templates and settings are measured (default: the demo's)",
    )
    args = parser.parse_args()
    names = args.settings or list(SETTINGS)
    if unknown := sorted(set(names) - set(SETTINGS)):
        parser.error(f"unknown settings {unknown}; expected some of {list(SETTINGS)}")
    if demo_run_missing("bench_don_registration"):
        return
    with validation_set() as (scenes_dir, images, model_points):
        rows = []
        for mask_source in args.masks:
            predictor = Predictor(args.results, mask_source="none" if mask_source == "gt" else mask_source)
            base = predictor.config.registration
            for name in names:
                rows.append(run_setting(predictor, base, scenes_dir, images, mask_source, name, model_points))
                print(rows[-1], flush=True)
        table3 = [] if args.no_table3 else table3_rows(ResultPaths(args.results), scenes_dir, names, args.table3_views)
    result = {
        "results": str(args.results),
        "validation_scenes": {"count": VALIDATION_SCENES, "seed": VALIDATION_SEED},
        "images": len(images),
        "method": "multilink",
        "rows": rows,
        "table3": table3,
    }
    partial = args.masks != list(MASK_SOURCES[:2])  # a run of other masks keeps the full run's file
    suffix = ("_" + "_".join(args.masks or ["table3"])) if partial else ""
    print(write_result(args.name or "don_registration" + suffix, result))


if __name__ == "__main__":
    main()
