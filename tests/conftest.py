"""The ci profile's whole DAG, run once per pytest run and shared by the tests that read its outputs."""

import shutil
from pathlib import Path

import mlflow
import pytest
from ci_pipeline import snakemake
from mesh_files import box_overrides, write_box_class


def run_ci_dag(workdir: Path, overrides: str) -> Path:
    """``workdir``, once ``snakemake`` has run the DAG with ``overrides`` in it to the end."""
    # the trainings take every core (threads: workflow.cores); the ci profile's few iterations are mostly
    # start-up, so one core each lets the other stages run beside them
    result = snakemake(workdir, "--set-threads", "train_descriptors=1", "train_maskrcnn=1", overrides=overrides)
    assert result.returncode == 0, result.stderr[-4000:]
    return workdir


@pytest.fixture(scope="session")
def pipeline(tmp_path_factory) -> Path:
    """A working directory in which ``snakemake`` ran the ci profile to the end (``results/ci/``)."""
    return run_ci_dag(tmp_path_factory.mktemp("pipeline"), "profile=ci")


@pytest.fixture(scope="session")
def box_pipeline(tmp_path_factory) -> tuple[Path, Path]:
    """(workdir, mesh_dir): the ci DAG run to the end on the class of boxes of
    :func:`mesh_files.write_box_class` (the ``slow`` tests)."""
    root = tmp_path_factory.mktemp("boxes")
    write_box_class(root / "meshes")
    (root / "work").mkdir()
    return run_ci_dag(root / "work", box_overrides(root / "meshes")), root / "meshes"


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
