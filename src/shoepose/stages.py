"""One function per pipeline stage: the library call wrapped in its MLflow run.

Both entry points call these: the Snakemake scripts (``workflow/scripts/``) with the paths of their
rule, and the ``shoepose`` CLI with the paths of :class:`shoepose.paths.ResultPaths`.
"""

from __future__ import annotations

import hashlib
import json
import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoepose.config import (
    CompositeCocoConfig,
    DescriptorsConfig,
    DetectionConfig,
    EvalDescriptorsConfig,
    EstimatePosesConfig,
    EvalMaskRCNNConfig,
    EvaluatePosesConfig,
    FuseTemplateConfig,
    MaskRCNNConfig,
    ObjectsConfig,
    RegistrationConfig,
    RenderClutterConfig,
    RenderConfig,
    RenderSingleConfig,
    SlicConfig,
    TrackingConfig,
    as_dict,
)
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


@dataclass(frozen=True)
class StageContext:
    """What every stage needs besides its own settings: the profile and the MLflow store."""

    profile: str
    tracking: TrackingConfig


def objects_stage(
    ctx: StageContext, cfg: ObjectsConfig, models_dir: Path, models_info_path: Path, sheet_path: Path
) -> None:
    """The ``objects`` rule: the object class as BOP models, ``models_info.json`` and a picture of them."""
    from shoepose.synth.objects import make_objects
    from shoepose.visualization import models_sheet

    with stage_run("objects", ctx.tracking, ctx.profile, {"objects": as_dict(cfg)}) as run:
        start = time.perf_counter()
        meshes = make_objects(cfg, Path(models_dir), Path(models_info_path))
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
        run.log_artifact(models_info_path)
        models_sheet(meshes, Path(sheet_path))
        run.log_artifact(sheet_path)


def render_single_stage(
    ctx: StageContext,
    render: RenderConfig,
    cfg: RenderSingleConfig,
    models_dir: Path,
    out_dir: Path,
    sheet_path: Path,
) -> None:
    """The ``render_single`` rule: single-shoe scenes in the DON layout."""
    from shoepose.synth.scenes import render_single_scenes
    from shoepose.visualization import single_scenes_sheet

    params = {"render": as_dict(render), "render_single": as_dict(cfg)}
    with stage_run("render_single", ctx.tracking, ctx.profile, params) as run:
        metrics = render_single_scenes(render, cfg, Path(models_dir), Path(out_dir))
        run.log_metrics(metrics)
        single_scenes_sheet(Path(out_dir), Path(sheet_path))
        run.log_artifact(sheet_path)


def render_clutter_stage(
    ctx: StageContext,
    render: RenderConfig,
    cfg: RenderClutterConfig,
    models_dir: Path,
    out_dir: Path,
    sheet_path: Path,
) -> None:
    """The ``render_clutter`` rule: cluttered test scenes in the BOP layout."""
    from shoepose.synth.scenes import render_clutter_scenes
    from shoepose.visualization import clutter_scenes_sheet

    params = {"render": as_dict(render), "render_clutter": as_dict(cfg)}
    with stage_run("render_clutter", ctx.tracking, ctx.profile, params) as run:
        metrics = render_clutter_scenes(render, cfg, Path(models_dir), Path(out_dir))
        run.log_metrics(metrics)
        clutter_scenes_sheet(Path(out_dir), Path(sheet_path))
        run.log_artifact(sheet_path)


def render_clutter_train_stage(
    ctx: StageContext,
    render: RenderConfig,
    cfg: RenderClutterConfig,
    val_scene_fraction: float,
    models_dir: Path,
    single_scenes_dir: Path,
    out_dir: Path,
) -> None:
    """The ``render_clutter_train`` rule: clutter scenes of the composite train split's shoes, for Mask R-CNN."""
    from shoepose.segmentation.composites import train_object_ids
    from shoepose.synth.scenes import render_clutter_scenes

    obj_ids = train_object_ids(Path(single_scenes_dir), val_scene_fraction)
    params = {"render": as_dict(render), "render_clutter_train": as_dict(cfg), "obj_ids": obj_ids}
    with stage_run("render_clutter_train", ctx.tracking, ctx.profile, params) as run:
        run.log_metrics(render_clutter_scenes(render, cfg, Path(models_dir), Path(out_dir), obj_ids))


