"""Snakemake adapter of rule ``evaluate_poses``: calls :func:`shoepose.stages.evaluate_poses_stage`."""

from shoepose.stages import evaluate_poses_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as (config, paths):
    evaluate_poses_stage(config, paths)
