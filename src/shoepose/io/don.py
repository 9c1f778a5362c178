"""The Dense Object Nets (DON) scene layout: read the real DON data unchanged, write our own scenes.

A scene folder::

    <scene>/processed/images/camera_info.yaml      ROS camera info: camera_matrix {rows, cols, data (9,
                                                   row-major)}, image_width, image_height, distortion_model,
                                                   distortion_coefficients, rectification_matrix,
                                                   projection_matrix
    <scene>/processed/images/pose_data.yaml        {frame index (int): {camera_to_world: {quaternion: {w, x,
                                                   y, z}, translation: {x, y, z}}, timestamp,
                                                   rgb_image_filename, depth_image_filename}}
    <scene>/processed/images/NNNNNN_rgb.png        8-bit RGB
    <scene>/processed/images/NNNNNN_depth.png      uint16 millimetres, 0 = no reading
    <scene>/processed/image_masks/NNNNNN_mask.png  0 background, 1 object (optional)
    <scene>/processed/rendered_images/NNNNNN_depth.png
                                                   depth rendered from the reconstruction, uint16 mm (optional)
    <scene>/processed/ground_truth/...             our renderer's extra ground truth (never read here)

``camera_to_world`` is ``T_world_camera`` (OpenCV camera frame, translation in metres). The image file
names in pose_data.yaml are relative to ``processed/images``; mask and rendered-depth files are found
by the frame index. Frame indices need not be contiguous. In code depth is float32 metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import make_transform, matrix_to_quaternion, quaternion_to_matrix
from shoepose.io.images import (
    PartialFolder,
    PartialFolderWriter,
    finite_numbers,
    read_depth_m,
    read_mask,
    read_rgb,
    read_yaml,
    write_depth_m,
    write_mask,
    write_rgb,
    write_yaml,
)

IMAGES_DIR = Path("processed/images")
MASKS_DIR = Path("processed/image_masks")
RENDERED_DIR = Path("processed/rendered_images")
GROUND_TRUTH_DIR = Path("processed/ground_truth")


def _mask_name(index: int) -> str:
    return f"{index:06d}_mask.png"


def _depth_name(index: int) -> str:
    return f"{index:06d}_depth.png"


def _rgb_name(index: int) -> str:
    return f"{index:06d}_rgb.png"


def object_coords_name(index: int) -> str:
    """The file of frame ``index``'s object coordinates under ``GROUND_TRUTH_DIR`` (our renderer's)."""
    return f"{index:06d}_object_coords.png"


@dataclass
class DonFrame:
    """One frame of a DON scene.

    T_world_camera: (4, 4) camera-to-world transform, metres. ``mask_path`` and
    ``rendered_depth_path`` are None where the scene has no such file; ``timestamp`` is None
    where pose_data.yaml gives none.
    """

    index: int
    rgb_path: Path
    depth_path: Path
    mask_path: Path | None
    rendered_depth_path: Path | None
    T_world_camera: np.ndarray
    timestamp: int | float | None


@dataclass
class DonScene:
    """A DON scene: its camera (from camera_info.yaml) and its frames, in index order."""

    scene_dir: Path
    camera: PinholeCamera
    frames: dict[int, DonFrame]

    def rgb(self, index: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB image of frame ``index``."""
        return read_rgb(self.frames[index].rgb_path)

    def depth_m(self, index: int, prefer_rendered: bool = True) -> np.ndarray:
        """(H, W) float32 depth in metres of frame ``index``, 0 = no reading.

        With ``prefer_rendered`` the depth rendered from the reconstruction is returned where the
        scene has one; otherwise (or when it has none) the sensor depth.
        """
        frame = self.frames[index]
        if prefer_rendered and frame.rendered_depth_path is not None:
            return read_depth_m(frame.rendered_depth_path)
        return read_depth_m(frame.depth_path)

    def mask(self, index: int) -> np.ndarray:
        """(H, W) bool object mask of frame ``index``; DataFileError when the scene has none."""
        frame = self.frames[index]
        if frame.mask_path is None:
            raise DataFileError(self.scene_dir / MASKS_DIR / _mask_name(index), f"frame {index} has no mask file")
        return read_mask(frame.mask_path)


# --- reading ------------------------------------------------------------------------------------


