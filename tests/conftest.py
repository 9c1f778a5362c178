"""The ci profile's whole DAG, run once per pytest run and shared by the tests that read its outputs."""

import shutil
from pathlib import Path

import mlflow
import pytest
from ci_pipeline import snakemake


@pytest.fixture(scope="session")
def pipeline(tmp_path_factory) -> Path:
    """A working directory in which ``snakemake`` ran the ci profile to the end (``results/ci/``)."""
    workdir = tmp_path_factory.mktemp("pipeline")
    # the trainings take every core (threads: workflow.cores); the ci profile's few iterations are mostly
    # start-up, so one core each lets the other stages run beside them
    result = snakemake(workdir, "--set-threads", "train_descriptors=1", "train_maskrcnn=1")
    assert result.returncode == 0, result.stderr[-4000:]
    return workdir


@pytest.fixture(scope="session")
def empty_mlflow_db(tmp_path_factory) -> Path:
    """An MLflow SQLite store with its tables made; creating them takes seconds, copying it none."""
    path = tmp_path_factory.mktemp("mlflow") / "mlflow.db"
    mlflow.tracking.MlflowClient(f"sqlite:///{path}").search_experiments()
    return path


@pytest.fixture
def mlflow_uri(empty_mlflow_db, tmp_path) -> str:
    """The URI of a fresh, empty MLflow store in ``tmp_path`` (a copy of ``empty_mlflow_db``)."""
    path = tmp_path / "mlflow.db"
    shutil.copyfile(empty_mlflow_db, path)
    return f"sqlite:///{path}"
