"""Where each stage writes, under ``results/<profile>/`` (docs/architecture.md's table, in one place).

The Snakefile's rules and the CLI both take their paths from here.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ResultPaths:
    """The output paths of every stage of one profile's results folder."""

    results_dir: Path

    @property
    def config_yaml(self) -> Path:
        return self.results_dir / "config.yaml"

    @property
    def logs_dir(self) -> Path:
        return self.results_dir / "logs"

    def stage_benchmark(self, rule: str) -> Path:
        """Snakemake's ``benchmark:`` record of one rule's run (wall time, memory): ``benchmarks/<rule>.tsv``."""
        return self.results_dir / "benchmarks" / f"{rule}.tsv"

    @property
    def report_html(self) -> Path:
        """The self-contained report of the whole run (:mod:`shoepose.report`)."""
        return self.results_dir / "report.html"

    @property
    def models_dir(self) -> Path:
        return self.results_dir / "objects" / "models"

    @property
    def models_info(self) -> Path:
        return self.results_dir / "objects" / "models_info.json"

    @property
    def models_sheet(self) -> Path:
        return self.results_dir / "objects" / "models_sheet.png"

    @property
    def single_scenes_dir(self) -> Path:
        return self.results_dir / "scenes" / "single"

    @property
    def clutter_scenes_dir(self) -> Path:
        return self.results_dir / "scenes" / "clutter"

    @property
    def clutter_train_scenes_dir(self) -> Path:
        return self.results_dir / "scenes" / "clutter_train"

    @property
    def single_sheet(self) -> Path:
        return self.results_dir / "scenes" / "single_contact_sheet.png"

    @property
    def clutter_sheet(self) -> Path:
        return self.results_dir / "scenes" / "clutter_contact_sheet.png"

    @property
    def coco_dir(self) -> Path:
        return self.results_dir / "coco"

    @property
    def maskrcnn_dir(self) -> Path:
        return self.results_dir / "maskrcnn"

    @property
    def maskrcnn_model(self) -> Path:
        return self.maskrcnn_dir / "model.pt"

    @property
    def maskrcnn_train_state_dir(self) -> Path:
        """Checkpoints of an unfinished training run (kept when the job dies, so a rerun resumes)."""
        return self.maskrcnn_dir / "train_state"

    @property
    def maskrcnn_loss_curve(self) -> Path:
        return self.maskrcnn_dir / "loss_curve.png"

    def maskrcnn_eval(self, split: str) -> Path:
        """``coco_eval_val.json`` or ``coco_eval_clutter.json``."""
        return self.maskrcnn_dir / f"coco_eval_{split}.json"

    @property
    def maskrcnn_tables(self) -> Path:
        return self.maskrcnn_dir / "tables.md"

    @property
    def maskrcnn_overlays(self) -> Path:
        return self.maskrcnn_dir / "overlays.png"

    @property
    def slic_dir(self) -> Path:
        return self.results_dir / "slic"

    @property
    def slic_crops(self) -> Path:
        return self.slic_dir / "crops.npz"

    @property
    def slic_search(self) -> Path:
        return self.slic_dir / "search.json"

    @property
    def descriptors_dir(self) -> Path:
        return self.results_dir / "descriptors"

    @property
    def descriptors_model(self) -> Path:
        return self.descriptors_dir / "model.pt"

    @property
    def descriptors_train_state_dir(self) -> Path:
        """Checkpoints of an unfinished descriptor training run (a rerun resumes from them)."""
        return self.descriptors_dir / "train_state"

    @property
    def descriptors_loss_curve(self) -> Path:
        return self.descriptors_dir / "loss_curve.png"

    @property
    def descriptors_eval(self) -> Path:
        return self.descriptors_dir / "eval.json"

    @property
    def templates_dir(self) -> Path:
        return self.results_dir / "templates"

    @property
    def poses_dir(self) -> Path:
        """BOP results CSVs, one per combination (``<method>-<masks>-<descriptors>.csv``), and summary.json."""
        return self.results_dir / "poses"

    @property
    def pose_eval_dir(self) -> Path:
        return self.results_dir / "eval"
