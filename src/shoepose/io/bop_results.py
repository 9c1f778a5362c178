"""BOP pose-results CSV: one estimated pose per row.

Header ``scene_id,im_id,obj_id,score,R,t,time``: ``R`` the 9 entries of ``R_camera_model``
row-major, space-separated; ``t`` ``t_camera_model`` in millimetres, space-separated; ``time`` the
seconds spent on the whole image (the same on every row of an image, -1 when unknown). In code the
pose is ``T_camera_model`` (4, 4) in metres.
"""

from __future__ import annotations

import csv
import io
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoepose.errors import DataFileError
from shoepose.geometry.transforms import make_transform
from shoepose.io.images import atomic_write_text

HEADER = ("scene_id", "im_id", "obj_id", "score", "R", "t", "time")


@dataclass
class PoseEstimate:
    """One row: ``T_camera_model`` (4, 4) metres, ``score`` (higher is better), ``time_s`` per image."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    T_camera_model: np.ndarray
    time_s: float


def write_bop_results(path: str | Path, estimates: list[PoseEstimate]) -> None:
    """Write ``estimates`` as a BOP results CSV (atomically; an empty list gives the header alone)."""
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(HEADER)
    for e in estimates:
        T = np.asarray(e.T_camera_model, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"estimate {e.scene_id}/{e.im_id}: expected a finite (4, 4) T_camera_model, got {T.shape}")
        rotation = " ".join(f"{x:.9g}" for x in T[:3, :3].reshape(-1))
        translation_mm = " ".join(f"{x:.6f}" for x in T[:3, 3] * 1000.0)
        writer.writerow([e.scene_id, e.im_id, e.obj_id, f"{e.score:.9g}", rotation, translation_mm, f"{e.time_s:.6f}"])
    atomic_write_text(path, buffer.getvalue())


def read_bop_results(path: str | Path) -> list[PoseEstimate]:
    """The estimates of a BOP results CSV; DataFileError naming the file and line when malformed."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "BOP results CSV not found")
    rows = list(csv.reader(path.read_text().splitlines()))
    if not rows or tuple(rows[0]) != HEADER:
        raise DataFileError(path, f"expected the header {','.join(HEADER)}")
    estimates = []
    for line, row in enumerate(rows[1:], start=2):
        try:
            scene_id, im_id, obj_id, score, rotation, translation_mm, time_s = row
            R = np.array(rotation.split(), dtype=np.float64).reshape(3, 3)
            t_m = np.array(translation_mm.split(), dtype=np.float64).reshape(3) / 1000.0
            estimate = PoseEstimate(int(scene_id), int(im_id), int(obj_id), float(score), make_transform(R, t_m), float(time_s))
        except ValueError as error:
            raise DataFileError(path, f"line {line}: expected scene_id,im_id,obj_id,score,R (9),t (3),time ({error})") from None
        if not (np.isfinite(estimate.T_camera_model).all() and np.isfinite(estimate.score)):
            raise DataFileError(path, f"line {line}: non-finite pose or score")
        estimates.append(estimate)
    return estimates
