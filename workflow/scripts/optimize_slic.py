"""Snakemake adapter of rule ``optimize_slic``: calls :func:`shoepose.stages.optimize_slic_stage`."""

from shoepose.stages import optimize_slic_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    optimize_slic_stage(config, paths)
