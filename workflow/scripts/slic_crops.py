"""Snakemake adapter of rule ``slic_crops``: calls :func:`shoepose.stages.slic_crops_stage`."""

from pathlib import Path

from shoepose.config import DetectionConfig, MaskRCNNConfig, section
from shoepose.stages import slic_crops_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    slic_crops_stage(
        ctx,
        section(MaskRCNNConfig, smk.params.maskrcnn, "maskrcnn"),
        section(DetectionConfig, smk.params.detection, "detection"),
        int(smk.params.crop_size),
        int(smk.params.max_images),
        Path(smk.input.model),
        Path(smk.input.coco),
        Path(smk.output.crops),
    )
