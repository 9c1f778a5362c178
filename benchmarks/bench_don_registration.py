"""Multi-link with the demo's DON descriptors: the settings of ``registration.don`` and the local refinement.

``registration`` was tuned on descriptors with the oracle's scale and noise (``bench_registration``);
DON's descriptors have another scale (its hinge margin is 0.5), far more noise, and confuse a shoe's
heel with its toe, so ``registration.don`` gives them their own kernel width and hypothesis search.
This measures, with the demo's trained models from
``results/demo/`` (it says so and writes nothing when absent), success at (10 deg, 2 cm) and
(15 deg, 5 cm), ADD-S < 0.1 d and ms per registration for each setting of ``SETTINGS`` (keys of
``registration.don``, plus ``refine``), on the first ``IMAGES`` clutter images, with the true
visible masks and with Mask R-CNN + SLIC masks (every shoe in those images counts: a missed one is a
failure), and the report's Table III (``evaluate_poses``' 30 heavily occluded views, background left
in, other shoes taken out, no initial pose): successes and median ms of multi-link and feature ICP.
Run: ``.venv/bin/python benchmarks/bench_don_registration.py`` (or ``make bench``); about 20 minutes.
"""

from __future__ import annotations

import dataclasses
import statistics

from common import DEMO_RESULTS, demo_run_missing, write_result
from shoepose.config import RegistrationConfig, read_config
from shoepose.descriptors.network import load_descriptor_net
from shoepose.evaluation.evaluate_poses import model_points_and_diameters
from shoepose.evaluation.pose_evaluation import evaluate_estimates, success_rates
from shoepose.evaluation.table3 import network_descriptor_images, run_table3, select_cases
from shoepose.fusion.fuse_template import read_template
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate
from shoepose.pose.pipeline import CLASS_OBJ_ID, registration_for_source, registration_templates, template_to_model
from shoepose.predict import Predictor

IMAGES = 30
# The fifth session's search (hypotheses as drawn, ranked by descriptor), then the chosen one
# (conf/registration/default.yaml, registration.don) and each of its choices undone in turn.
_AS_DRAWN = {"sigma_descriptor": 0.1, "sigma_init_m": 0.006, "flip_hypotheses": False, "hypothesis_iterations": 0,
             "hypothesis_score": "descriptor", "refine": False}
_CHOSEN = {"sigma_descriptor": 0.1, "sigma_init_m": 0.1, "flip_hypotheses": True, "hypothesis_iterations": 30,
           "hypothesis_score": "fitness", "refine": False}
SETTINGS = (
    _AS_DRAWN,
    _CHOSEN,
    {**_CHOSEN, "flip_hypotheses": False},
    {**_CHOSEN, "hypothesis_score": "descriptor"},
    {**_CHOSEN, "sigma_init_m": 0.006},
    {**_CHOSEN, "sigma_descriptor": 0.4},
    {**_CHOSEN, "sigma_descriptor": 0.8},
    {**_CHOSEN, "refine": True},
)
MASK_SOURCES = ("gt", "maskrcnn_slic")


def clutter_images() -> list:
    scenes = [read_bop_scene(d) for d in sorted(p for p in DEMO_RESULTS.clutter_scenes_dir.iterdir() if p.is_dir())]
    return [(scene, im_id) for scene in scenes for im_id in scene.images][:IMAGES]


def with_setting(registration: RegistrationConfig, setting: dict) -> RegistrationConfig:
    """``registration`` with ``setting``: ``refine`` at the top, the other keys in ``registration.don``."""
    don = {key: value for key, value in setting.items() if key != "refine"}
    return dataclasses.replace(registration, refine=setting["refine"], don=dataclasses.replace(registration.don, **don))


def run_setting(predictor: Predictor, images: list, mask_source: str, setting: dict, model_points: tuple) -> dict:
    """``model_points``: (points, diameters) of :func:`model_points_and_diameters`."""
    registration = with_setting(predictor.config.registration, setting)
    predictor.config = dataclasses.replace(predictor.config, registration=registration)
    estimates, milliseconds = [], []
    for scene, im_id in images:
        masks = None
        if mask_source == "gt":
            masks = [scene.mask_visib(im_id, g) for g in range(len(scene.images[im_id].gts))]
        prediction = predictor.predict_frame(scene.rgb(im_id), scene.depth_m(im_id), scene.images[im_id].camera, masks=masks)
        milliseconds += [1000 * instance.seconds for instance in prediction.instances]
        estimates += [
            PoseEstimate(int(scene.scene_dir.name), im_id, CLASS_OBJ_ID, instance.fitness, instance.T_camera_model, 0.0)
            for instance in prediction.poses
        ]
    seen = {(int(scene.scene_dir.name), im_id) for scene, im_id in images}
    results = [r for r in evaluate_estimates(estimates, DEMO_RESULTS.clutter_scenes_dir, *model_points) if (r.scene_id, r.im_id) in seen]
    rates = success_rates(results)
    return {
        "masks": mask_source, **setting, "instances": len(results),
        **{name: round(rates[name], 3) for name in ("success_10deg_2cm", "success_15deg_5cm", "success_adds_0.1d")},
        "ms_per_registration": round(statistics.median(milliseconds), 1) if milliseconds else None,
    }


def table3_rows() -> list[dict]:
    cfg = read_config(DEMO_RESULTS.config_yaml)
    fused = read_template(DEMO_RESULTS.templates_dir)
    T_template_model = template_to_model(fused, DEMO_RESULTS.single_scenes_dir)
    network = load_descriptor_net(DEMO_RESULTS.descriptors_model, expected_cfg=cfg.descriptors)
    descriptor_image_of = network_descriptor_images(network)  # the same 30 views for every setting
    cases = select_cases(DEMO_RESULTS.clutter_scenes_dir, cfg.evaluate_poses)
    rows = []
    for setting in SETTINGS:
        registration = with_setting(cfg.registration, setting)
        template = registration_templates(fused, T_template_model, registration)["don"]
        table = run_table3(cases, descriptor_image_of, template, T_template_model, registration_for_source(registration, "don"))
        rows.append({**setting, **{f"{method}_{key}": (round(row[key], 1) if key == "median_ms" else row[key])
                                   for method, row in table.items() for key in ("successes", "cases", "median_ms")}})
        print(rows[-1], flush=True)
    return rows


def main() -> None:
    if demo_run_missing("bench_don_registration"):
        return
    images = clutter_images()
    model_points = model_points_and_diameters(DEMO_RESULTS.models_dir, DEMO_RESULTS.models_info)
    rows = []
    for mask_source in MASK_SOURCES:
        predictor = Predictor(DEMO_RESULTS.results_dir, mask_source="none" if mask_source == "gt" else mask_source)
        rows += [run_setting(predictor, images, mask_source, setting, model_points) for setting in SETTINGS]
        for row in rows[-len(SETTINGS):]:
            print(row, flush=True)
    result = {"images": len(images), "method": "multilink", "rows": rows, "table3": table3_rows()}
    print(write_result("don_registration", result))


if __name__ == "__main__":
    main()
