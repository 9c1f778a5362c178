"""Snakemake adapter of rule ``train_descriptors``: calls :func:`shoepose.stages.train_descriptors_stage`."""

from pathlib import Path

from shoepose.config import DescriptorsConfig, section
from shoepose.stages import train_descriptors_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    train_descriptors_stage(
        ctx,
        section(DescriptorsConfig, smk.params.descriptors, "descriptors"),
        Path(smk.input.scenes),
        Path(smk.params.train_state),
        Path(smk.output.model),
        Path(smk.output.curve),
    )
