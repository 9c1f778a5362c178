"""Snakemake adapter of rule ``estimate_poses``: calls :func:`shoepose.stages.estimate_poses_stage`."""

from pathlib import Path

from shoepose.config import (
    DescriptorsConfig,
    DetectionConfig,
    EstimatePosesConfig,
    MaskRCNNConfig,
    RegistrationConfig,
    SlicConfig,
    section,
)
from shoepose.stages import estimate_poses_stage
from shoepose.workflow import snakemake_stage

# The guard keeps estimate_poses' worker processes (started with spawn, which imports this file
# again as __mp_main__) from running the stage themselves.
if __name__ == "__main__":
    smk = snakemake  # noqa: F821 (injected by Snakemake)
    with snakemake_stage(smk) as ctx:
        inputs = {name: Path(smk.input[name]) for name in ("clutter", "single", "maskrcnn_model", "slic_search", "descriptor_model")}
        inputs["template"] = Path(smk.input.template).parent
        estimate_poses_stage(
            ctx,
            section(EstimatePosesConfig, smk.params.estimate_poses, "estimate_poses"),
            section(RegistrationConfig, smk.params.registration, "registration"),
            section(MaskRCNNConfig, smk.params.maskrcnn, "maskrcnn"),
            section(DetectionConfig, smk.params.detection, "detection"),
            section(SlicConfig, smk.params.slic, "slic"),
            section(DescriptorsConfig, smk.params.descriptors, "descriptors"),
            inputs,
            Path(smk.output.summary).parent,
            smk.threads,
        )
