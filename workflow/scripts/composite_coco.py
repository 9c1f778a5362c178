"""Snakemake adapter of rule ``composite_coco``: calls :func:`shoepose.stages.composite_coco_stage`."""

from shoepose.stages import composite_coco_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    composite_coco_stage(config, paths)
