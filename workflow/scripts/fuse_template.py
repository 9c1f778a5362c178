"""Snakemake adapter of rule ``fuse_template``: calls :func:`shoepose.stages.fuse_template_stage`."""

from shoepose.stages import fuse_template_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    fuse_template_stage(config, paths)
