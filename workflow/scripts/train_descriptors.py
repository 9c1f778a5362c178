"""Snakemake adapter of rule ``train_descriptors``: calls :func:`shoepose.stages.train_descriptors_stage`."""

from shoepose.stages import train_descriptors_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    train_descriptors_stage(config, paths)
