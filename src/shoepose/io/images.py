"""Image, JSON and YAML files: reading with clear errors, writing atomically.

Formats on disk and arrays in code:

- RGB: 8-bit 3-channel PNG or JPEG; in code (H, W, 3) uint8 in RGB order (OpenCV's BGR is
  converted here and nowhere else).
- Depth: single-channel uint16 PNG of millimetres, 0 = no reading; in code (H, W) float32 metres,
  0 = no reading.
- Mask: single-channel 8-bit PNG, nonzero = inside (DON writes 1, BOP writes 255); in code (H, W) bool.
- Object coordinates: per pixel, the (x, y, z) of the visible object surface in the object frame.
  On disk a 3-channel uint16 PNG whose R, G, B channels hold x, y, z, each stored as
  ``round(millimetres * 10) + 32768`` (steps of 0.1 mm, range +-3.2767 m); 0 in every channel means
  no object. In code (H, W, 3) float32 metres with NaN where there is no object.

Every write goes to a temporary file in the destination folder, then ``os.replace`` puts it in
place, so no reader ever sees a half-written file. :class:`PartialFolder` does the same for a whole
folder. Every problem with an input file raises :class:`~shoepose.errors.DataFileError` naming it.
"""

from __future__ import annotations

import json
import os
import shutil
import struct
import uuid
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import yaml

from shoepose.errors import DataFileError

_YAML_LOADER = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
_YAML_DUMPER = getattr(yaml, "CSafeDumper", yaml.SafeDumper)

MAX_DEPTH_M = 65.535  # the largest depth a uint16 millimetre PNG holds
_COORD_OFFSET = 32768  # object-coordinate code of 0 m
_COORD_STEPS_PER_M = 10_000  # object-coordinate codes per metre (0.1 mm steps)
_COORD_MAX_STEPS = 32767  # codes 1..65535 hold -3.2767 m .. +3.2767 m; 0 is "no object"


