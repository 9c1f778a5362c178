"""Snakemake adapter of rule ``fuse_template``: calls :func:`shoepose.stages.fuse_template_stage`."""

from pathlib import Path

from shoepose.config import DescriptorsConfig, FuseTemplateConfig, section
from shoepose.stages import fuse_template_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    fuse_template_stage(
        ctx,
        section(FuseTemplateConfig, smk.params.fuse_template, "fuse_template"),
        section(DescriptorsConfig, smk.params.descriptors, "descriptors"),
        Path(smk.input.scenes),
        Path(smk.input.model),
        Path(smk.input.models),
        Path(smk.output.points).parent,
    )
