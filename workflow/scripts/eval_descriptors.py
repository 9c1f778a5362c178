"""Snakemake adapter of rule ``eval_descriptors``: calls :func:`shoepose.stages.eval_descriptors_stage`."""

from pathlib import Path

from shoepose.config import DescriptorsConfig, EvalDescriptorsConfig, section
from shoepose.stages import eval_descriptors_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    eval_descriptors_stage(
        ctx,
        section(DescriptorsConfig, smk.params.descriptors, "descriptors"),
        section(EvalDescriptorsConfig, smk.params.eval_descriptors, "eval_descriptors"),
        Path(smk.input.model),
        Path(smk.input.scenes),
        Path(smk.output.summary).parent,
    )
