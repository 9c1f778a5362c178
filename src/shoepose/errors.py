"""The errors shoepose raises for bad input: each names the file or key and what was expected."""

from __future__ import annotations

from pathlib import Path


class ShoeposeError(Exception):
    """Base class of the errors below."""


class ConfigError(ShoeposeError, ValueError):
    """A setting is unknown, of the wrong type or out of range."""


class DataFileError(ShoeposeError, ValueError):
    """An input file is missing, unreadable, corrupt or not what its format requires."""

    def __init__(self, path: str | Path, problem: str) -> None:
        self.path = Path(path)
        self.problem = problem
        super().__init__(f"{path}: {problem}")
