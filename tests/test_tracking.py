"""MLflow tracking: one run per stage, tags, params, metrics, and concurrent writers."""

import subprocess
import sys
import textwrap

import mlflow

from shoepose.config import compose
from shoepose.tracking import PIPELINE_RUN_ID_ENV, stage_run

WRITER = textwrap.dedent(
    """
    import sys
    from shoepose.config import compose
    from shoepose.tracking import stage_run
    cfg = compose(["profile=ci"])
    with stage_run(sys.argv[1], cfg.tracking, "ci", {"stage": {"value": sys.argv[1]}}) as run:
        for step in range(60):
            run.log_metrics({"loss": 1.0 / (step + 1)}, step=step)
    """
)


def _runs(uri):
    client = mlflow.tracking.MlflowClient(uri)
    experiment = client.get_experiment_by_name("shoepose")
    return client, client.search_runs([experiment.experiment_id])


def test_stage_run_logs_params_metrics_artifacts_and_tags(tmp_path, mlflow_uri, monkeypatch):
    uri = mlflow_uri
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    monkeypatch.setenv(PIPELINE_RUN_ID_ENV, "pipeline42")
    artifact = tmp_path / "table.md"
    artifact.write_text("| a |\n")
    cfg = compose(["profile=ci"])
    with stage_run(
        "objects", cfg.tracking, "ci", {"objects": {"seed": 3, "procedural": {"voxel_size_m": 0.004}}}
    ) as run:
        run.log_metrics({"num_objects": 3})
        run.log_artifact(artifact)
    client, runs = _runs(uri)
    assert len(runs) == 1
    (found,) = runs
    assert found.info.status == "FINISHED"
    assert found.data.params == {"objects.seed": "3", "objects.procedural.voxel_size_m": "0.004"}
    assert found.data.metrics == {"num_objects": 3.0}
    assert found.data.tags["shoepose.pipeline_run_id"] == "pipeline42"
    assert found.data.tags["shoepose.stage"] == "objects"
    assert [a.path for a in client.list_artifacts(found.info.run_id)] == ["table.md"]


def test_failed_stage_is_marked_failed(mlflow_uri, monkeypatch):
    uri = mlflow_uri
    monkeypatch.setenv("MLFLOW_TRACKING_URI", uri)
    cfg = compose(["profile=ci"])
    try:
        with stage_run("objects", cfg.tracking, "ci", {}):
            raise RuntimeError("boom")
    except RuntimeError:
        pass
    _, runs = _runs(uri)
    assert [r.info.status for r in runs] == ["FAILED"]


def test_two_concurrent_stages_lose_nothing(tmp_path):
    uri = f"sqlite:///{tmp_path}/mlflow.db"
    env = {"MLFLOW_TRACKING_URI": uri, "PATH": "/usr/bin:/bin"}
    writers = [
        subprocess.Popen([sys.executable, "-c", WRITER, name], env=env, stderr=subprocess.PIPE, text=True)
        for name in ("stage_a", "stage_b")
    ]
    for writer in writers:
        _, stderr = writer.communicate(timeout=300)
        assert writer.returncode == 0, stderr
        assert "database is locked" not in stderr
    client, runs = _runs(uri)
    assert sorted(r.info.run_name for r in runs) == ["stage_a", "stage_b"]
    for run in runs:
        assert run.info.status == "FINISHED"
        assert len(client.get_metric_history(run.info.run_id, "loss")) == 60