def composite_coco_stage(
    ctx: StageContext, cfg: CompositeCocoConfig, single_scenes_dir: Path, clutter_train_dir: Path, coco_dir: Path
) -> None:
    """The ``composite_coco`` rule: Algorithm 2 composites of single-shoe images and the rendered
    training clutter, COCO train/val."""
    from shoepose.segmentation.composites import composite_coco

    with stage_run("composite_coco", ctx.tracking, ctx.profile, {"composite_coco": as_dict(cfg)}) as run:
        run.log_metrics(composite_coco(Path(single_scenes_dir), cfg, Path(coco_dir), Path(clutter_train_dir)))


def _publish_training(run, metrics: dict[str, float], losses: list[str], curve_path: Path, trained: Path, model_path: Path) -> None:
    """End of a training stage: the loss curves of this run (from MLflow, so a resumed run shows the
    iterations after the resume) to ``curve_path``, the final metrics, and the finished model moved
    from its training folder to ``model_path``."""
    from shoepose.visualization import curves_figure

    curves_figure({name: run.metric_history(name) for name in losses}, curve_path, "loss")
    run.log_artifact(curve_path)
    run.log_metrics(metrics)
    trained.replace(model_path)


def train_maskrcnn_stage(
    ctx: StageContext, cfg: MaskRCNNConfig, coco_dir: Path, train_state_dir: Path, model_path: Path, curve_path: Path
) -> None:
    """The ``train_maskrcnn`` rule: Mask R-CNN on the train split (composites and rendered clutter).

    Checkpoints go to ``train_state_dir/<hash of the settings and the training data>/``: a run
    killed part-way resumes from its last checkpoint when started again with the same settings and
    data (:func:`folder_fingerprint` of the train split), and different settings or data start
    afresh. The finished model is moved to ``model_path``; the loss curves of this run (from
    MLflow, so a resumed run shows the iterations after the resume) to ``curve_path``.
    """
    from shoepose.segmentation.maskrcnn import MODEL_NAME, RESUME_FREE_KEYS, train_maskrcnn

    train_dir = Path(coco_dir) / "train"
    data = folder_fingerprint(train_dir)
    state_dir = Path(train_state_dir) / settings_hash(as_dict(cfg) | {"data": data}, RESUME_FREE_KEYS)
    with stage_run("train_maskrcnn", ctx.tracking, ctx.profile, {"maskrcnn": as_dict(cfg)}) as run:
        metrics = train_maskrcnn(cfg, train_dir, state_dir, run=run)
        _publish_training(run, metrics, [name for name in metrics if name.startswith("loss")], Path(curve_path),
                          state_dir / MODEL_NAME, Path(model_path))


def eval_maskrcnn_stage(
    ctx: StageContext,
    maskrcnn: MaskRCNNConfig,
    detection: DetectionConfig,
    cfg: EvalMaskRCNNConfig,
    model_path: Path,
    coco_dir: Path,
    clutter_dir: Path,
    out_dir: Path,
) -> None:
    """The ``eval_maskrcnn`` rule: COCO tables on the composite val set and the clutter scenes."""
    from shoepose.segmentation.maskrcnn_eval import evaluate_maskrcnn

    params = {"maskrcnn": as_dict(maskrcnn), "detection": as_dict(detection), "eval_maskrcnn": as_dict(cfg)}
    with stage_run("eval_maskrcnn", ctx.tracking, ctx.profile, params) as run:
        metrics = evaluate_maskrcnn(
            Path(model_path), maskrcnn, detection, cfg, Path(coco_dir) / "val", Path(clutter_dir), Path(out_dir)
        )
        run.log_metrics(metrics)
        for name in ("coco_eval_val.json", "coco_eval_clutter.json", "shoe_free.json", "tables.md", "overlays.png"):
            run.log_artifact(Path(out_dir) / name)


