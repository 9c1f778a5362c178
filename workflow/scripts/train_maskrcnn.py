"""Snakemake adapter of rule ``train_maskrcnn``: calls :func:`shoepose.stages.train_maskrcnn_stage`."""

from shoepose.stages import train_maskrcnn_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    train_maskrcnn_stage(config, paths)
