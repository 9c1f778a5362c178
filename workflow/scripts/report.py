"""Snakemake adapter of rule ``report``: calls :func:`shoepose.stages.report_stage`."""

from pathlib import Path

from shoepose.paths import ResultPaths
from shoepose.stages import report_stage
from shoepose.workflow import snakemake_stage

smk = snakemake  # noqa: F821 (injected by Snakemake)
with snakemake_stage(smk) as ctx:
    out_path = Path(smk.output.report)
    report_stage(ctx, ResultPaths(out_path.parent).results_dir, out_path)
