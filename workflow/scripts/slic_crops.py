"""Snakemake adapter of rule ``slic_crops``: calls :func:`shoepose.stages.slic_crops_stage`."""

from shoepose.stages import slic_crops_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    slic_crops_stage(config, paths)
