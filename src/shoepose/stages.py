"""One function per pipeline stage: the library call wrapped in its MLflow run.

Both entry points call these: the Snakemake scripts (``workflow/scripts/``) with the paths of their
rule, and the ``shoepose`` CLI with the paths of :class:`shoepose.paths.ResultPaths`.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoepose.config import ObjectsConfig, RenderClutterConfig, RenderConfig, RenderSingleConfig, TrackingConfig, as_dict
from shoepose.tracking import stage_run

log = logging.getLogger(__name__)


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