def _lookup(path: Path, mapping: Any, keys: str, where: str) -> Any:
    """``mapping[k1][k2]...`` for the dotted ``keys``; DataFileError naming the key when absent."""
    value = mapping
    for key in keys.split("."):
        if not isinstance(value, dict) or key not in value:
            raise DataFileError(path, f"{where}: missing key '{keys}'")
        value = value[key]
    return value


def read_camera_info(path: str | Path) -> PinholeCamera:
    """The camera of a DON ``camera_info.yaml`` (ROS layout: ``camera_matrix.data``, ``image_width``, ``image_height``)."""
    path = Path(path)
    info = read_yaml(path)
    K = finite_numbers(path, _lookup(path, info, "camera_matrix.data", "camera info"), 9, "camera_matrix.data")
    width = _lookup(path, info, "image_width", "camera info")
    height = _lookup(path, info, "image_height", "camera info")
    try:
        return PinholeCamera.from_K(K.reshape(3, 3), int(width), int(height))
    except (TypeError, ValueError) as error:
        raise DataFileError(path, f"camera info: {error}") from error


def _read_pose(path: Path, index: int, entry: Any) -> np.ndarray:
    where = f"frame {index}"
    quaternion = [_lookup(path, entry, f"camera_to_world.quaternion.{k}", where) for k in "wxyz"]
    translation = [_lookup(path, entry, f"camera_to_world.translation.{k}", where) for k in "xyz"]
    q_wxyz = finite_numbers(path, quaternion, 4, f"{where}: camera_to_world.quaternion")
    t = finite_numbers(path, translation, 3, f"{where}: camera_to_world.translation")
    if np.linalg.norm(q_wxyz) < 1e-6:
        raise DataFileError(path, f"{where}: camera_to_world.quaternion is zero")
    return make_transform(quaternion_to_matrix(q_wxyz), t)


def _image_path(path: Path, images_dir: Path, index: int, entry: Any, key: str) -> Path:
    name = _lookup(path, entry, key, f"frame {index}")
    if not isinstance(name, str):
        raise DataFileError(path, f"frame {index}: {key}: expected a file name, got {name!r}")
    image_path = images_dir / name
    if not image_path.is_file():
        raise DataFileError(image_path, f"image file of frame {index} ({key} in {path.name}) not found")
    return image_path


def read_don_scene(scene_dir: str | Path) -> DonScene:
    """Read a DON scene's camera and frame list (images are read on demand by DonScene's methods)."""
    scene_dir = Path(scene_dir)
    images_dir = scene_dir / IMAGES_DIR
    camera = read_camera_info(images_dir / "camera_info.yaml")
    pose_path = images_dir / "pose_data.yaml"
    pose_data = read_yaml(pose_path)
    if not isinstance(pose_data, dict) or not pose_data:
        raise DataFileError(pose_path, "expected a mapping from integer frame index to pose entry")
    for key, entry in pose_data.items():
        if not isinstance(key, int) or isinstance(key, bool):
            raise DataFileError(pose_path, f"expected integer frame indices as keys, got {key!r}")
        if not isinstance(entry, dict):
            raise DataFileError(pose_path, f"frame {key}: expected a mapping, got {entry!r}")
    frames = {}
    for index, entry in sorted(pose_data.items()):
        mask_path = scene_dir / MASKS_DIR / _mask_name(index)
        rendered_path = scene_dir / RENDERED_DIR / _depth_name(index)
        frames[index] = DonFrame(
            index=index,
            rgb_path=_image_path(pose_path, images_dir, index, entry, "rgb_image_filename"),
            depth_path=_image_path(pose_path, images_dir, index, entry, "depth_image_filename"),
            mask_path=mask_path if mask_path.is_file() else None,
            rendered_depth_path=rendered_path if rendered_path.is_file() else None,
            T_world_camera=_read_pose(pose_path, index, entry),
            timestamp=entry.get("timestamp"),
        )
    return DonScene(scene_dir=scene_dir, camera=camera, frames=frames)


# --- writing ------------------------------------------------------------------------------------


def _check_rigid(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected shape (4, 4), got {T.shape}")
    R = T[:3, :3]
    rigid = np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6) and np.linalg.det(R) > 0
    if not rigid:
        raise ValueError(f"{name}: expected a rigid transform (rotation and translation), got\n{T}")
    return T


