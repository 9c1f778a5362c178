"""Snakemake adapter of rule ``eval_maskrcnn``: calls :func:`shoepose.stages.eval_maskrcnn_stage`."""

from pathlib import Path

from shoepose.config import DetectionConfig, EvalMaskRCNNConfig, MaskRCNNConfig, section
from shoepose.stages import eval_maskrcnn_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    eval_maskrcnn_stage(
        ctx,
        section(MaskRCNNConfig, smk.params.maskrcnn, "maskrcnn"),
        section(DetectionConfig, smk.params.detection, "detection"),
        section(EvalMaskRCNNConfig, smk.params.eval_maskrcnn, "eval_maskrcnn"),
        Path(smk.input.model),
        Path(smk.input.coco),
        Path(smk.input.clutter),
        Path(smk.output.val).parent,
    )