def slic_crops_stage(
    ctx: StageContext,
    maskrcnn: MaskRCNNConfig,
    detection: DetectionConfig,
    crop_size: int,
    max_images: int,
    model_path: Path,
    coco_dir: Path,
    crops_path: Path,
) -> None:
    """The ``slic_crops`` rule: Mask R-CNN on the first ``max_images`` val composites, each detection
    matched to a ground-truth instance as a ``crop_size`` squared crop (``slic.crop_size``,
    ``slic.max_crop_images``; only these two of ``slic`` matter here, so only they rerun it)."""
    from shoepose.segmentation.maskrcnn import load_maskrcnn
    from shoepose.segmentation.slic_crops import build_crops, write_crops

    params = {"maskrcnn": as_dict(maskrcnn), "detection": as_dict(detection),
              "slic": {"crop_size": crop_size, "max_crop_images": max_images}}
    with stage_run("slic_crops", ctx.tracking, ctx.profile, params) as run:
        model, _ = load_maskrcnn(Path(model_path), expected_cfg=maskrcnn)
        crops = build_crops(model, Path(coco_dir) / "val", detection.score_threshold, detection.mask_threshold, crop_size, max_images)
        write_crops(Path(crops_path), crops)
        mean_iou = float(np.mean(crops["iou"])) if len(crops["iou"]) else 0.0
        run.log_metrics({"crops": len(crops["rgb"]), "mean_match_iou": mean_iou})


def optimize_slic_stage(ctx: StageContext, cfg: SlicConfig, crops_path: Path, out_dir: Path) -> None:
    """The ``optimize_slic`` rule: the report's search for SLIC's k on the crop dataset."""
    from shoepose.segmentation.slic_crops import read_crops
    from shoepose.segmentation.slic_search import run_search

    with stage_run("optimize_slic", ctx.tracking, ctx.profile, {"slic": as_dict(cfg)}) as run:
        run.log_metrics(run_search(read_crops(Path(crops_path)), cfg, Path(out_dir)))
        for name in ("search.json", "loss_curve.png", "examples.png"):
            run.log_artifact(Path(out_dir) / name)


def train_descriptors_stage(
    ctx: StageContext, cfg: DescriptorsConfig, single_scenes_dir: Path, train_state_dir: Path, model_path: Path, curve_path: Path
) -> None:
    """The ``train_descriptors`` rule: the Dense Object Net on the single-shoe scenes.

    Resumable like :func:`train_maskrcnn_stage`: checkpoints in
    ``train_state_dir/<hash of the settings and the single-shoe scenes>/``.
    """
    from shoepose.descriptors.training import MODEL_NAME, RESUME_FREE_KEYS, train_descriptors

    data = folder_fingerprint(Path(single_scenes_dir))
    state_dir = Path(train_state_dir) / settings_hash(as_dict(cfg) | {"data": data}, RESUME_FREE_KEYS)
    with stage_run("train_descriptors", ctx.tracking, ctx.profile, {"descriptors": as_dict(cfg)}) as run:
        metrics = train_descriptors(cfg, Path(single_scenes_dir), state_dir, run=run)
        _publish_training(run, metrics, [name for name in metrics if name.endswith("loss")], Path(curve_path),
                          state_dir / MODEL_NAME, Path(model_path))


def eval_descriptors_stage(
    ctx: StageContext, descriptors: DescriptorsConfig, cfg: EvalDescriptorsConfig, model_path: Path,
    single_scenes_dir: Path, out_dir: Path,
) -> None:
    """The ``eval_descriptors`` rule: best-match errors within scenes and across shoes."""
    from shoepose.descriptors.evaluation import evaluate_descriptors

    params = {"descriptors": as_dict(descriptors), "eval_descriptors": as_dict(cfg)}
    with stage_run("eval_descriptors", ctx.tracking, ctx.profile, params) as run:
        run.log_metrics(evaluate_descriptors(cfg, descriptors, Path(model_path), Path(single_scenes_dir), Path(out_dir)))
        for name in ("eval.json", "eval_cdf.png", "descriptor_images.png"):
            run.log_artifact(Path(out_dir) / name)


