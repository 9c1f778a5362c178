"""Snakemake adapter of rule ``render_clutter_train``: calls :func:`shoepose.stages.render_clutter_train_stage`."""

from pathlib import Path

from shoepose.config import RenderClutterConfig, RenderConfig, section
from shoepose.stages import render_clutter_train_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    render_clutter_train_stage(
        ctx,
        section(RenderConfig, smk.params.render, "render"),
        section(RenderClutterConfig, smk.params.render_clutter_train, "render_clutter_train"),
        float(smk.params.val_scene_fraction),
        Path(smk.input.models),
        Path(smk.input.single_scenes),
        Path(smk.output.scenes),
    )
