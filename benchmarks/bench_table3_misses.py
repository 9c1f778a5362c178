"""Where DON's Table III misses come from: each view's object coordinates against the truth, and its registration from the truth.

For every Table III view of ``bench_don_registration``'s validation scenes (``evaluate_poses``'
selection with all such views, 56), with ``results/demo``'s network, templates and
``registration.don`` (it says so and writes nothing when absent):

- multi-link's global registration as ``evaluate_poses`` runs it (:func:`~shoepose.evaluation.table3.run_table3`'s
  steps), its error, fitted scale and view score (:func:`~shoepose.pose.turn_check.view_score`);
- the network's object coordinates over the shoe's visible pixels against the true ones, per
  axis of the class frame (x heel to toe, y across, z up): the Pearson correlation ``r`` and the
  spread ratio, the standard deviation of the network's over the truth's (1 for a coordinate that
  spans the shoe as the truth does; near 0 for one that hedges towards the class's mean);
- the view score of the true pose itself, the best over the templates and a grid of scales
  (``SCALE_STEP`` apart in the fitted scale's range): what the search would have to offer for the
  score to pick the truth;
- the same registration started from the true pose (``T_init``, no search), its error and view score;
- whether the shoe lies on its side (:func:`on_side`).

Each miss (not within 10 deg and 2 cm) falls in one of ``CAUSES``, by its length coordinate's ``r``:
``swapped`` (r < -``R_DECISIVE``: the network has heel and toe the wrong way round),
``uninformative`` (|r| < ``R_DECISIVE``), or, with the network right along the shoe, ``search`` where
the true pose has a higher view score than the search's pick (the score would take the truth: the
search did not offer it) and ``objective`` where it does not. Writes ``benchmarks/results/table3_misses.json`` and ``table3_misses.png`` (each
view's length-coordinate r against its spread ratio, successes and misses by cause).
Run: ``.venv/bin/python benchmarks/bench_table3_misses.py [--results DIR] [--name NAME]``; about a
minute on the 2-core VM. ``--results`` diagnoses another results folder (one that
``bench_descriptor_backbones.py --keep`` kept), into ``NAME.json`` and ``NAME.png``.
"""

from __future__ import annotations

import argparse
import dataclasses
import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_don_registration import validation_set  # noqa: E402
from common import DEMO_RESULTS, RESULTS_DIR, demo_run_missing, write_result  # noqa: E402
from tqdm import tqdm  # noqa: E402

from shoepose.config import read_config  # noqa: E402
from shoepose.descriptors.network import COORDINATE_CHANNELS, DenseDescriptorNet, load_descriptor_net  # noqa: E402
from shoepose.evaluation.pose_evaluation import HEADLINE  # noqa: E402
from shoepose.evaluation.table3 import (  # noqa: E402
    Table3View,
    case_errors,
    case_rng,
    case_view,
    network_descriptor_images,
    select_cases,
)
from shoepose.geometry.symmetry import Symmetries  # noqa: E402
from shoepose.geometry.transforms import invert_transform, scale_about, transform_points  # noqa: E402
from shoepose.io.bop import read_bop_scene  # noqa: E402
from shoepose.paths import ResultPaths  # noqa: E402
from shoepose.pose.pipeline import class_templates, registration_for_source  # noqa: E402
from shoepose.pose.registration import Template, register_templates, subsample_template  # noqa: E402
from shoepose.pose.turn_check import view_score  # noqa: E402

AXES = ("length", "width", "height")  # the class frame's x, y, z
R_DECISIVE = 0.5  # |r| of the length coordinate below which it carries no heel-to-toe direction
CAUSES = ("swapped", "uninformative", "search", "objective")
SCALE_STEP = 0.05
ON_SIDE_DEG = 45.0  # a shoe whose up is farther than this from the table's lies on its side
ALL_VIEWS = 1000  # more than there are: every view in the visible-fraction range


def coordinate_agreement(predicted_m: np.ndarray, true_m: np.ndarray) -> dict[str, dict[str, float]]:
    """Per axis of :data:`AXES`: Pearson ``r`` and ``spread_ratio`` (std of predicted over std of
    true) of N pixels' coordinates, both (N, 3) metres; plus the median 3-D error in cm."""
    out: dict[str, dict[str, float]] = {}
    for axis, name in enumerate(AXES):
        r = float(np.corrcoef(predicted_m[:, axis], true_m[:, axis])[0, 1])
        out[name] = {"r": r, "spread_ratio": float(predicted_m[:, axis].std() / true_m[:, axis].std())}
    out["error_cm_median"] = float(100 * np.median(np.linalg.norm(predicted_m - true_m, axis=1)))
    return out