def fuse_template_stage(
    ctx: StageContext, cfg: FuseTemplateConfig, descriptors: DescriptorsConfig, single_scenes_dir: Path,
    model_path: Path, models_dir: Path, out_dir: Path,
) -> None:
    """The ``fuse_template`` rule: the class template (TSDF of one scene) coloured by descriptor."""
    from shoepose.fusion.fuse_template import fuse_template

    params = {"fuse_template": as_dict(cfg), "descriptors": as_dict(descriptors)}
    with stage_run("fuse_template", ctx.tracking, ctx.profile, params) as run:
        run.log_metrics(fuse_template(cfg, descriptors, Path(single_scenes_dir), Path(model_path), Path(models_dir), Path(out_dir)))
        for name in ("template.ply", "descriptors.npy", "template.json", "template.png"):
            run.log_artifact(Path(out_dir) / name)


def estimate_poses_stage(
    ctx: StageContext,
    cfg: EstimatePosesConfig,
    registration: RegistrationConfig,
    maskrcnn: MaskRCNNConfig,
    detection: DetectionConfig,
    slic: SlicConfig,
    descriptors: DescriptorsConfig,
    inputs: dict[str, Path],
    out_dir: Path,
    workers: int = 1,
) -> None:
    """The ``estimate_poses`` rule: one BOP results CSV per mask x descriptor x method combination.

    ``inputs``: ``clutter``, ``single``, ``maskrcnn_model``, ``slic_search``, ``descriptor_model``, ``template``.
    ``workers``: images registered at once, each in its own process (the rule's ``threads``).
    """
    from shoepose.pose.pipeline import estimate_poses

    params = {"estimate_poses": as_dict(cfg), "registration": as_dict(registration), "maskrcnn": as_dict(maskrcnn),
              "detection": as_dict(detection), "slic": as_dict(slic), "descriptors": as_dict(descriptors),
              "workers": workers}
    with stage_run("estimate_poses", ctx.tracking, ctx.profile, params) as run:
        run.log_metrics(estimate_poses(
            cfg, registration, maskrcnn, detection, slic, descriptors, Path(inputs["clutter"]), Path(inputs["single"]),
            Path(inputs["maskrcnn_model"]), Path(inputs["slic_search"]), Path(inputs["descriptor_model"]),
            Path(inputs["template"]), Path(out_dir), workers,
        ))
        run.log_artifact(Path(out_dir) / "summary.json")


def evaluate_poses_stage(
    ctx: StageContext,
    cfg: EvaluatePosesConfig,
    estimate: EstimatePosesConfig,
    registration: RegistrationConfig,
    descriptors: DescriptorsConfig,
    inputs: dict[str, Path],
    out_dir: Path,
) -> None:
    """The ``evaluate_poses`` rule: the ablation tables, Table III, error curves and overlays.

    ``inputs``: ``poses``, ``clutter``, ``models``, ``models_info``, ``single``, ``descriptor_model``, ``template``.
    """
    from shoepose.evaluation.evaluate_poses import evaluate_poses

    params = {"evaluate_poses": as_dict(cfg), "estimate_poses": as_dict(estimate), "registration": as_dict(registration)}
    with stage_run("evaluate_poses", ctx.tracking, ctx.profile, params) as run:
        run.log_metrics(evaluate_poses(
            cfg, estimate, registration, descriptors, Path(inputs["poses"]), Path(inputs["clutter"]), Path(inputs["models"]),
            Path(inputs["models_info"]), Path(inputs["single"]), Path(inputs["descriptor_model"]), Path(inputs["template"]),
            Path(out_dir),
        ))
        for name in ("pose_metrics.json", "tables.md", "error_curves.png", "overlays.png"):
            run.log_artifact(Path(out_dir) / name)


def report_stage(ctx: StageContext, results_dir: Path, out_path: Path) -> None:
    """The ``report`` rule: one self-contained HTML page of every stage's results."""
    from shoepose.report import build_report

    with stage_run("report", ctx.tracking, ctx.profile, {"results_dir": str(results_dir)}) as run:
        run.log_metrics(build_report(Path(results_dir), Path(out_path)))
        run.log_artifact(Path(out_path))
