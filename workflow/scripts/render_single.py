"""Snakemake adapter of rule ``render_single``: calls :func:`shoepose.stages.render_single_stage`."""

from shoepose.stages import render_single_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    render_single_stage(config, paths)
