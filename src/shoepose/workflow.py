"""The glue between Snakemake and the library: what every ``workflow/scripts/*.py`` needs.

The Snakefile composes the config from the run's overrides and hands each rule its own settings
as ``params`` (so a changed setting reruns exactly the stages that use it); each script composes
the same config from the same overrides and passes it whole to its stage.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from shoepose.config import Config, compose
from shoepose.paths import ResultPaths
from shoepose.tracking import pipeline_run_id


def configure_logging(log_path: str | None) -> None:
    """Log INFO and above to stderr and, when given, to ``log_path`` (a rule's ``log:``)."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_path:
        handlers.append(logging.FileHandler(log_path, mode="w"))
    logging.basicConfig(
        level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s: %(message)s", handlers=handlers, force=True
    )


@contextlib.contextmanager
def snakemake_stage(smk: Any) -> Iterator[tuple[Config, ResultPaths]]:
    """Set up logging to the rule's log file and give the config composed from the run's overrides,
    as the Snakefile composes it, and its result paths."""
    configure_logging(smk.log[0] if smk.log else None)
    try:
        config = compose(overrides_of(smk.config))
        yield config, ResultPaths(Path(config.results_dir))
    except Exception:
        logging.getLogger("shoepose").exception("stage failed")
        raise


def overrides_of(snakemake_config: dict) -> list[str]:
    """The Hydra overrides given as ``--config 'overrides=[a=1,b=2]'`` (a list, or one string)."""
    overrides = snakemake_config.get("overrides", [])
    if isinstance(overrides, str):
        overrides = [overrides]
    if not isinstance(overrides, list) or not all(isinstance(o, str) for o in overrides):
        raise ValueError(f"config overrides: expected a list of Hydra overrides like [profile=ci], got {overrides!r}")
    return overrides


def prepare_job_environment(checkout_dir: Path) -> None:
    """Environment every job inherits: one pipeline run id for all stages of this invocation, and
    the checkout's ``src/`` on ``PYTHONPATH`` so that jobs in a ``--use-conda`` environment import
    this shoepose."""
    pipeline_run_id()
    paths = [str(checkout_dir / "src"), os.environ.get("PYTHONPATH", "")]
    os.environ["PYTHONPATH"] = os.pathsep.join(p for p in paths if p)
