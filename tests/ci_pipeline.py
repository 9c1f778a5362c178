"""Running the real Snakemake DAG and the ``shoepose`` CLI from tests (the fixture is in conftest.py)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
REALDATA = REPO.parent / "shared" / "realdata"
SNAKEMAKE = Path(sys.executable).with_name("snakemake")
SHOEPOSE = Path(sys.executable).with_name("shoepose")
RULES = {
    "objects",
    "render_single",
    "render_clutter",
    "render_clutter_train",
    "composite_coco",
    "train_maskrcnn",
    "eval_maskrcnn",
    "slic_crops",
    "optimize_slic",
    "train_descriptors",
    "eval_descriptors",
    "fuse_template",
    "estimate_poses",
    "evaluate_poses",
    "report",
}


def clean_env() -> dict[str, str]:
    """The environment without the test run's MLflow store and pipeline run id, the venv first on PATH."""
    env = {k: v for k, v in os.environ.items() if k not in ("MLFLOW_TRACKING_URI", "SHOEPOSE_PIPELINE_RUN_ID")}
    env["PATH"] = f"{Path(sys.executable).parent}:{env.get('PATH', '')}"
    return env


def snakemake(
    workdir: Path, *args: str, overrides: str = "profile=ci", timeout: int = 900
) -> subprocess.CompletedProcess:
    """``snakemake --cores 2`` on the repository's Snakefile in ``workdir`` with Hydra ``overrides``."""
    command = [
        str(SNAKEMAKE),
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(workdir),
        "--cores",
        "2",
        *args,
        "--config",
        f"overrides=[{overrides}]",
    ]  # last: --config takes every word after it
    return subprocess.run(command, capture_output=True, text=True, env=clean_env(), timeout=timeout)


def shoepose(*args: str, env: dict[str, str] | None = None, timeout: int = 300) -> subprocess.CompletedProcess:
    """The ``shoepose`` CLI in a subprocess."""
    return subprocess.run(
        [str(SHOEPOSE), *args], capture_output=True, text=True, env=env or clean_env(), timeout=timeout
    )


def planned_rules(result: subprocess.CompletedProcess) -> set[str]:
    """The rules a ``snakemake -n`` run would execute."""
    return set(re.findall(r"^(?:local)?rule (\w+):", result.stdout + result.stderr, flags=re.M)) - {"all"}
