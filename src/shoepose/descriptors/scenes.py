"""Which single-shoe scenes train the descriptor network and which are held out, and who is in them.

A scene is a DON-layout folder (:mod:`shoepose.io.don`); the scenes of a folder are its
subfolders in name order. Our renderer names them ``scene_SSSS_obj_NNNNNN`` and shows shoes in
contiguous blocks, so the last scenes hold shoes no earlier scene shows.
"""

from __future__ import annotations

import re
from pathlib import Path

from shoepose.errors import ConfigError, DataFileError

_OBJECT_SUFFIX = re.compile(r"_obj_(\d+)$")


def scene_dirs(single_scenes_dir: Path) -> list[Path]:
    """The scene folders of ``single_scenes_dir`` in name order; DataFileError when there are none."""
    single_scenes_dir = Path(single_scenes_dir)
    if not single_scenes_dir.is_dir():
        raise DataFileError(single_scenes_dir, "expected a folder of DON-layout scenes")
    scenes = sorted(p for p in single_scenes_dir.iterdir() if p.is_dir() and not p.name.startswith("."))
    if not scenes:
        raise DataFileError(single_scenes_dir, "holds no scene folders")
    return scenes


def split_scenes(single_scenes_dir: Path, val_scenes: int) -> tuple[list[Path], list[Path]]:
    """(training scenes, held-out scenes): the last ``val_scenes`` are held out.

    ConfigError naming ``descriptors.val_scenes`` when that leaves no training scene.
    """
    scenes = scene_dirs(single_scenes_dir)
    if val_scenes >= len(scenes):
        raise ConfigError(
            f"descriptors.val_scenes = {val_scenes}: expected fewer than the {len(scenes)} scenes in {single_scenes_dir}"
        )
    return scenes[: len(scenes) - val_scenes], scenes[len(scenes) - val_scenes :]


def object_id_of(scene_dir: Path) -> str:
    """Which object a scene shows: ``NNNNNN`` of a ``..._obj_NNNNNN`` name, else the scene's own name
    (the DON logs show one object each)."""
    match = _OBJECT_SUFFIX.search(Path(scene_dir).name)
    return match.group(1) if match else Path(scene_dir).name
