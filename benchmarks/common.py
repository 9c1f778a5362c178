"""Shared by the benchmarks: the machine they ran on, where results go, and changed settings."""

from __future__ import annotations

import dataclasses
import json
import os
import platform
from collections.abc import Mapping
from pathlib import Path
from typing import Any, TypeVar

from shoepose.paths import ResultPaths

RESULTS_DIR = Path(__file__).resolve().parent / "results"
# the trained artifacts of `make demo`, which the benchmarks of trained models read
DEMO_RESULTS = ResultPaths(Path(__file__).resolve().parents[1] / "results" / "demo")


def machine() -> dict[str, str | int]:
    """The CPU model, core count and Python of this machine."""
    model = platform.processor() or "unknown"
    cpuinfo = Path("/proc/cpuinfo")
    if cpuinfo.exists():
        for line in cpuinfo.read_text().splitlines():
            if line.startswith("model name"):
                model = line.split(":", 1)[1].strip()
                break
    return {"cpu": model, "cores": os.cpu_count() or 0, "python": platform.python_version(), "gpu": "none used"}


def write_result(name: str, result: dict) -> Path:
    """Write ``result`` with the machine to ``benchmarks/results/<name>.json``."""
    RESULTS_DIR.mkdir(exist_ok=True)
    path = RESULTS_DIR / f"{name}.json"
    path.write_text(json.dumps({"machine": machine(), **result}, indent=2) + "\n")
    return path


Node = TypeVar("Node")


def with_changes(node: Node, changes: Mapping[str, Any]) -> Node:
    """The config dataclass ``node`` with ``changes``: dotted keys below it (``turn_check.turns``) -> values."""
    for key, value in changes.items():
        head, _, rest = key.partition(".")
        node = dataclasses.replace(node, **{head: with_changes(getattr(node, head), {rest: value}) if rest else value})
    return node


def demo_run_missing(benchmark: str) -> bool:
    """True (and says so) when ``make demo`` has not finished, so ``benchmark`` skips and writes nothing."""
    if DEMO_RESULTS.report_html.is_file():
        return False
    print(f"{benchmark}: skipped: {DEMO_RESULTS.results_dir} has no finished demo run (run `make demo` first)")
    return True
