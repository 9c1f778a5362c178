"""Snakemake adapter of rule ``report``: calls :func:`shoepose.stages.report_stage`."""

from shoepose.stages import report_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    report_stage(config, paths)
