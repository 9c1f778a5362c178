"""``shoepose <command> [hydra overrides]``: every stage without Snakemake.

A stage command composes ``conf/config.yaml`` through Hydra, so it takes Hydra's syntax and flags:
``shoepose render-single profile=ci render_single.num_scenes=3``, ``--cfg job`` to print the
config, ``-m`` for a multirun sweep (``shoepose objects -m objects.seed=0,1,2``). Outputs go to the
paths of :class:`shoepose.paths.ResultPaths` under ``results_dir``; the inputs a stage reads must
already be there (run the stages in DAG order, or let Snakemake do it).

``shoepose import-redwood RGBD_DIR INTRINSICS_JSON SCENE_DIR`` converts a Redwood/Open3D RGB-D
capture with a trajectory log into a DON-layout scene. ``shoepose predict RESULTS_DIR ...`` runs the
trained pipeline on the user's own frames (:mod:`shoepose.predict`).
"""

from __future__ import annotations

import argparse
import statistics
import sys
from collections.abc import Callable
from pathlib import Path

from shoepose.config import CONF_DIR, Config, validate
from shoepose.errors import ShoeposeError
from shoepose.paths import ResultPaths
from shoepose.stages import (
    composite_coco_stage,
    estimate_poses_stage,
    eval_descriptors_stage,
    eval_maskrcnn_stage,
    evaluate_poses_stage,
    fuse_template_stage,
    objects_stage,
    optimize_slic_stage,
    render_clutter_stage,
    render_clutter_train_stage,
    render_single_stage,
    report_stage,
    slic_crops_stage,
    train_descriptors_stage,
    train_maskrcnn_stage,
)


def _optimize_slic(config: Config, paths: ResultPaths) -> None:
    """Under ``-m`` (a sweep) each job writes to ``slic/multirun/<its overrides>/``, not over ``slic/``."""
    from hydra.core.hydra_config import HydraConfig
    from hydra.types import RunMode

    out_dir = None
    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        out_dir = (
            paths.slic_dir / "multirun" / (HydraConfig.get().job.override_dirname or str(HydraConfig.get().job.num))
        )
    optimize_slic_stage(config, paths, out_dir)


def _show_config(config: Config, paths: ResultPaths) -> None:
    """Print the config (``paths`` unused: every command takes both)."""
    from shoepose.config import to_yaml

    print(to_yaml(config), end="")


STAGE_COMMANDS: dict[str, tuple[Callable[[Config, ResultPaths], None], str]] = {
    "objects": (objects_stage, "generate the object class (or load mesh_dir) as BOP models"),
    "render-single": (render_single_stage, "render single-shoe scenes in the DON layout"),
    "render-clutter": (render_clutter_stage, "render cluttered test scenes in the BOP layout"),
    "render-clutter-train": (
        render_clutter_train_stage,
        "render clutter scenes of the train shoes for Mask R-CNN training",
    ),
    "composite-coco": (
        composite_coco_stage,
        "Algorithm 2 composites (and the rendered training clutter) as COCO train/val",
    ),
    "train-maskrcnn": (
        train_maskrcnn_stage,
        "train Mask R-CNN on composites and rendered clutter (resumes from a checkpoint)",
    ),
    "eval-maskrcnn": (eval_maskrcnn_stage, "COCO tables on the composite val set and the clutter scenes"),
    "slic-crops": (slic_crops_stage, "Mask R-CNN detections on the val composites as 100x100 crops"),
    "optimize-slic": (_optimize_slic, "the report's search for SLIC's k (sweep with -m slic.weight_missing=5,25,100)"),
    "train-descriptors": (train_descriptors_stage, "train the Dense Object Net on the single-shoe scenes (resumes)"),
    "eval-descriptors": (eval_descriptors_stage, "descriptor match errors within scenes and across shoes"),
    "fuse-template": (fuse_template_stage, "TSDF template of one single-shoe scene, coloured by descriptor"),
    "estimate-poses": (
        estimate_poses_stage,
        "poses of every shoe of the clutter scenes, per mask x descriptor x method",
    ),
    "evaluate-poses": (evaluate_poses_stage, "pose errors against ground truth, the ablation and Table III"),
    "report": (report_stage, "one self-contained HTML page of every stage's results (results/<profile>/report.html)"),
    "show-config": (_show_config, "print the composed, validated, resolved config"),
}


def _run_hydra(command: str, task: Callable[[Config, ResultPaths], None], overrides: list[str]) -> int:
    import hydra
    from omegaconf import DictConfig

    def job(cfg: DictConfig) -> None:
        try:
            config = validate(cfg)
            task(config, ResultPaths(Path(config.results_dir)))
        except ShoeposeError as error:
            print(f"shoepose {command}: error: {error}", file=sys.stderr)
            raise SystemExit(2) from None

    job.__name__ = command.replace("-", "_")  # names Hydra's job and its log file
    argv = sys.argv
    sys.argv = [f"shoepose {command}", *overrides]
    try:
        hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")(job)()
    finally:
        sys.argv = argv
    return 0


