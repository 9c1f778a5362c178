"""Torch files (model weights, checkpoints): written atomically, read with ``weights_only=True``."""

from __future__ import annotations

import io
from pathlib import Path

import torch

from shoepose.errors import DataFileError
from shoepose.io.images import atomic_write_bytes


def save_torch_file(path: str | Path, obj: dict) -> None:
    """``torch.save(obj)`` to ``path`` through a temporary name, so a reader never sees half a file."""
    buffer = io.BytesIO()
    torch.save(obj, buffer)
    atomic_write_bytes(path, buffer.getvalue())


def load_torch_file(path: str | Path) -> dict:
    """The dict stored in a local torch file (tensors on the CPU), loaded with ``weights_only=True``.

    DataFileError naming the file when it is missing, corrupt, not a torch file or not a dict.
    """
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "file not found")
    try:
        obj = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:
        raise DataFileError(path, f"corrupt or not a torch file ({error})") from None
    if not isinstance(obj, dict):
        raise DataFileError(path, f"expected a dict, got {type(obj).__name__}")
    return obj
