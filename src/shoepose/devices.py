"""Where torch work runs: the device a ``device`` setting names, and the process group under torchrun."""

from __future__ import annotations

import os

import torch
import torch.distributed as dist

from shoepose.errors import ConfigError


def torch_device(setting: str, key: str, local_rank: int = 0) -> torch.device:
    """The device of a ``device`` setting (``auto``: CUDA when present; ``cpu``; ``cuda``), for the
    process of ``local_rank``. ConfigError naming ``key`` when it asks for CUDA and there is none."""
    if setting == "cpu" or (setting == "auto" and not torch.cuda.is_available()):
        return torch.device("cpu")
    if not torch.cuda.is_available():
        raise ConfigError(f"{key} = 'cuda': no CUDA device is available")
    return torch.device("cuda", local_rank)


def start_distributed() -> tuple[int, int, int, bool]:
    """(rank, world size, local rank, whether this call initialised the process group).

    A single process (no ``WORLD_SIZE`` > 1, as without torchrun) is rank 0 of 1. Under torchrun
    the group uses NCCL with CUDA, else gloo.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return 0, 1, 0, False
    started = not dist.is_initialized()
    if started:
        dist.init_process_group("nccl" if torch.cuda.is_available() else "gloo")
    return dist.get_rank(), world, int(os.environ.get("LOCAL_RANK", "0")), started
