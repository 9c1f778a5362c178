"""The ci profile's whole DAG, run once per test session and shared by the tests that read its outputs."""

from pathlib import Path

import pytest
from ci_pipeline import snakemake


@pytest.fixture(scope="session")
def pipeline(tmp_path_factory) -> Path:
    """A working directory in which ``snakemake`` ran the ci profile to the end (``results/ci/``)."""
    workdir = tmp_path_factory.mktemp("pipeline")
    result = snakemake(workdir)
    assert result.returncode == 0, result.stderr[-4000:]
    return workdir
