"""DON's descriptors with and without the object-coordinate channels (``descriptors.object_coordinates``).

For each setting of ``VARIANTS`` and each seed of ``SEEDS``: the demo's descriptor network trained
from scratch (``profile=demo``, 2,000 iterations), the demo's template coloured with it
(``fuse_template``), then multi-link and feature ICP scored as ``bench_don_registration`` scores
them: the report's Table III (``evaluate_poses``' 30 views of the demo's clutter scenes) and the
first 30 images of its validation scenes, with the true visible masks and with the demo's Mask
R-CNN + SLIC masks (success at 10 deg, 2 cm over the shoes at least 30 % visible, and over every
shoe). Two seeds per setting, because one training's luck moves these numbers: the spread between
seeds is the yardstick for a difference between settings. A network of 3 iterations, nearly its
random initial weights, shows how much of each number the geometry (the turn check, the
refinement, the template's size) gives without descriptors worth the name.

It reads from ``results/demo/`` the shoes, the single-shoe scenes, the clutter scenes, Mask R-CNN
and the SLIC search (say so and write nothing when one is missing); ``make demo`` makes them.
Everything it trains goes into a temporary folder. Run: ``.venv/bin/python
benchmarks/bench_object_coordinates.py`` (or ``make bench``); 1 h 7 min on the 2-core VM (six
trainings, four of them of 9 minutes).
"""

from __future__ import annotations

import dataclasses
import tempfile
from pathlib import Path

from bench_don_registration import predict_and_evaluate, rates_row, table3_counts, table3_tables, validation_set
from common import DEMO_RESULTS, write_result

from shoepose.config import compose, read_config, to_yaml
from shoepose.descriptors.training import train_descriptors
from shoepose.fusion.fuse_template import fuse_template
from shoepose.paths import ResultPaths
from shoepose.predict import Predictor

# without the coordinate channels the pose stage has no foreground gate either
WITHOUT_COORDINATES = ["descriptors.object_coordinates=false", "registration.don.observation.foreground_distance_m=0"]
VARIANTS = {
    "don": WITHOUT_COORDINATES,
    "don + object coordinates": [],
    "untrained (3 iterations), for the floor": [*WITHOUT_COORDINATES, "descriptors.iterations=3"],
}
SEEDS = (0, 1)
NEEDED = (
    DEMO_RESULTS.models_dir,
    DEMO_RESULTS.single_scenes_dir,
    DEMO_RESULTS.clutter_scenes_dir,
    DEMO_RESULTS.config_yaml,
    DEMO_RESULTS.maskrcnn_model,
    DEMO_RESULTS.slic_search,
)
MASK_SOURCES = {"validation": "gt", "validation_maskrcnn_slic": "maskrcnn_slic"}  # JSON key prefix: masks


def trained_results(overrides: list[str], root: Path) -> ResultPaths:
    """A results folder in ``root`` with the demo's shoes, scenes, Mask R-CNN and SLIC search (linked,
    with the settings they were made with), and the descriptor network and template of
    ``profile=demo`` with ``overrides``, made here (a training of the same settings left in ``root``
    resumes)."""
    demo = read_config(DEMO_RESULTS.config_yaml)
    cfg = dataclasses.replace(
        compose(["profile=demo", *overrides]), maskrcnn=demo.maskrcnn, detection=demo.detection, slic=demo.slic
    )
    paths = ResultPaths(root)
    root.mkdir(parents=True, exist_ok=True)
    paths.config_yaml.write_text(to_yaml(cfg))
    for name in ("objects", "scenes", "maskrcnn", "slic"):
        if not (root / name).is_symlink():
            (root / name).symlink_to(DEMO_RESULTS.results_dir / name)
    train_descriptors(
        cfg.descriptors,
        paths.single_scenes_dir,
        paths.descriptors_model.parent,
        clutter_scenes_dir=paths.clutter_train_scenes_dir,
    )
    fuse_template(
        cfg.fuse_template,
        cfg.descriptors,
        paths.single_scenes_dir,
        paths.descriptors_model,
        paths.models_dir,
        paths.templates_dir,
    )
    return paths


def table3_row(paths: ResultPaths, clutter_dir: Path | None = None, prefix: str = "table3_") -> dict:
    """Table III of the descriptors of ``paths``: successes and median ms of each method, on the views
    ``evaluate_poses`` draws from ``clutter_dir`` (default: the test scenes of ``paths``), keyed
    ``<prefix><method>_<key>``."""
    registration = read_config(paths.config_yaml).registration
    table = table3_tables(paths, clutter_dir or paths.clutter_scenes_dir, {"kept": registration})["kept"]
    return table3_counts(table, prefix=prefix)


def validation_row(paths: ResultPaths, scenes_dir: Path, images: list, model_points: tuple) -> dict:
    """Multi-link on the validation ``images``, with the true masks and with Mask R-CNN + SLIC
    (:data:`MASK_SOURCES`): :func:`bench_don_registration.rates_row` of each, keyed by its prefix."""
    row = {}
    for prefix, mask_source in MASK_SOURCES.items():
        predictor = Predictor(paths.results_dir, mask_source="none" if mask_source == "gt" else mask_source)
        results, registration_ms, frame_ms = predict_and_evaluate(
            predictor, scenes_dir, images, mask_source, model_points
        )
        row |= {f"{prefix}_{key}": value for key, value in rates_row(results, registration_ms, frame_ms).items()}
    return row


def main() -> None:
    missing = [str(path) for path in NEEDED if not path.exists()]
    if missing:
        print(f"bench_object_coordinates: skipped: missing {', '.join(missing)} (see this script's docstring)")
        return
    rows = []
    with validation_set() as (scenes_dir, images, model_points), tempfile.TemporaryDirectory() as tmp:
        for name, overrides in VARIANTS.items():
            for seed in SEEDS:
                paths = trained_results([*overrides, f"descriptors.seed={seed}"], Path(tmp) / f"{len(rows)}")
                rows.append(
                    {
                        "descriptors": name,
                        "seed": seed,
                        **table3_row(paths),
                        **validation_row(paths, scenes_dir, images, model_points),
                    }
                )
                print(rows[-1], flush=True)
    print(write_result("object_coordinates", {"method": "multilink", "images": len(images), "rows": rows}))


if __name__ == "__main__":
    main()
