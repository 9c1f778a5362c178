"""The glue between Snakemake and the library: what every ``workflow/scripts/*.py`` needs.

The Snakefile composes the config once and hands each rule its own settings as ``params`` (so a
changed setting reruns exactly the stages that use it) and the run context (profile, tracking) in
``config["run_context"]``, which is not a rerun trigger.
"""

from __future__ import annotations

import contextlib
import logging
import os
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from shoepose.config import Config, TrackingConfig, as_dict, section
from shoepose.stages import StageContext
from shoepose.tracking import pipeline_run_id

RUN_CONTEXT_KEY = "run_context"


def run_context_of(config: Config) -> dict[str, Any]:
    """What the Snakefile stores under ``config["run_context"]`` for the scripts."""
    return {"profile_name": config.profile_name, "tracking": as_dict(config.tracking)}


def configure_logging(log_path: str | None) -> None:
    """Log INFO and above to stderr and, when given, to ``log_path`` (a rule's ``log:``)."""
    handlers: list[logging.Handler] = [logging.StreamHandler(sys.stderr)]
    if log_path:
        handlers.append(logging.FileHandler(log_path, mode="w"))
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(name)s %(levelname)s: %(message)s", handlers=handlers, force=True)


@contextlib.contextmanager
def snakemake_stage(smk: Any) -> Iterator[StageContext]:
    """Set up logging to the rule's log file and give the stage context of this pipeline run."""
    configure_logging(smk.log[0] if smk.log else None)
    context = smk.config[RUN_CONTEXT_KEY]
    try:
        yield StageContext(
            profile=context["profile_name"], tracking=section(TrackingConfig, context["tracking"], "tracking")
        )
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
