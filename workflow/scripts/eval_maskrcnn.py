"""Snakemake adapter of rule ``eval_maskrcnn``: calls :func:`shoepose.stages.eval_maskrcnn_stage`."""

from shoepose.stages import eval_maskrcnn_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    eval_maskrcnn_stage(config, paths)
