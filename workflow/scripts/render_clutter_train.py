"""Snakemake adapter of rule ``render_clutter_train``: calls :func:`shoepose.stages.render_clutter_train_stage`."""

from shoepose.stages import render_clutter_train_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    render_clutter_train_stage(config, paths)
