"""Snakemake adapter of rule ``composite_coco``: calls :func:`shoepose.stages.composite_coco_stage`."""

from pathlib import Path

from shoepose.config import CompositeCocoConfig, section
from shoepose.stages import composite_coco_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    composite_coco_stage(
        ctx,
        section(CompositeCocoConfig, smk.params.composite_coco, "composite_coco"),
        Path(smk.input.scenes),
        Path(smk.input.clutter_train),
        Path(smk.output.coco),
    )