def _import_redwood(args: list[str]) -> int:
    from shoepose.io.redwood import redwood_to_don

    parser = argparse.ArgumentParser(
        prog="shoepose import-redwood", description="Redwood/Open3D RGB-D capture -> DON-layout scene"
    )
    parser.add_argument("rgbd_dir", type=Path, help="folder with color/, depth/ and the trajectory log")
    parser.add_argument("intrinsics_json", type=Path, help="Open3D intrinsics JSON (intrinsic_matrix column-major)")
    parser.add_argument("scene_dir", type=Path, help="DON scene folder to create")
    parser.add_argument("--trajectory", default="trajectory.log", help="log file name inside rgbd_dir")
    ns = parser.parse_args(args)
    try:
        redwood_to_don(ns.rgbd_dir, ns.intrinsics_json, ns.scene_dir, trajectory=ns.trajectory)
    except ShoeposeError as error:
        print(f"shoepose import-redwood: error: {error}", file=sys.stderr)
        return 2
    return 0


def _predict(args: list[str]) -> int:
    from shoepose.pose.registration import METHODS
    from shoepose.predict import MASK_SOURCES, Predictor, predict_frame_files, predict_scene

    parser = argparse.ArgumentParser(
        prog="shoepose predict",
        description="poses of the shoes in one RGB-D frame (--rgb, --depth, --camera) or in every frame of a DON-layout scene (--scene)",
    )
    parser.add_argument("results_dir", type=Path, help="a results folder of the pipeline, e.g. results/demo")
    parser.add_argument("--rgb", type=Path, help="RGB image (PNG or JPEG)")
    parser.add_argument("--depth", type=Path, help="depth registered to the RGB image, uint16 millimetre PNG")
    parser.add_argument("--camera", type=Path, help="intrinsics: DON camera_info.yaml or Open3D intrinsics JSON")
    parser.add_argument("--scene", type=Path, help="a DON-layout scene folder instead of one frame")
    parser.add_argument("--out", type=Path, required=True, help="folder to create for the JSON, BOP CSV and overlays")
    parser.add_argument(
        "--masks", choices=MASK_SOURCES, default="maskrcnn_slic", help="instance masks (default: maskrcnn_slic)"
    )
    parser.add_argument(
        "--method", choices=METHODS, default="multilink", help="registration method (default: multilink)"
    )
    parser.add_argument(
        "--template", type=Path, help="a template folder of fuse_template's (default: the results folder's)"
    )
    parser.add_argument(
        "--workers",
        type=int,
        default=1,
        help="processes that register a frame's detections at once (default: 1; they take a few seconds to start)",
    )
    ns = parser.parse_args(args)
    if ns.workers < 1:
        parser.error(f"--workers: expected at least 1, got {ns.workers}")
    given = [a is not None for a in (ns.rgb, ns.depth, ns.camera)]
    if (ns.scene is not None and any(given)) or (ns.scene is None and not all(given)):
        parser.error("give either --scene, or all of --rgb, --depth and --camera")
    if ns.out.exists():
        print(
            f"shoepose predict: error: {ns.out}: already exists; remove it first, it is never replaced", file=sys.stderr
        )
        return 2
    try:
        with Predictor(
            ns.results_dir, mask_source=ns.masks, method=ns.method, template_dir=ns.template, workers=ns.workers
        ) as predictor:
            if ns.scene is not None:
                predictions = predict_scene(predictor, ns.scene, ns.out)
            else:
                predictions = {0: predict_frame_files(predictor, ns.rgb, ns.depth, ns.camera, ns.out)}
    except (ShoeposeError, FileExistsError) as error:
        print(f"shoepose predict: error: {error}", file=sys.stderr)
        return 2
    poses = sum(len(p.poses) for p in predictions.values())
    instances = sum(len(p.instances) for p in predictions.values())
    rejected = sum(len(p.rejected) for p in predictions.values())
    print(
        f"{len(predictions)} frame(s): {instances} instance(s), {poses} pose(s), "
        f"{rejected} detection(s) rejected by their size; written to {ns.out}"
    )
    steps = next(iter(predictions.values())).seconds if predictions else {}
    medians = {step: statistics.median(p.seconds[step] for p in predictions.values()) for step in steps}
    print("median seconds per frame: " + ", ".join(f"{step} {seconds:.3f}" for step, seconds in medians.items()))
    return 0


def _usage() -> str:
    lines = ["usage: shoepose <command> [hydra overrides]", "", "commands:"]
    lines += [f"  {name:<16}{text}" for name, (_, text) in STAGE_COMMANDS.items()]
    lines.append(f"  {'import-redwood':<16}convert a Redwood/Open3D RGB-D capture to a DON-layout scene")
    lines.append(f"  {'predict':<16}poses in your own RGB-D frames with a results folder's trained pipeline (--help)")
    lines += ["", "Hydra flags work after the command: --cfg job, --help, -m (multirun)."]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    args = sys.argv[1:] if argv is None else list(argv)
    if not args or args[0] in ("-h", "--help"):
        print(_usage())
        return 0
    command, rest = args[0], args[1:]
    if command == "import-redwood":
        return _import_redwood(rest)
    if command == "predict":
        return _predict(rest)
    if command not in STAGE_COMMANDS:
        print(f"shoepose: error: unknown command {command!r}\n\n{_usage()}", file=sys.stderr)
        return 2
    return _run_hydra(command, STAGE_COMMANDS[command][0], rest)


if __name__ == "__main__":
    sys.exit(main())
