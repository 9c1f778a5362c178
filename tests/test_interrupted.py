"""Robustness of the DAG: a training rule killed with SIGKILL mid-run resumes and completes."""

import os
import shutil
import signal
import subprocess
import time

import torch
from ci_pipeline import REPO, SNAKEMAKE, clean_env, snakemake

from shoepose.descriptors.network import load_descriptor_net

ITERATIONS = 40  # the kill comes at checkpoint 10, far from the end
OVERRIDES = f"profile=ci,descriptors.iterations={ITERATIONS},descriptors.checkpoint_every=5"


def _checkpoint_iteration(train_state):
    for path in train_state.glob("*/checkpoint.pt"):
        try:
            return int(torch.load(path, map_location="cpu", weights_only=True)["iteration"])
        except (RuntimeError, EOFError, KeyError, OSError):  # being replaced right now
            return 0
    return 0


def test_killed_training_rule_resumes_and_completes(pipeline, tmp_path):
    results = tmp_path / "results" / "ci"
    for upstream in ("objects", "scenes"):  # the ci pipeline's, with their times: Snakemake finds them up to date
        shutil.copytree(pipeline / "results" / "ci" / upstream, results / upstream)
    model = results / "descriptors" / "model.pt"
    target = str(model.relative_to(tmp_path))  # Snakemake targets are relative to its working directory
    command = [
        str(SNAKEMAKE),
        "-s",
        str(REPO / "Snakefile"),
        "-d",
        str(tmp_path),
        "--cores",
        "2",
        target,
        "--config",
        f"overrides=[{OVERRIDES}]",
    ]
    with open(tmp_path / "first_run.log", "w") as log:
        job = subprocess.Popen(command, stdout=log, stderr=subprocess.STDOUT, env=clean_env(), start_new_session=True)
        try:
            deadline = time.monotonic() + 600
            while _checkpoint_iteration(results / "descriptors" / "train_state") < 10:
                assert job.poll() is None, (tmp_path / "first_run.log").read_text()[-3000:]
                assert time.monotonic() < deadline, "no checkpoint within 10 minutes"
                time.sleep(0.2)
        finally:
            os.killpg(job.pid, signal.SIGKILL)  # snakemake and the training job with it, whatever happened
            job.wait()
    killed_at = _checkpoint_iteration(results / "descriptors" / "train_state")
    assert 10 <= killed_at < ITERATIONS
    assert not model.exists()  # written only when training completes

    assert snakemake(tmp_path, "--unlock", overrides=OVERRIDES).returncode == 0  # the killed run's lock
    plan = snakemake(tmp_path, "-n", target, overrides=OVERRIDES)
    assert "train_descriptors" in plan.stdout  # the incomplete job is redone, never taken for finished
    rerun = snakemake(tmp_path, target, overrides=OVERRIDES)
    assert rerun.returncode == 0, rerun.stderr[-3000:]
    assert "resuming at iteration" in (results / "logs" / "train_descriptors.log").read_text()
    net = load_descriptor_net(model)
    assert sum(p.numel() for p in net.parameters()) > 0
    assert snakemake(tmp_path, "-n", target, overrides=OVERRIDES).stdout.count("rule train_descriptors") == 0