def _camera_info(camera: PinholeCamera) -> dict:
    K = camera.K
    P = np.hstack([K, np.zeros((3, 1))])
    return {
        "image_width": camera.width,
        "image_height": camera.height,
        "camera_matrix": {"rows": 3, "cols": 3, "data": K.reshape(-1).tolist()},
        "distortion_model": "plumb_bob",
        "distortion_coefficients": {"rows": 1, "cols": 5, "data": [0.0] * 5},
        "rectification_matrix": {"rows": 3, "cols": 3, "data": np.eye(3).reshape(-1).tolist()},
        "projection_matrix": {"rows": 3, "cols": 4, "data": P.reshape(-1).tolist()},
    }


class DonSceneWriter(PartialFolderWriter):
    """Writes a DON scene into ``<scene_dir>.partial`` and renames it to ``scene_dir`` on close().

    Extra files (our renderer's ground truth) go under ``partial_dir / GROUND_TRUTH_DIR`` before
    close(); they move with the folder. As a context manager it closes on success and deletes the
    partial folder on an exception. ``scene_dir`` must not exist (FileExistsError).
    """

    def __init__(self, scene_dir: str | Path, camera: PinholeCamera) -> None:
        self.scene_dir = Path(scene_dir)
        self.camera = camera
        self._folder = PartialFolder(self.scene_dir)
        self._pose_data: dict[int, dict] = {}
        self._closed = False

    @property
    def partial_dir(self) -> Path:
        """The folder being written; it becomes ``scene_dir`` on close()."""
        return self._folder.path

    def _check_image(self, name: str, image: np.ndarray, channels: int | None) -> None:
        expected = (self.camera.height, self.camera.width) + (() if channels is None else (channels,))
        if np.shape(image) != expected:
            raise ValueError(f"{name}: expected shape {expected} to match the camera, got {np.shape(image)}")

    def add_frame(
        self,
        index: int,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        T_world_camera: np.ndarray,
        mask: np.ndarray | None = None,
        rendered_depth_m: np.ndarray | None = None,
        timestamp: int | float | None = None,
    ) -> None:
        """Write one frame: rgb (H, W, 3) uint8, depth_m (H, W) metres, T_world_camera (4, 4),
        optional mask (H, W) bool and rendered_depth_m (H, W) metres."""
        if self._closed:
            raise RuntimeError(f"{self.scene_dir}: add_frame after close()")
        if index in self._pose_data or index < 0:
            raise ValueError(f"index: expected a new non-negative frame index, got {index}")
        T_world_camera = _check_rigid("T_world_camera", T_world_camera)
        self._check_image("rgb", rgb, 3)
        self._check_image("depth_m", depth_m, None)
        images_dir = self.partial_dir / IMAGES_DIR
        write_rgb(images_dir / _rgb_name(index), rgb)
        write_depth_m(images_dir / _depth_name(index), depth_m)
        if mask is not None:
            self._check_image("mask", mask, None)
            write_mask(self.partial_dir / MASKS_DIR / _mask_name(index), mask, value=1)
        if rendered_depth_m is not None:
            self._check_image("rendered_depth_m", rendered_depth_m, None)
            write_depth_m(self.partial_dir / RENDERED_DIR / _depth_name(index), rendered_depth_m)
        w, x, y, z = matrix_to_quaternion(T_world_camera[:3, :3]).tolist()
        tx, ty, tz = T_world_camera[:3, 3].tolist()
        self._pose_data[index] = {
            "camera_to_world": {
                "quaternion": {"w": w, "x": x, "y": y, "z": z},
                "translation": {"x": tx, "y": ty, "z": tz},
            },
            "timestamp": timestamp,
            "rgb_image_filename": _rgb_name(index),
            "depth_image_filename": _depth_name(index),
        }

    def close(self) -> None:
        """Write camera_info.yaml and pose_data.yaml, then rename the folder to ``scene_dir``."""
        if self._closed:
            return
        if not self._pose_data:
            raise ValueError(f"{self.scene_dir}: a DON scene needs at least one frame")
        images_dir = self.partial_dir / IMAGES_DIR
        write_yaml(images_dir / "camera_info.yaml", _camera_info(self.camera))
        write_yaml(images_dir / "pose_data.yaml", dict(sorted(self._pose_data.items())))
        self._folder.commit()
        self._closed = True
