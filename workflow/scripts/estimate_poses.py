"""Snakemake adapter of rule ``estimate_poses``: calls :func:`shoepose.stages.estimate_poses_stage`."""

from shoepose.stages import estimate_poses_stage
from shoepose.workflow import snakemake_stage

# The guard keeps estimate_poses' worker processes (started with spawn, which imports this file
# again as __mp_main__) from running the stage themselves.
if __name__ == "__main__":
    smk = snakemake  # noqa: F821 (injected by Snakemake)
    with snakemake_stage(smk) as (config, paths):
        estimate_poses_stage(config, paths, workers=smk.threads)
