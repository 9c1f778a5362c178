"""Snakemake adapter of rule ``eval_descriptors``: calls :func:`shoepose.stages.eval_descriptors_stage`."""

from shoepose.stages import eval_descriptors_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    eval_descriptors_stage(config, paths)
