"""Snakemake adapter of rule ``objects``: calls :func:`shoepose.stages.objects_stage`."""

from pathlib import Path

from shoepose.config import ObjectsConfig, section
from shoepose.stages import objects_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    objects_stage(
        ctx,
        section(ObjectsConfig, smk.params.objects, "objects"),
        Path(smk.output.models),
        Path(smk.output.info),
        Path(smk.output.sheet),
    )
