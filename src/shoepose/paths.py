"""Where each stage writes, under ``results/<profile>/`` (DESIGN.md's table, in one place).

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
    def single_sheet(self) -> Path:
        return self.results_dir / "scenes" / "single_contact_sheet.png"

    @property
    def clutter_sheet(self) -> Path:
        return self.results_dir / "scenes" / "clutter_contact_sheet.png"
