"""One function per pipeline stage: the library call wrapped in its MLflow run.

Each takes the composed :class:`shoepose.config.Config` and the run's
:class:`shoepose.paths.ResultPaths`, and reads its own sections and paths from them. Both entry
points call these: the Snakemake scripts (``workflow/scripts/``) and the ``shoepose`` CLI.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from pathlib import Path

import numpy as np

from shoepose.config import Config, as_dict
from shoepose.paths import ResultPaths
from shoepose.tracking import stage_run

log = logging.getLogger(__name__)


def settings_hash(settings: dict, free_keys: tuple[str, ...] = ()) -> str:
    """A short stable hash of a stage's settings but ``free_keys`` (names the folder of its
    resumable state, so changing a setting that a resumed run may change still resumes)."""
    kept = {key: value for key, value in settings.items() if key not in free_keys}
    return hashlib.sha1(json.dumps(kept, sort_keys=True).encode()).hexdigest()[:12]


def folder_fingerprint(folder: Path) -> str:
    """A short hash of every file under ``folder`` (relative path and bytes) but hidden ones (such
    as Snakemake's ``.snakemake_timestamp``): names a training run's resumable state together with
    its settings, so new training data never resumes an old run."""
    folder = Path(folder)

    def visible(path: Path) -> bool:
        return not any(part.startswith(".") for part in path.relative_to(folder).parts)

    digest = hashlib.sha1()
    for path in sorted(p for p in folder.rglob("*") if p.is_file() and visible(p)):
        digest.update(str(path.relative_to(folder)).encode() + b"\0")
        with path.open("rb") as f:
            for chunk in iter(lambda: f.read(1 << 20), b""):
                digest.update(chunk)
    return digest.hexdigest()[:12]


def objects_stage(config: Config, paths: ResultPaths) -> None:
    """The ``objects`` rule: the object class as BOP models, ``models_info.json`` and a picture of them."""
    from shoepose.synth.objects import make_objects
    from shoepose.visualization import models_sheet

    cfg = config.objects
    with stage_run("objects", config.tracking, config.profile_name, {"objects": as_dict(cfg)}) as run:
        start = time.perf_counter()
        meshes = make_objects(cfg, paths.models_dir, paths.models_info)
        seconds = time.perf_counter() - start
        sizes_m = np.array([m.aabb_max_m - m.aabb_min_m for m in meshes.values()])
        run.log_metrics(
            {
                "num_objects": len(meshes),
                "mean_length_m": float(sizes_m[:, 0].mean()),
                "mean_triangles": float(np.mean([len(m.triangles) for m in meshes.values()])),
                "seconds": seconds,
            }
        )
        run.log_artifact(paths.models_info)
        models_sheet(meshes, paths.models_sheet)
        run.log_artifact(paths.models_sheet)


def render_single_stage(config: Config, paths: ResultPaths) -> None:
    """The ``render_single`` rule: single-shoe scenes in the DON layout."""
    from shoepose.synth.scenes import render_single_scenes
    from shoepose.visualization import single_scenes_sheet

    params = {"render": as_dict(config.render), "render_single": as_dict(config.render_single)}
    with stage_run("render_single", config.tracking, config.profile_name, params) as run:
        metrics = render_single_scenes(config.render, config.render_single, paths.models_dir, paths.single_scenes_dir)
        run.log_metrics(metrics)
        single_scenes_sheet(paths.single_scenes_dir, paths.single_sheet)
        run.log_artifact(paths.single_sheet)


def render_clutter_stage(config: Config, paths: ResultPaths) -> None:
    """The ``render_clutter`` rule: cluttered test scenes in the BOP layout."""
    from shoepose.synth.scenes import render_clutter_scenes
    from shoepose.visualization import clutter_scenes_sheet

    params = {"render": as_dict(config.render), "render_clutter": as_dict(config.render_clutter)}
    with stage_run("render_clutter", config.tracking, config.profile_name, params) as run:
        metrics = render_clutter_scenes(
            config.render, config.render_clutter, paths.models_dir, paths.clutter_scenes_dir
        )
        run.log_metrics(metrics)
        clutter_scenes_sheet(paths.clutter_scenes_dir, paths.clutter_sheet, config.objects.class_plural)
        run.log_artifact(paths.clutter_sheet)


def render_clutter_train_stage(config: Config, paths: ResultPaths) -> None:
    """The ``render_clutter_train`` rule: clutter scenes of the composite train split's shoes, for Mask R-CNN."""
    from shoepose.segmentation.composites import train_object_ids
    from shoepose.synth.scenes import render_clutter_scenes

    obj_ids = train_object_ids(paths.single_scenes_dir, config.composite_coco.val_scene_fraction)
    params = {
        "render": as_dict(config.render),
        "render_clutter_train": as_dict(config.render_clutter_train),
        "obj_ids": obj_ids,
    }
    with stage_run("render_clutter_train", config.tracking, config.profile_name, params) as run:
        run.log_metrics(
            render_clutter_scenes(
                config.render, config.render_clutter_train, paths.models_dir, paths.clutter_train_scenes_dir, obj_ids
            )
        )


def composite_coco_stage(config: Config, paths: ResultPaths) -> None:
    """The ``composite_coco`` rule: Algorithm 2 composites of single-shoe images and the rendered
    training clutter, COCO train/val."""
    from shoepose.segmentation.composites import composite_coco

    cfg = config.composite_coco
    with stage_run("composite_coco", config.tracking, config.profile_name, {"composite_coco": as_dict(cfg)}) as run:
        run.log_metrics(composite_coco(paths.single_scenes_dir, cfg, paths.coco_dir, paths.clutter_train_scenes_dir))


def _publish_training(
    run, metrics: dict[str, float], losses: list[str], curve_path: Path, trained: Path, model_path: Path
) -> None:
    """End of a training stage: the loss curves of this run (from MLflow, so a resumed run shows the
    iterations after the resume) to ``curve_path``, the final metrics, and the finished model moved
    from its training folder to ``model_path``."""
    from shoepose.visualization import curves_figure

    curves_figure({name: run.metric_history(name) for name in losses}, curve_path, "loss")
    run.log_artifact(curve_path)
    run.log_metrics(metrics)
    trained.replace(model_path)


def train_maskrcnn_stage(config: Config, paths: ResultPaths) -> None:
    """The ``train_maskrcnn`` rule: Mask R-CNN on the train split (composites and rendered clutter).

    Checkpoints go to ``maskrcnn/train_state/<hash of the settings and the training data>/``: a run
    killed part-way resumes from its last checkpoint when started again with the same settings and
    data (:func:`folder_fingerprint` of the train split), and different settings or data start
    afresh. The finished model is moved to ``maskrcnn/model.pt``; the loss curves of this run (from
    MLflow, so a resumed run shows the iterations after the resume) to ``maskrcnn/loss_curve.png``.
    """
    from shoepose.segmentation.maskrcnn import MODEL_NAME, RESUME_FREE_KEYS, train_maskrcnn

    cfg = config.maskrcnn
    train_dir = paths.coco_dir / "train"
    data = folder_fingerprint(train_dir)
    state_dir = paths.maskrcnn_train_state_dir / settings_hash(as_dict(cfg) | {"data": data}, RESUME_FREE_KEYS)
    with stage_run("train_maskrcnn", config.tracking, config.profile_name, {"maskrcnn": as_dict(cfg)}) as run:
        metrics = train_maskrcnn(cfg, train_dir, state_dir, run=run)
        losses = [name for name in metrics if name.startswith("loss")]
        _publish_training(run, metrics, losses, paths.maskrcnn_loss_curve, state_dir / MODEL_NAME, paths.maskrcnn_model)


def eval_maskrcnn_stage(config: Config, paths: ResultPaths) -> None:
    """The ``eval_maskrcnn`` rule: COCO tables on the composite val set and the clutter scenes."""
    from shoepose.segmentation.maskrcnn_eval import evaluate_maskrcnn

    params = {
        "maskrcnn": as_dict(config.maskrcnn),
        "detection": as_dict(config.detection),
        "eval_maskrcnn": as_dict(config.eval_maskrcnn),
    }
    with stage_run("eval_maskrcnn", config.tracking, config.profile_name, params) as run:
        metrics = evaluate_maskrcnn(
            paths.maskrcnn_model,
            config.maskrcnn,
            config.detection,
            config.eval_maskrcnn,
            paths.coco_dir / "val",
            paths.clutter_scenes_dir,
            paths.maskrcnn_dir,
        )
        run.log_metrics(metrics)
        for name in ("coco_eval_val.json", "coco_eval_clutter.json", "shoe_free.json", "tables.md", "overlays.png"):
            run.log_artifact(paths.maskrcnn_dir / name)


def slic_crops_stage(config: Config, paths: ResultPaths) -> None:
    """The ``slic_crops`` rule: Mask R-CNN on the first ``slic.max_crop_images`` val composites, each
    detection matched to a ground-truth instance as a ``slic.crop_size`` squared crop (only these two
    of ``slic`` matter here, so only they rerun it)."""
    from shoepose.segmentation.maskrcnn import load_maskrcnn
    from shoepose.segmentation.slic_crops import build_crops, write_crops

    crop_size, max_images, detection = config.slic.crop_size, config.slic.max_crop_images, config.detection
    params = {
        "maskrcnn": as_dict(config.maskrcnn),
        "detection": as_dict(detection),
        "slic": {"crop_size": crop_size, "max_crop_images": max_images},
    }
    with stage_run("slic_crops", config.tracking, config.profile_name, params) as run:
        model, _ = load_maskrcnn(paths.maskrcnn_model, expected_cfg=config.maskrcnn)
        crops = build_crops(
            model, paths.coco_dir / "val", detection.score_threshold, detection.mask_threshold, crop_size, max_images
        )
        write_crops(paths.slic_crops, crops)
        mean_iou = float(np.mean(crops["iou"])) if len(crops["iou"]) else 0.0
        run.log_metrics({"crops": len(crops["rgb"]), "mean_match_iou": mean_iou})


def optimize_slic_stage(config: Config, paths: ResultPaths, out_dir: Path | None = None) -> None:
    """The ``optimize_slic`` rule: the report's search for SLIC's k on the crop dataset, written to
    ``out_dir`` (default: ``slic/``; a sweep job's own folder)."""
    from shoepose.segmentation.slic_crops import read_crops
    from shoepose.segmentation.slic_search import run_search

    out_dir = paths.slic_dir if out_dir is None else out_dir
    with stage_run("optimize_slic", config.tracking, config.profile_name, {"slic": as_dict(config.slic)}) as run:
        run.log_metrics(run_search(read_crops(paths.slic_crops), config.slic, out_dir))
        for name in ("search.json", "loss_curve.png", "examples.png"):
            run.log_artifact(out_dir / name)


def train_descriptors_stage(config: Config, paths: ResultPaths) -> None:
    """The ``train_descriptors`` rule: the Dense Object Net on the single-shoe scenes (and with
    ``descriptors.pair_mix.clutter`` > 0 on render_clutter_train's scenes).

    Resumable like :func:`train_maskrcnn_stage`: checkpoints in
    ``descriptors/train_state/<hash of the settings and the scenes trained on>/``.
    """
    from shoepose.descriptors.training import MODEL_NAME, RESUME_FREE_KEYS, train_descriptors

    cfg = config.descriptors
    clutter_dir = paths.clutter_train_scenes_dir if cfg.pair_mix.clutter else None
    data = folder_fingerprint(paths.single_scenes_dir)
    if clutter_dir is not None:
        data = {"single": data, "clutter": folder_fingerprint(clutter_dir)}
    state_dir = paths.descriptors_train_state_dir / settings_hash(as_dict(cfg) | {"data": data}, RESUME_FREE_KEYS)
    with stage_run("train_descriptors", config.tracking, config.profile_name, {"descriptors": as_dict(cfg)}) as run:
        metrics = train_descriptors(cfg, paths.single_scenes_dir, state_dir, run=run, clutter_scenes_dir=clutter_dir)
        losses = [name for name in metrics if name.endswith("loss")]
        _publish_training(
            run, metrics, losses, paths.descriptors_loss_curve, state_dir / MODEL_NAME, paths.descriptors_model
        )


def eval_descriptors_stage(config: Config, paths: ResultPaths) -> None:
    """The ``eval_descriptors`` rule: best-match errors within scenes and across shoes."""
    from shoepose.descriptors.evaluation import evaluate_descriptors

    params = {"descriptors": as_dict(config.descriptors), "eval_descriptors": as_dict(config.eval_descriptors)}
    with stage_run("eval_descriptors", config.tracking, config.profile_name, params) as run:
        run.log_metrics(
            evaluate_descriptors(
                config.eval_descriptors,
                config.descriptors,
                paths.descriptors_model,
                paths.single_scenes_dir,
                paths.descriptors_dir,
            )
        )
        for name in ("eval.json", "eval_cdf.png", "descriptor_images.png"):
            run.log_artifact(paths.descriptors_dir / name)


def fuse_template_stage(config: Config, paths: ResultPaths) -> None:
    """The ``fuse_template`` rule: the class template (TSDF of one scene) coloured by descriptor."""
    from shoepose.fusion.fuse_template import fuse_template

    params = {"fuse_template": as_dict(config.fuse_template), "descriptors": as_dict(config.descriptors)}
    with stage_run("fuse_template", config.tracking, config.profile_name, params) as run:
        run.log_metrics(
            fuse_template(
                config.fuse_template,
                config.descriptors,
                paths.single_scenes_dir,
                paths.descriptors_model,
                paths.models_dir,
                paths.templates_dir,
            )
        )
        for name in ("template.ply", "descriptors.npy", "template.json", "template.png"):
            run.log_artifact(paths.templates_dir / name)


def estimate_poses_stage(config: Config, paths: ResultPaths, workers: int = 1) -> None:
    """The ``estimate_poses`` rule: one BOP results CSV per mask x descriptor x method combination.

    ``workers``: images registered at once, each in its own process (the rule's ``threads``).
    """
    from shoepose.pose.pipeline import estimate_poses

    params = {
        "estimate_poses": as_dict(config.estimate_poses),
        "registration": as_dict(config.registration),
        "maskrcnn": as_dict(config.maskrcnn),
        "detection": as_dict(config.detection),
        "slic": as_dict(config.slic),
        "descriptors": as_dict(config.descriptors),
        "workers": workers,
    }
    with stage_run("estimate_poses", config.tracking, config.profile_name, params) as run:
        run.log_metrics(
            estimate_poses(
                config.estimate_poses,
                config.registration,
                config.maskrcnn,
                config.detection,
                config.slic,
                config.descriptors,
                paths.clutter_scenes_dir,
                paths.single_scenes_dir,
                paths.maskrcnn_model,
                paths.slic_search,
                paths.descriptors_model,
                paths.templates_dir,
                paths.poses_dir,
                workers,
            )
        )
        run.log_artifact(paths.poses_dir / "summary.json")


def evaluate_poses_stage(config: Config, paths: ResultPaths) -> None:
    """The ``evaluate_poses`` rule: the ablation tables, Table III, error curves and overlays."""
    from shoepose.evaluation.evaluate_poses import evaluate_poses

    params = {
        "evaluate_poses": as_dict(config.evaluate_poses),
        "estimate_poses": as_dict(config.estimate_poses),
        "registration": as_dict(config.registration),
    }
    with stage_run("evaluate_poses", config.tracking, config.profile_name, params) as run:
        run.log_metrics(
            evaluate_poses(
                config.evaluate_poses,
                config.estimate_poses,
                config.registration,
                config.descriptors,
                paths.poses_dir,
                paths.clutter_scenes_dir,
                paths.models_dir,
                paths.models_info,
                paths.single_scenes_dir,
                paths.descriptors_model,
                paths.templates_dir,
                paths.pose_eval_dir,
                config.objects.class_plural,
            )
        )
        for name in ("pose_metrics.json", "tables.md", "error_curves.png", "overlays.png"):
            run.log_artifact(paths.pose_eval_dir / name)


def report_stage(config: Config, paths: ResultPaths) -> None:
    """The ``report`` rule: one self-contained HTML page of every stage's results."""
    from shoepose.report import build_report

    with stage_run("report", config.tracking, config.profile_name, {"results_dir": str(paths.results_dir)}) as run:
        run.log_metrics(build_report(paths.results_dir, paths.report_html, config.objects.class_plural))
        run.log_artifact(paths.report_html)
