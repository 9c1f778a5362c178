"""Snakemake adapter of rule ``train_maskrcnn``: calls :func:`shoepose.stages.train_maskrcnn_stage`."""

from pathlib import Path

from shoepose.config import MaskRCNNConfig, section
from shoepose.stages import train_maskrcnn_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    train_maskrcnn_stage(
        ctx,
        section(MaskRCNNConfig, smk.params.maskrcnn, "maskrcnn"),
        Path(smk.input.coco),
        Path(smk.params.train_state),
        Path(smk.output.model),
        Path(smk.output.curve),
    )
