"""Snakemake adapter of rule ``render_clutter``: calls :func:`shoepose.stages.render_clutter_stage`."""

from pathlib import Path

from shoepose.config import RenderClutterConfig, RenderConfig, section
from shoepose.stages import render_clutter_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    render_clutter_stage(
        ctx,
        section(RenderConfig, smk.params.render, "render"),
        section(RenderClutterConfig, smk.params.render_clutter, "render_clutter"),
        Path(smk.input.models),
        Path(smk.output.scenes),
        Path(smk.output.sheet),
    )
