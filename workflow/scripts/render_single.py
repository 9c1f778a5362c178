"""Snakemake adapter of rule ``render_single``: calls :func:`shoepose.stages.render_single_stage`."""

from pathlib import Path

from shoepose.config import RenderConfig, RenderSingleConfig, section
from shoepose.stages import render_single_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    render_single_stage(
        ctx,
        section(RenderConfig, smk.params.render, "render"),
        section(RenderSingleConfig, smk.params.render_single, "render_single"),
        Path(smk.input.models),
        Path(smk.output.scenes),
        Path(smk.output.sheet),
    )
