"""Snakemake adapter of rule ``optimize_slic``: calls :func:`shoepose.stages.optimize_slic_stage`."""

from pathlib import Path

from shoepose.config import SlicConfig, section
from shoepose.stages import optimize_slic_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    optimize_slic_stage(ctx, section(SlicConfig, smk.params.slic, "slic"), Path(smk.input.crops), Path(smk.output.search).parent)
