"""A training loop under ``torchrun --nproc_per_node 2`` on the CPU (gloo): both ranks train, only
rank 0 writes files and logs."""

import json
import os
import subprocess
import sys
from pathlib import Path

from shoepose.config import compose
from shoepose.descriptors.network import load_descriptor_net
from shoepose.imagenet_backbone import VARIANTS
from shoepose.io.torch_files import load_torch_file
from shoepose.synth.objects import make_objects
from shoepose.synth.scenes import render_single_scenes

TORCHRUN = Path(sys.executable).with_name("torchrun")
OVERRIDES = [
    "profile=ci",
    "render.sensor.enabled=false",
    "descriptors.batch_size=2",
    "descriptors.iterations=3",
    "descriptors.checkpoint_every=1",
]

# Each rank records its own log calls, so the test can see which ranks logged.
WORKER = """
import json, os, sys
from pathlib import Path
import torch
from shoepose.config import compose
from shoepose.descriptors.training import train_descriptors

class Recorder:
    def __init__(self, path):
        self.path = path
    def log_metrics(self, metrics, step=None):
        with open(self.path, "a") as f:
            f.write(json.dumps({"step": step, **metrics}) + "\\n")
    def log_params(self, params):
        self.path.with_suffix(".params.json").write_text(json.dumps(params))

torch.set_num_threads(1)
scenes, out, overrides = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3:]
rank = int(os.environ["RANK"])
metrics = train_descriptors(compose(overrides).descriptors, scenes, out, run=Recorder(out.parent / f"log_rank{rank}.jsonl"))
(out.parent / f"metrics_rank{rank}.json").write_text(json.dumps(metrics))
"""


def test_descriptor_training_under_torchrun_on_two_cpu_processes(tmp_path):
    cfg = compose(OVERRIDES)
    make_objects(cfg.objects, tmp_path / "models", tmp_path / "models_info.json")
    render_single_scenes(cfg.render, cfg.render_single, tmp_path / "models", tmp_path / "single")
    script = tmp_path / "worker.py"
    script.write_text(WORKER)
    env = {k: v for k, v in os.environ.items() if k not in ("WORLD_SIZE", "RANK", "LOCAL_RANK")} | {
        "OMP_NUM_THREADS": "1"
    }
    result = subprocess.run(
        [
            str(TORCHRUN),
            "--nproc_per_node",
            "2",
            "--master_port",
            "29517",
            str(script),
            str(tmp_path / "single"),
            str(tmp_path / "train"),
            *OVERRIDES,
        ],
        capture_output=True,
        text=True,
        env=env,
        timeout=600,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    for rank in (0, 1):  # both ranks trained all three iterations
        assert json.loads((tmp_path / f"metrics_rank{rank}.json").read_text())["iterations"] == 3
    assert (tmp_path / "log_rank0.jsonl").is_file() and not (tmp_path / "log_rank1.jsonl").exists()
    steps = [json.loads(line)["step"] for line in (tmp_path / "log_rank0.jsonl").read_text().splitlines()]
    assert steps == [1, 2, 3]
    params = json.loads((tmp_path / "log_rank0.params.json").read_text())
    assert params["imagenet_weights"]["sha256"] == VARIANTS[cfg.descriptors.backbone].sha256
    assert load_torch_file(tmp_path / "train" / "checkpoint.pt")["iteration"] == 3
    load_descriptor_net(tmp_path / "train" / "model.pt", expected_cfg=cfg.descriptors)
    assert sorted(p.name for p in (tmp_path / "train").iterdir()) == ["checkpoint.pt", "model.pt"]