def scored(result, template: Template, seen: Table3View, registration) -> float:
    """The view score of ``result``, a registration of ``template``; -inf when it failed."""
    if result.status != "ok":
        return float("-inf")
    posed = result.posed_points_camera_m(template.points_m, template.centre_m)
    return view_score(posed, template.descriptors, seen.observation, seen.view, registration)


def truth_view_score(
    templates: list[Template], T_camera_template_gt: np.ndarray, seen: Table3View, registration
) -> float:
    """The best view score of the true pose (4, 4) over ``templates`` and the scales from
    ``multilink.scale_min`` to ``scale_max`` in steps of :data:`SCALE_STEP`."""
    low, high = registration.multilink.scale_min, registration.multilink.scale_max
    scales = np.arange(low, high + 1e-9, SCALE_STEP)
    return max(
        view_score(
            transform_points(T_camera_template_gt, scale_about(t.points_m, t.centre_m, scale)),
            t.descriptors, seen.observation, seen.view, registration,
        )
        for t in templates
        for scale in scales
    )  # fmt: skip


def on_side(T_camera_world: np.ndarray, T_camera_model: np.ndarray) -> bool:
    """Whether the shoe lies on its side: its class frame's up (z) more than :data:`ON_SIDE_DEG` from
    the world's, the table's normal; both poses (4, 4)."""
    if T_camera_world is None:
        raise ValueError("on_side: the image has no camera pose (scene_camera.json's cam_R_w2c, cam_t_w2c)")
    up_world = (invert_transform(T_camera_world) @ T_camera_model)[:3, 2]
    return bool(np.degrees(np.arccos(np.clip(up_world[2], -1.0, 1.0))) > ON_SIDE_DEG)


def cause_of(record: dict) -> str | None:
    """The record's :data:`CAUSES` entry (module docstring); None for a success."""
    if record["search"]["success"]:
        return None
    r = record["coordinates"]["length"]["r"]
    if r < -R_DECISIVE:
        return "swapped"
    if r < R_DECISIVE:
        return "uninformative"
    return "search" if record["truth_view_score"] > record["search"]["view_score"] else "objective"


def diagnose_case(case, scene, descriptor_image_of, templates, T_template_model, registration, network) -> dict:
    """One view's record: the search's and the from-the-truth registration's outcomes, and the
    coordinate agreement over the shoe's visible pixels."""
    seen = case_view(scene, case, descriptor_image_of, registration, network)
    gt = scene.images[case.im_id].gts[case.gt_index]
    tried = [subsample_template(t, registration.template_points) for t in templates]
    T_camera_template_gt = gt.T_camera_model @ invert_transform(T_template_model)
    runs = {
        "search": register_templates(
            "multilink", templates, seen.observation, registration, rng=case_rng(registration, case), view=seen.view
        ),
        "from_truth": register_templates(
            "multilink", templates, seen.observation, registration, T_init=T_camera_template_gt, view=seen.view
        ),
    }
    record = {"scene": case.scene_dir.name, "im_id": case.im_id, "gt_index": case.gt_index}
    record["visib_fract"] = case.visib_fract
    record["on_side"] = on_side(scene.images[case.im_id].T_camera_world, gt.T_camera_model)
    for name, (result, index) in runs.items():
        deg, cm = case_errors(result, T_template_model, gt.T_camera_model, Symmetries.none())
        record[name] = {
            "deg": deg,
            "cm": cm,
            "success": bool(deg < HEADLINE.deg and cm < HEADLINE.cm),
            "scale": float(result.scale),
            "view_score": scored(result, tried[index], seen, registration),
            "ms": 1000 * result.seconds,
        }
    record["truth_view_score"] = truth_view_score(tried, T_camera_template_gt, seen, registration)
    shoe = scene.mask_visib(case.im_id, case.gt_index)
    true_m = scene.object_coords_m(case.im_id)[shoe]
    predicted_m = seen.descriptor_image[shoe][:, -COORDINATE_CHANNELS:] * network.coordinate_unit_m
    known = np.isfinite(true_m).all(axis=1) & np.isfinite(predicted_m).all(axis=1)
    record["coordinates"] = coordinate_agreement(predicted_m[known], true_m[known])
    record["cause"] = cause_of(record)
    return record