# --- atomic writes ------------------------------------------------------------------------------


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically (creating parent folders)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    temporary = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        with open(temporary, "xb") as f:
            f.write(data)
        os.replace(temporary, path)
    except BaseException:
        temporary.unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | Path, text: str) -> None:
    """Write ``text`` as UTF-8 to ``path`` atomically."""
    atomic_write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON, atomically."""
    atomic_write_text(path, json.dumps(obj, indent=2) + "\n")


def write_yaml(path: str | Path, obj: Any) -> None:
    """Write ``obj`` as block-style YAML (keys in the given order), atomically."""
    atomic_write_text(path, yaml.dump(obj, Dumper=_YAML_DUMPER, default_flow_style=False, sort_keys=False))


class PartialFolder:
    """A folder that is written as ``<final_dir>.partial`` and renamed to ``final_dir`` when complete.

    Creating one raises FileExistsError when ``final_dir`` already exists (nothing is replaced
    silently) and deletes a stale ``<final_dir>.partial`` left behind by an interrupted run.
    """

    def __init__(self, final_dir: str | Path) -> None:
        self.final_dir = Path(final_dir)
        self.path = self.final_dir.with_name(self.final_dir.name + ".partial")
        self._check_final_absent()
        if self.path.exists():
            shutil.rmtree(self.path)
        self.path.mkdir(parents=True)

    def _check_final_absent(self) -> None:
        if self.final_dir.exists():
            raise FileExistsError(f"{self.final_dir}: already exists; remove it first, it is never replaced")

    def commit(self) -> None:
        """Rename the partial folder to its final name."""
        self._check_final_absent()
        os.rename(self.path, self.final_dir)

    def discard(self) -> None:
        """Delete the partial folder and everything in it."""
        shutil.rmtree(self.path, ignore_errors=True)

    def __enter__(self) -> Path:
        """The partial folder to write into; renamed to ``final_dir`` on success, deleted on an exception."""
        return self.path

    def __exit__(self, exc_type, exc, traceback) -> None:
        if exc_type is None:
            self.commit()
        else:
            self.discard()


class PartialFolderWriter:
    """Base of the scene writers: a :class:`PartialFolder` (``self._folder``) completed by ``close()``.

    As a context manager it closes on success and deletes the partial folder on an exception.
    """

    _folder: PartialFolder

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self):
        return self

    def __exit__(self, exc_type, exc, traceback) -> None:
        if exc_type is not None:
            self._folder.discard()
            return
        try:
            self.close()
        except BaseException:
            self._folder.discard()
            raise


# --- reading helpers ----------------------------------------------------------------------------


def finite_numbers(path: Path, values: Any, count: int, where: str) -> np.ndarray:
    """``values`` (from a file's parsed YAML/JSON) as ``count`` finite float64 numbers, else a
    DataFileError naming ``path`` and ``where`` in it."""
    try:
        array = np.asarray(values, dtype=np.float64).reshape(-1)
    except (TypeError, ValueError):
        array = np.empty(0)
    if array.shape != (count,) or not np.isfinite(array).all():
        raise DataFileError(path, f"{where}: expected {count} finite numbers, got {values!r}")
    return array


def _read_bytes(path: Path) -> bytes:
    if not path.is_file():
        raise DataFileError(path, "file not found")
    return path.read_bytes()


def _imread(path: str | Path, flags: int) -> np.ndarray:
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "image file not found")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise DataFileError(path, "cannot decode the image (corrupt, truncated or not a PNG/JPEG)")
    return image


def _encode(path: Path, image: np.ndarray) -> bytes:
    ok, buffer = cv2.imencode(path.suffix.lower(), np.ascontiguousarray(image))
    if not ok:
        raise ValueError(f"{path}: OpenCV could not encode a {image.dtype} {image.shape} image as {path.suffix}")
    return buffer.tobytes()


def _check_2d(name: str, array: np.ndarray) -> None:
    if array.ndim != 2:
        raise ValueError(f"{name}: expected shape (H, W), got {array.shape}")


def _describe(image: np.ndarray) -> str:
    channels = 1 if image.ndim == 2 else image.shape[2]
    return f"{image.dtype} with {channels} channel(s)"


def image_size(path: str | Path) -> tuple[int, int]:
    """``(width, height)`` of an image file; a PNG's header is read without decoding the pixels."""
    path = Path(path)
    if path.suffix.lower() == ".png":
        if not path.is_file():
            raise DataFileError(path, "image file not found")
        with open(path, "rb") as f:
            header = f.read(24)
        if len(header) < 24 or header[:8] != b"\x89PNG\r\n\x1a\n" or header[12:16] != b"IHDR":
            raise DataFileError(path, "not a PNG file (bad header)")
        width, height = struct.unpack(">II", header[16:24])
        return int(width), int(height)
    image = _imread(path, cv2.IMREAD_UNCHANGED)
    return image.shape[1], image.shape[0]


# --- images ---------------------------------------------------------------------------------------


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB image from a PNG or JPEG file."""
    return cv2.cvtColor(_imread(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def width_size(width: int, height: int, net_width: int) -> tuple[int, int]:
    """(width, height) of a ``width`` x ``height`` image resized to ``net_width`` pixels wide, aspect kept."""
    return net_width, max(1, round(height * (net_width / width)))


def resize_to_width(rgb: np.ndarray, net_width: int) -> np.ndarray:
    """``rgb`` (H, W, 3) resized to ``net_width`` pixels wide (:func:`width_size`): area averaging
    when it shrinks, bilinear when it grows, the image itself when its width is ``net_width``."""
    height, width = rgb.shape[:2]
    size = width_size(width, height, net_width)
    if size == (width, height):
        return rgb
    return cv2.resize(rgb, size, interpolation=cv2.INTER_AREA if net_width < width else cv2.INTER_LINEAR)


def write_rgb(path: str | Path, rgb: np.ndarray) -> None:
    """Write an (H, W, 3) uint8 RGB image; the format follows the suffix (.png, .jpg)."""
    rgb = np.asarray(rgb)
    if rgb.ndim != 3 or rgb.shape[2] != 3 or rgb.dtype != np.uint8:
        raise ValueError(f"rgb: expected an (H, W, 3) uint8 array, got {rgb.dtype} {rgb.shape}")
    path = Path(path)
    atomic_write_bytes(path, _encode(path, cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR)))


def read_depth_m(path: str | Path) -> np.ndarray:
    """(H, W) float32 depth in metres from a uint16 millimetre PNG; 0 = no reading."""
    image = _imread(path, cv2.IMREAD_UNCHANGED)
    if image.ndim != 2 or image.dtype != np.uint16:
        raise DataFileError(path, f"expected a uint16 single-channel PNG of millimetres, got {_describe(image)}")
    return image.astype(np.float32) / np.float32(1000.0)


def write_depth_m(path: str | Path, depth_m: np.ndarray) -> None:
    """Write (H, W) depth in metres as a uint16 millimetre PNG, rounded to the nearest millimetre.

    NaN and values <= 0 become 0 (no reading); values over 65.535 m raise ValueError.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    _check_2d("depth_m", depth)
    millimetres = np.rint(np.where(depth > 0, depth, 0.0) * 1000.0)
    if (millimetres > 65535).any():
        raise ValueError(
            f"{path}: depth up to {np.nanmax(depth)} m, over the {MAX_DEPTH_M} m a uint16 millimetre PNG holds"
        )
    path = Path(path)
    atomic_write_bytes(path, _encode(path, millimetres.astype(np.uint16)))


def read_mask(path: str | Path) -> np.ndarray:
    """(H, W) bool mask from a single-channel PNG: nonzero = inside (DON 0/1 and BOP 0/255)."""
    image = _imread(path, cv2.IMREAD_UNCHANGED)
    if image.ndim != 2:
        raise DataFileError(path, f"expected a single-channel mask PNG, got {_describe(image)}")
    return image != 0


def write_mask(path: str | Path, mask: np.ndarray, value: int = 255) -> None:
    """Write an (H, W) bool mask as an 8-bit PNG: ``value`` inside (255 for BOP, 1 for DON), 0 outside."""
    mask = np.asarray(mask, dtype=bool)
    _check_2d("mask", mask)
    if not 1 <= value <= 255:
        raise ValueError(f"value: expected 1..255, got {value}")
    path = Path(path)
    atomic_write_bytes(path, _encode(path, mask.astype(np.uint8) * np.uint8(value)))


def write_object_coords(path: str | Path, coords_m: np.ndarray) -> None:
    """Write (H, W, 3) object coordinates in metres (NaN = no object) as a 3-channel uint16 PNG.

    The encoding (module docstring) is exact to 0.05 mm; coordinates beyond +-3.2767 m raise ValueError.
    A pixel with any NaN coordinate is written as "no object".
    """
    coords = np.asarray(coords_m, dtype=np.float64)
    if coords.ndim != 3 or coords.shape[2] != 3:
        raise ValueError(f"coords_m: expected shape (H, W, 3), got {coords.shape}")
    empty = np.isnan(coords).any(axis=2)
    steps = np.rint(np.where(empty[..., None], 0.0, coords) * _COORD_STEPS_PER_M)
    if not (np.abs(steps) <= _COORD_MAX_STEPS).all():
        raise ValueError(
            f"{path}: object coordinates must be finite and within +-{_COORD_MAX_STEPS / _COORD_STEPS_PER_M} m"
        )
    codes = (steps + _COORD_OFFSET).astype(np.uint16)
    codes[empty] = 0
    path = Path(path)
    # OpenCV stores channel order BGR, so reversing here puts x, y, z in the file's R, G, B.
    atomic_write_bytes(path, _encode(path, codes[..., ::-1]))


def read_object_coords(path: str | Path) -> np.ndarray:
    """(H, W, 3) float32 object coordinates in metres, NaN = no object (see write_object_coords)."""
    image = _imread(path, cv2.IMREAD_UNCHANGED)
    if image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint16:
        raise DataFileError(path, f"expected a uint16 3-channel object-coordinate PNG, got {_describe(image)}")
    codes = image[..., ::-1]
    coords = (codes.astype(np.float32) - _COORD_OFFSET) / np.float32(_COORD_STEPS_PER_M)
    coords[(codes == 0).any(axis=2)] = np.nan
    return coords


# --- JSON and YAML ------------------------------------------------------------------------------


def _read_text(path: Path) -> str:
    try:
        return _read_bytes(path).decode("utf-8")
    except UnicodeDecodeError as error:
        raise DataFileError(path, f"not UTF-8 text: {error}") from error


def read_json(path: str | Path) -> Any:
    """The parsed content of a JSON file."""
    path = Path(path)
    try:
        return json.loads(_read_text(path))
    except json.JSONDecodeError as error:
        raise DataFileError(path, f"invalid JSON: {error}") from error


def read_yaml(path: str | Path) -> Any:
    """The parsed content of a YAML file (safe loader: plain data only)."""
    path = Path(path)
    try:
        return yaml.load(_read_text(path), Loader=_YAML_LOADER)
    except yaml.YAMLError as error:
        raise DataFileError(path, f"invalid YAML: {error}") from error
