"""Snakemake adapter of rule ``objects``: calls :func:`shoepose.stages.objects_stage`."""

from shoepose.stages import objects_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    objects_stage(config, paths)
