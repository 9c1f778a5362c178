"""Which descriptor backbone: each setting of ``SETTINGS`` trained on the demo's scenes, scored.

Each setting is a list of Hydra overrides on top of the ``demo`` profile. It trains the descriptor
network and colours the demo's template with it (``bench_object_coordinates.trained_results``);
the setting ``demo`` takes ``results/demo``'s own network and template instead, the baseline of
the others with the same Mask R-CNN. Each is scored as the DAG does: ``eval_descriptors``'
best-match pixel errors on the held-out scenes (within a scene and across instances), the report's
Table III (multi-link, median ms per registration) on the test scenes and on the validation
scenes (``validation_table3_*``: the same draw of 30 occluded views, from the validation scenes, so
a setting can be chosen on Table III without the test scenes), and multi-link on the first 30
images of the validation scenes with the true masks and with the demo's Mask R-CNN + SLIC masks
(10 deg / 2 cm).
Reports the wall time of the training and the template.

Needs the demo's shoes, scenes, Mask R-CNN and SLIC search (``make demo``); it says so and writes
nothing when they are absent. Run: ``.venv/bin/python benchmarks/bench_descriptor_backbones.py
[NAME ...] [--keep DIR]`` (the named settings only; each result is merged into
``benchmarks/results/descriptor_backbones.json``). ``--keep`` keeps each trained setting's results
folder as ``DIR/<name>``, which ``bench_don_registration.py --results`` measures further; a
setting's training left there (stopped, or started by hand) resumes.
"""

from __future__ import annotations

import argparse
import contextlib
import json
import tempfile
import time
from pathlib import Path

from bench_don_registration import validation_set
from bench_object_coordinates import NEEDED, table3_row, trained_results, validation_row
from common import DEMO_RESULTS, RESULTS_DIR, write_result

from shoepose.config import compose, read_config
from shoepose.descriptors.evaluation import evaluate_descriptors

SETTINGS = {
    "demo": None,  # results/demo as make demo trained it
    "resnet18_scratch": ["descriptors.backbone=resnet18", "descriptors.weights=null", "descriptors.base_lr=0.0003"],
    "lite0_imagenet_lr1e-4": [
        "descriptors.backbone=efficientnet_lite0",
        "descriptors.weights=imagenet",
        "descriptors.base_lr=0.0001",
    ],
    "lite0_2800_iterations": ["descriptors.iterations=2800", "descriptors.lr_decay_every=700"],
    "lite0_multi_object_0.3": [
        "descriptors.pair_mix.within_scene=0.7",
        "descriptors.pair_mix.synthetic_multi_object=0.3",
    ],
    "lite0_different_object_0.3": [
        "descriptors.pair_mix.within_scene=0.7",
        "descriptors.pair_mix.different_object=0.3",
    ],
    "lite0_coordinate_weight3": ["descriptors.coordinate_loss_weight=3.0"],
    "lite0_lr3e-4": ["descriptors.base_lr=0.0003"],
    "lite0_coordinate_weight0.5": ["descriptors.coordinate_loss_weight=0.5"],
    "lite0_d6": ["descriptors.descriptor_dim=6"],
    "lite0_seed1": ["descriptors.seed=1"],
    "lite1": ["descriptors.backbone=efficientnet_lite1"],
    "lite0_crop_scale_1.8": ["descriptors.crop_scale_range=[0.8,1.8]"],
    "lite0_seed2": ["descriptors.seed=2"],
    "lite0_seed3": ["descriptors.seed=3"],
    "lite0_crop192": ["descriptors.crop_size=192"],
    "lite0_crop128": ["descriptors.crop_size=128"],
    "lite0_trainable3": ["descriptors.trainable_layers=3"],
    "lite0_trainable4": ["descriptors.trainable_layers=4"],
    "lite0_clutter_0.3": ["descriptors.pair_mix.clutter=0.3"],
    "lite0_clutter_1": ["descriptors.pair_mix.clutter=1.0"],
    "lite0_batch2": ["descriptors.batch_size=2"],
    "lite0_clutter_0.3_2600_iterations": [
        "descriptors.pair_mix.clutter=0.3",
        "descriptors.iterations=2600",
        "descriptors.lr_decay_every=650",
    ],
}
KEPT = ("pixel_error_median", "pixel_error_p90", "error_3d_cm_median")


def run_setting(overrides: list[str] | None, root: Path, validation: tuple) -> dict:
    """The figures of one setting; ``overrides`` None: ``results/demo``'s own network, no training."""
    start = time.perf_counter()
    if overrides is None:
        cfg, paths = read_config(DEMO_RESULTS.config_yaml), DEMO_RESULTS
    else:
        cfg, paths = compose(["profile=demo", *overrides]), trained_results(overrides, root)
    wall = time.perf_counter() - start
    metrics = evaluate_descriptors(
        cfg.eval_descriptors,
        cfg.descriptors,
        paths.descriptors_model,
        paths.single_scenes_dir,
        root / "eval_descriptors",
    )
    return {
        "overrides": overrides,
        "train_and_template_minutes": round(wall / 60, 1) if overrides is not None else None,
        "registration_sigma_descriptor": cfg.registration.don.multilink.sigma_descriptor,
        **{key: round(value, 4) for key, value in metrics.items() if key.endswith(KEPT)},
        **table3_row(paths),
        **table3_row(paths, validation[0], prefix="validation_table3_"),
        **validation_row(paths, *validation),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("settings", nargs="*", help=f"some of {', '.join(SETTINGS)} (default: all)")
    parser.add_argument(
        "--keep",
        type=Path,
        help="keep each trained setting's results folder as KEEP/<name> (default: a temporary folder, removed)",
    )
    args = parser.parse_args()
    missing = [str(path) for path in NEEDED if not path.exists()]
    if missing:
        print(f"bench_descriptor_backbones: skipped: missing {', '.join(missing)} (run `make demo` first)")
        return
    if unknown := sorted(set(args.settings) - set(SETTINGS)):
        parser.error(f"unknown settings {unknown}; expected some of {sorted(SETTINGS)}")
    path = RESULTS_DIR / "descriptor_backbones.json"
    root = contextlib.nullcontext(args.keep) if args.keep else tempfile.TemporaryDirectory()
    with validation_set() as validation, root as folder:
        for name in args.settings or list(SETTINGS):
            row = run_setting(SETTINGS[name], Path(folder) / name, validation)
            print(name, json.dumps(row), flush=True)
            runs = json.loads(path.read_text())["runs"] if path.is_file() else {}  # read late: runs side by side merge
            write_result("descriptor_backbones", {"runs": runs | {name: row}})


if __name__ == "__main__":
    main()
