"""Training checkpoints that a killed run resumes from, for every trainer.

A checkpoint is a torch file (:mod:`shoepose.io.torch_files`) holding ``config`` (the trainer's
settings as a dict), ``iteration`` (completed iterations), the ``model``, ``optimizer`` and
``scheduler`` state dicts and ``rng`` (the torch CPU and, where present, CUDA generator states), so
that a resumed run repeats an uninterrupted one. Settings are compared with nested groups as dotted
keys (``pair_mix.within_scene``).
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch
from torch import nn

from shoepose.errors import DataFileError
from shoepose.io.torch_files import load_torch_file, save_torch_file

CHECKPOINT_KEYS = ("config", "iteration", "model", "optimizer", "scheduler", "rng")


def flatten_settings(settings: dict[str, Any]) -> dict[str, Any]:
    """A settings dict with its nested groups as dotted keys (``pair_mix.within_scene``)."""
    flat = {}
    for key, value in settings.items():
        if isinstance(value, dict):
            flat.update({f"{key}.{k}": v for k, v in flatten_settings(value).items()})
        else:
            flat[key] = value
    return flat


def save_checkpoint(
    path: Path, settings: dict[str, Any], model: nn.Module, optimizer, scheduler, iteration: int
) -> None:
    """Write the checkpoint of ``iteration`` completed iterations to ``path`` (atomically)."""
    rng = {"torch": torch.get_rng_state()}
    if torch.cuda.is_available():
        rng["cuda"] = torch.cuda.get_rng_state_all()
    save_torch_file(
        path,
        {
            "config": settings,
            "iteration": iteration,
            "model": model.state_dict(),
            "optimizer": optimizer.state_dict(),
            "scheduler": scheduler.state_dict(),
            "rng": rng,
        },
    )


def resume_checkpoint(
    path: Path, settings: dict[str, Any], free_keys: Sequence[str], model: nn.Module, optimizer, scheduler, what: str
) -> int:
    """Restore the checkpoint in ``path`` into the given objects; the iteration it was written after.

    The optimizer's state follows its parameters' device (torch's ``load_state_dict`` casts it).
    DataFileError when the file is not a checkpoint of ``what`` (e.g. "Mask R-CNN"), when it was
    written with other ``settings`` than these in any key but ``free_keys`` (each differing key
    named), or when its states do not fit the objects.
    """
    checkpoint = load_torch_file(path)
    missing = set(CHECKPOINT_KEYS) - set(checkpoint)
    if missing or not isinstance(checkpoint["config"], dict):
        raise DataFileError(path, f"not a {what} checkpoint: missing {sorted(missing) or ['config']}")
    stored, wanted = flatten_settings(checkpoint["config"]), flatten_settings(settings)
    differing = [
        f"{key} (file {stored.get(key)!r}, config {wanted[key]!r})"
        for key in wanted
        if key not in free_keys and stored.get(key) != wanted[key]
    ]
    if differing:
        raise DataFileError(path, f"was written with other settings; delete it to start afresh: {', '.join(differing)}")
    try:
        model.load_state_dict(checkpoint["model"])
        optimizer.load_state_dict(checkpoint["optimizer"])
        scheduler.load_state_dict(checkpoint["scheduler"])
    except (RuntimeError, ValueError, KeyError) as error:
        raise DataFileError(path, f"does not fit this model ({error})") from None
    torch.set_rng_state(checkpoint["rng"]["torch"])
    cuda_states = checkpoint["rng"].get("cuda")
    if cuda_states is not None and torch.cuda.is_available() and len(cuda_states) == torch.cuda.device_count():
        torch.cuda.set_rng_state_all(cuda_states)
    return int(checkpoint["iteration"])
