"""MLflow tracking: one MLflow run per stage execution.

Every run is in the experiment of ``tracking.experiment`` (``shoepose``) and tagged with the stage,
the profile and the pipeline run id (``SHOEPOSE_PIPELINE_RUN_ID``, which the Snakefile sets once per
``snakemake`` invocation so that all stages of one pipeline run share it; a stage run from the CLI
alone gets a fresh one). The store is ``tracking.uri`` (default ``sqlite:///results/mlflow.db``)
unless ``MLFLOW_TRACKING_URI`` is set.

SQLite allows one writer at a time and MLflow's store gives up with "database is locked" when two
processes write at once (``snakemake --cores 2``), and two processes that both find a new database
race to create its tables. For a SQLite store every call to the store therefore holds an exclusive
``fcntl`` lock on ``<database>.lock``; calls are short, so stages never wait long on each other.
"""

from __future__ import annotations

import contextlib
import fcntl
import logging
import os
import uuid
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from shoepose.config import TrackingConfig

log = logging.getLogger(__name__)

PIPELINE_RUN_ID_ENV = "SHOEPOSE_PIPELINE_RUN_ID"
_MAX_PARAMS_PER_BATCH = 100
_MAX_PARAM_LENGTH = 6000


def tracking_uri(cfg: TrackingConfig) -> str:
    """The store in force: ``MLFLOW_TRACKING_URI`` when set, else ``cfg.uri``."""
    return os.environ.get("MLFLOW_TRACKING_URI") or cfg.uri


def pipeline_run_id() -> str:
    """The id shared by all stages of one pipeline run (set in the environment once, then reused)."""
    if not os.environ.get(PIPELINE_RUN_ID_ENV):
        os.environ[PIPELINE_RUN_ID_ENV] = uuid.uuid4().hex[:12]
    return os.environ[PIPELINE_RUN_ID_ENV]


def _sqlite_path(uri: str) -> Path | None:
    prefix = "sqlite:///"
    if not uri.startswith(prefix):
        return None
    return Path(uri[len(prefix) :].split("?", 1)[0])


def flatten(params: Mapping[str, Any], prefix: str = "") -> dict[str, str]:
    """Nested settings as MLflow params: ``{"a": {"b": 1}}`` -> ``{"a.b": "1"}``."""
    flat: dict[str, str] = {}
    for key, value in params.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            flat.update(flatten(value, name + "."))
        else:
            flat[name] = str(value)[:_MAX_PARAM_LENGTH]
    return flat


class StageRun:
    """One open MLflow run; every method is safe to call from concurrent processes."""

    def __init__(self, uri: str, experiment: str, stage: str, tags: Mapping[str, str]) -> None:
        from mlflow.tracking import MlflowClient

        db_path = _sqlite_path(uri)
        self._lock_path = None
        if db_path is not None:
            db_path.parent.mkdir(parents=True, exist_ok=True)
            self._lock_path = db_path.with_name(db_path.name + ".lock")
        with self._locked():
            self._client = MlflowClient(tracking_uri=uri)
            found = self._client.get_experiment_by_name(experiment)
            if found is None:
                artifacts = (db_path.parent / "mlartifacts").resolve().as_uri() if db_path else None
                experiment_id = self._client.create_experiment(experiment, artifact_location=artifacts)
            else:
                experiment_id = found.experiment_id
            self.run_id = self._client.create_run(experiment_id, tags=dict(tags), run_name=stage).info.run_id
        log.info("MLflow run %s (stage %s) in %s", self.run_id, stage, uri)

    @contextlib.contextmanager
    def _locked(self) -> Iterator[None]:
        if self._lock_path is None:
            yield
            return
        with open(self._lock_path, "a") as handle:
            fcntl.flock(handle, fcntl.LOCK_EX)
            try:
                yield
            finally:
                fcntl.flock(handle, fcntl.LOCK_UN)

    def log_params(self, params: Mapping[str, Any]) -> None:
        """Log nested settings as flat params (``render.camera.width``)."""
        from mlflow.entities import Param

        items = [Param(k, v) for k, v in flatten(params).items()]
        for start in range(0, len(items), _MAX_PARAMS_PER_BATCH):
            with self._locked():
                self._client.log_batch(self.run_id, params=items[start : start + _MAX_PARAMS_PER_BATCH])

    def log_metrics(self, metrics: Mapping[str, float], step: int | None = None) -> None:
        """Log figures of merit (at ``step``, for curves)."""
        import time

        from mlflow.entities import Metric

        now = int(time.time() * 1000)
        items = [Metric(k, float(v), now, step or 0) for k, v in metrics.items()]
        with self._locked():
            self._client.log_batch(self.run_id, metrics=items)

    def metric_history(self, key: str) -> list[tuple[int, float]]:
        """Every (step, value) logged for ``key`` in this run, by step."""
        with self._locked():
            history = self._client.get_metric_history(self.run_id, key)
        return sorted((m.step, m.value) for m in history)

    def log_artifact(self, path: str | Path, artifact_path: str | None = None) -> None:
        """Copy a file (a plot, a table) into the run's artifacts."""
        with self._locked():
            self._client.log_artifact(self.run_id, str(path), artifact_path)

    def set_tags(self, tags: Mapping[str, str]) -> None:
        with self._locked():
            for key, value in tags.items():
                self._client.set_tag(self.run_id, key, str(value))

    def end(self, status: str) -> None:
        with self._locked():
            self._client.set_terminated(self.run_id, status=status)


@contextlib.contextmanager
def stage_run(stage: str, cfg: TrackingConfig, profile: str, params: Mapping[str, Any]) -> Iterator[StageRun]:
    """Open an MLflow run for one execution of ``stage``, logging ``params``; FAILED on an exception."""
    tags = {"shoepose.stage": stage, "shoepose.profile": profile, "shoepose.pipeline_run_id": pipeline_run_id()}
    run = StageRun(tracking_uri(cfg), cfg.experiment, stage, tags)
    run.log_params(params)
    try:
        yield run
    except BaseException:
        run.end("FAILED")
        raise
    run.end("FINISHED")