def summary(records: list[dict], scale_min: float) -> dict:
    """Counts by cause, and per group (``success`` and each cause): the length coordinate's median r
    and spread ratio (a hedging network's spread is small, a confused one's is not), the views whose
    fitted scale is ``scale_min``, those the run from the truth gets right, those whose true pose
    has a higher view score than the search's pick and the shoes lying on their side."""

    def median(values: list[float]) -> float | None:
        return round(statistics.median(values), 3) if values else None

    successes = [r for r in records if r["cause"] is None]
    out: dict = {"views": len(records), "successes": len(successes)}
    out["misses_by_cause"] = {cause: sum(r["cause"] == cause for r in records) for cause in CAUSES}
    groups = {"success": successes, **{cause: [r for r in records if r["cause"] == cause] for cause in CAUSES}}
    for name, group in groups.items():
        out[name] = {
            "length_r_median": median([r["coordinates"]["length"]["r"] for r in group]),
            "length_spread_ratio_median": median([r["coordinates"]["length"]["spread_ratio"] for r in group]),
            "at_scale_min": sum(abs(r["search"]["scale"] - scale_min) < 1e-3 for r in group),
            "from_truth_successes": sum(r["from_truth"]["success"] for r in group),
            "truth_scores_higher": sum(r["truth_view_score"] > r["search"]["view_score"] for r in group),
            "on_side": sum(r["on_side"] for r in group),
        }
    return out


def plot(records: list[dict], path) -> None:
    """Each view's length-coordinate r against its spread ratio, successes and misses by cause."""
    fig, ax = plt.subplots(figsize=(8.0, 4.2))
    styles = {None: ("o", "tab:green", "success"), "swapped": ("x", "tab:red", "miss: swapped")}
    styles |= {"uninformative": ("x", "tab:orange", "miss: uninformative")}
    styles |= {"search": ("x", "tab:blue", "miss: search"), "objective": ("x", "tab:purple", "miss: objective")}
    for cause, (marker, colour, label) in styles.items():
        group = [r["coordinates"]["length"] for r in records if r["cause"] == cause]
        if group:
            ax.scatter(
                [g["r"] for g in group], [g["spread_ratio"] for g in group], marker=marker, c=colour, label=label
            )
    for x in (-R_DECISIVE, R_DECISIVE):
        ax.axvline(x, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("Pearson r, network's length coordinate against the truth")
    ax.set_ylabel("spread ratio (std network / std truth)")
    ax.set_title("DON's Table III views (validation scenes)")
    ax.legend(fontsize=8, loc="upper left", bbox_to_anchor=(1.02, 1.0))
    fig.tight_layout()
    tmp = path.with_name(path.stem + ".tmp.png")
    fig.savefig(tmp, dpi=110)
    plt.close(fig)
    tmp.replace(path)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--results",
        type=Path,
        default=DEMO_RESULTS.results_dir,
        help="the results folder whose network, templates and settings are diagnosed (default: the demo's)",
    )
    parser.add_argument("--name", default="table3_misses", help="the result files' name (default: table3_misses)")
    args = parser.parse_args()
    if demo_run_missing("bench_table3_misses"):
        return
    paths = ResultPaths(args.results)
    cfg = read_config(paths.config_yaml)
    network: DenseDescriptorNet = load_descriptor_net(paths.descriptors_model, expected_cfg=cfg.descriptors)
    registration = registration_for_source(cfg.registration, "don")
    templates = class_templates(paths.templates_dir, paths.single_scenes_dir, cfg.registration)
    descriptor_image_of = network_descriptor_images(network)
    with validation_set() as (scenes_dir, _, _):
        cases = select_cases(scenes_dir, dataclasses.replace(cfg.evaluate_poses, table3_views=ALL_VIEWS))
        scenes = {d: read_bop_scene(d) for d in sorted({case.scene_dir for case in cases})}
        records = [
            diagnose_case(
                case, scenes[case.scene_dir], descriptor_image_of, templates.registration["don"],
                templates.T_template_model, registration, network,
            )
            for case in tqdm(cases, desc="Table III views")
        ]  # fmt: skip
    result = {"r_decisive": R_DECISIVE, "summary": summary(records, registration.multilink.scale_min)}
    print(result["summary"])
    plot(records, RESULTS_DIR / f"{args.name}.png")
    print(write_result(args.name, {**result, "results": str(args.results), "views": records}))


if __name__ == "__main__":
    main()
