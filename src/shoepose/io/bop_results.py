"""BOP pose-results CSV: one estimated pose per row.

Header ``scene_id,im_id,obj_id,score,R,t,time``: ``R`` the 9 entries of ``R_camera_model``
row-major, space-separated; ``t`` ``t_camera_model`` in millimetres, space-separated; ``time`` the
seconds spent on the whole image (the same on every row of an image, -1 when unknown). In code the
pose is ``T_camera_model`` (4, 4) in metres.

BOP's format has no column for the template's fitted size, so each CSV has a sidecar,
``<stem>_scales.csv`` (:func:`scales_path`), header ``scene_id,im_id,scale``, one row per estimate in
the CSV's order: the size of the template drawn at the pose, relative to its own, about the object
frame's origin. A CSV without one (a BOP file from another tool) reads with scale 1, the rigid template.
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
SCALES_HEADER = ("scene_id", "im_id", "scale")


@dataclass
class PoseEstimate:
    """One row: ``T_camera_model`` (4, 4) metres, ``score`` (higher is better), ``time_s`` per image;
    ``scale`` the template's fitted size about the object frame's origin (the sidecar's column)."""

    scene_id: int
    im_id: int
    obj_id: int
    score: float
    T_camera_model: np.ndarray
    time_s: float
    scale: float = 1.0


def scales_path(path: str | Path) -> Path:
    """The scales sidecar of the BOP results CSV ``path``: ``<stem>_scales.csv`` beside it."""
    path = Path(path)
    return path.with_name(f"{path.stem}_scales.csv")


def write_bop_results(path: str | Path, estimates: list[PoseEstimate]) -> None:
    """Write ``estimates`` as a BOP results CSV and its scales sidecar (each atomically; an empty list
    gives the headers alone)."""
    buffer, scales = io.StringIO(), io.StringIO()
    writer, scales_writer = csv.writer(buffer, lineterminator="\n"), csv.writer(scales, lineterminator="\n")
    writer.writerow(HEADER)
    scales_writer.writerow(SCALES_HEADER)
    for e in estimates:
        T = np.asarray(e.T_camera_model, dtype=np.float64)
        if T.shape != (4, 4) or not np.isfinite(T).all():
            raise ValueError(f"estimate {e.scene_id}/{e.im_id}: expected a finite (4, 4) T_camera_model, got {T.shape}")
        if not (np.isfinite(e.scale) and e.scale > 0):
            raise ValueError(f"estimate {e.scene_id}/{e.im_id}: expected a positive finite scale, got {e.scale}")
        rotation = " ".join(f"{x:.9g}" for x in T[:3, :3].reshape(-1))
        translation_mm = " ".join(f"{x:.6f}" for x in T[:3, 3] * 1000.0)
        writer.writerow([e.scene_id, e.im_id, e.obj_id, f"{e.score:.9g}", rotation, translation_mm, f"{e.time_s:.6f}"])
        scales_writer.writerow([e.scene_id, e.im_id, f"{e.scale:.9g}"])
    atomic_write_text(path, buffer.getvalue())
    atomic_write_text(scales_path(path), scales.getvalue())


def read_bop_results(path: str | Path) -> list[PoseEstimate]:
    """The estimates of a BOP results CSV, with the scales of its sidecar when it has one (else 1);
    DataFileError naming the file and line when either is malformed or they disagree."""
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
            estimate = PoseEstimate(
                int(scene_id), int(im_id), int(obj_id), float(score), make_transform(R, t_m), float(time_s)
            )
        except ValueError as error:
            raise DataFileError(
                path, f"line {line}: expected scene_id,im_id,obj_id,score,R (9),t (3),time ({error})"
            ) from None
        if not (np.isfinite(estimate.T_camera_model).all() and np.isfinite(estimate.score)):
            raise DataFileError(path, f"line {line}: non-finite pose or score")
        estimates.append(estimate)
    sidecar = scales_path(path)
    if not sidecar.exists():
        return estimates
    rows = list(csv.reader(sidecar.read_text().splitlines()))
    if not rows or tuple(rows[0]) != SCALES_HEADER:
        raise DataFileError(sidecar, f"expected the header {','.join(SCALES_HEADER)}")
    if len(rows) - 1 != len(estimates):
        raise DataFileError(
            sidecar, f"expected one row per estimate of {path.name} ({len(estimates)}), got {len(rows) - 1}"
        )
    for line, (row, estimate) in enumerate(zip(rows[1:], estimates), start=2):
        try:
            scene_id, im_id, scale = row
            key, scale = (int(scene_id), int(im_id)), float(scale)
        except ValueError as error:
            raise DataFileError(sidecar, f"line {line}: expected scene_id,im_id,scale ({error})") from None
        if key != (estimate.scene_id, estimate.im_id) or not (np.isfinite(scale) and scale > 0):
            raise DataFileError(
                sidecar,
                f"line {line}: expected a positive scale for {path.name}'s line {line} "
                f"(scene {estimate.scene_id}, image {estimate.im_id}), got {row}",
            )
        estimate.scale = scale
    return estimates
