"""Redwood / Open3D RGB-D captures, and their conversion to the DON layout.

A capture folder holds ``color/*.jpg`` (8-bit RGB; .png also accepted), ``depth/*.png`` (uint16
millimetres, registered to colour), optionally ``rgbd.match`` (one line per frame:
``depth/<name>.png color/<name>.jpg``, relative to the folder) and a trajectory in the "log" format:
per frame a header line of three integers, then the four rows of the 4x4 camera-to-world matrix
(``T_world_camera``, metres, OpenCV camera frame). Open3D intrinsics JSON: ``width``, ``height`` and
``intrinsic_matrix``, the 3x3 K as 9 numbers in column-major order.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera
from shoepose.io.don import DonSceneWriter
from shoepose.io.images import read_depth_m, read_json, read_rgb

_COLOR_SUFFIXES = {".jpg", ".jpeg", ".png"}


def _parse_numbers(path: Path, line_number: int, line: str, count: int, kind: type, what: str) -> list:
    fields = line.split()
    try:
        values = [kind(field) for field in fields]
    except ValueError:
        values = []
    if len(values) != count:
        raise DataFileError(path, f"line {line_number}: expected {what}, got {line.strip()!r}")
    return values


def read_trajectory_log(path: str | Path) -> list[np.ndarray]:
    """The (4, 4) camera-to-world matrices (``T_world_camera``, metres) of a "log" file, in file order."""
    path = Path(path)
    if not path.is_file():
        raise DataFileError(path, "trajectory file not found")
    lines = [(n, line) for n, line in enumerate(path.read_text().splitlines(), start=1) if line.strip()]
    if not lines:
        raise DataFileError(path, "expected at least one pose, the file is empty")
    poses = []
    for start in range(0, len(lines), 5):
        block = lines[start : start + 5]
        header_number, header = block[0]
        _parse_numbers(path, header_number, header, 3, int, "a header line of three integers")
        rows = [_parse_numbers(path, n, line, 4, float, "a matrix row of four numbers") for n, line in block[1:]]
        if len(rows) < 4:
            raise DataFileError(path, f"line {header_number}: expected 4 matrix rows after this header, the file ends")
        T = np.array(rows)
        R = T[:3, :3]
        if not (np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-4)):
            raise DataFileError(path, f"lines {block[1][0]}-{block[4][0]}: expected a rigid 4x4 transform, got {rows}")
        poses.append(T)
    return poses


def read_open3d_intrinsics(json_path: str | Path) -> PinholeCamera:
    """The pinhole camera of an Open3D intrinsics JSON file (``intrinsic_matrix`` column-major)."""
    json_path = Path(json_path)
    content = read_json(json_path)
    try:
        K = np.asarray(content["intrinsic_matrix"], dtype=np.float64).reshape(3, 3).T
        width, height = int(content["width"]), int(content["height"])
    except (KeyError, TypeError, ValueError) as error:
        raise DataFileError(
            json_path, f"expected width, height and a 9-number intrinsic_matrix: {type(error).__name__}: {error}"
        ) from error
    if not np.allclose(K[2], [0, 0, 1]):
        raise DataFileError(
            json_path, f"intrinsic_matrix: expected a column-major K with last row 0 0 1, got {K.tolist()}"
        )
    try:
        return PinholeCamera.from_K(K, width, height)
    except ValueError as error:
        raise DataFileError(json_path, str(error)) from error


def _rgbd_pairs(rgbd_dir: Path) -> list[tuple[Path, Path]]:
    """(colour path, depth path) per frame: from rgbd.match when present, else by sorted names."""
    match_path = rgbd_dir / "rgbd.match"
    if match_path.is_file():
        pairs = []
        for n, line in enumerate(match_path.read_text().splitlines(), start=1):
            if not line.strip():
                continue
            fields = line.split()
            if len(fields) != 2:
                raise DataFileError(match_path, f"line {n}: expected 'depth/<file> color/<file>', got {line.strip()!r}")
            depth_path, color_path = rgbd_dir / fields[0], rgbd_dir / fields[1]
            for image_path in (depth_path, color_path):
                if not image_path.is_file():
                    raise DataFileError(image_path, f"image named on line {n} of {match_path.name} not found")
            pairs.append((color_path, depth_path))
        return pairs
    colors = sorted(p for p in (rgbd_dir / "color").glob("*") if p.suffix.lower() in _COLOR_SUFFIXES)
    depths = sorted((rgbd_dir / "depth").glob("*.png"))
    if not colors or len(colors) != len(depths):
        raise DataFileError(
            rgbd_dir,
            f"expected as many colour images in color/ as depth PNGs in depth/, got {len(colors)} and {len(depths)}",
        )
    return list(zip(colors, depths))


def redwood_to_don(
    rgbd_dir: str | Path, intrinsics_json: str | Path, scene_dir: str | Path, trajectory: str = "trajectory.log"
) -> Path:
    """Convert a Redwood capture to a DON-layout scene at ``scene_dir`` (which must not exist).

    Frame k of the scene is the k-th colour/depth pair with the k-th pose of ``rgbd_dir/trajectory``;
    colour is re-encoded as PNG, depth stays in whole millimetres. Returns ``scene_dir``.
    """
    rgbd_dir = Path(rgbd_dir)
    camera = read_open3d_intrinsics(intrinsics_json)
    trajectory_path = rgbd_dir / trajectory
    poses = read_trajectory_log(trajectory_path)
    pairs = _rgbd_pairs(rgbd_dir)
    if len(poses) != len(pairs):
        raise DataFileError(
            trajectory_path, f"expected {len(pairs)} poses, one per colour/depth pair, got {len(poses)}"
        )
    with DonSceneWriter(scene_dir, camera) as writer:
        for index, ((color_path, depth_path), T_world_camera) in enumerate(zip(pairs, poses)):
            rgb, depth_m = read_rgb(color_path), read_depth_m(depth_path)
            for image_path, image in ((color_path, rgb), (depth_path, depth_m)):
                if image.shape[:2] != (camera.height, camera.width):
                    raise DataFileError(
                        image_path, f"expected {camera.width}x{camera.height} pixels as in {Path(intrinsics_json).name}"
                    )
            writer.add_frame(index, rgb, depth_m, T_world_camera)
    return Path(scene_dir)
