"""Snakemake adapter of rule ``evaluate_poses``: calls :func:`shoepose.stages.evaluate_poses_stage`."""

from pathlib import Path

from shoepose.config import DescriptorsConfig, EstimatePosesConfig, EvaluatePosesConfig, RegistrationConfig, section
from shoepose.stages import evaluate_poses_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    inputs = {name: Path(smk.input[name]) for name in ("clutter", "models", "models_info", "single", "descriptor_model")}
    inputs["poses"] = Path(smk.input.poses).parent
    inputs["template"] = Path(smk.input.template).parent
    evaluate_poses_stage(
        ctx,
        section(EvaluatePosesConfig, smk.params.evaluate_poses, "evaluate_poses"),
        section(EstimatePosesConfig, smk.params.estimate_poses, "estimate_poses"),
        section(RegistrationConfig, smk.params.registration, "registration"),
        section(DescriptorsConfig, smk.params.descriptors, "descriptors"),
        inputs,
        Path(smk.output.metrics).parent,
    )
