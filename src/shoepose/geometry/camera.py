"""Pinhole cameras in the OpenCV frame.

Conventions: x right, y down, z forward; pixel (u, v) is (column, row) and the centre of the
top-left pixel is (0, 0). Depth is z-depth in metres (the distance along the optical axis, not
along the ray); 0 marks a pixel without a depth reading.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class PinholeCamera:
    """Intrinsics of an undistorted pinhole camera; focal lengths and centre in pixels."""

    width: int
    height: int
    fx: float
    fy: float
    cx: float
    cy: float

    def __post_init__(self) -> None:
        if self.width <= 0 or self.height <= 0:
            raise ValueError(f"PinholeCamera: expected a positive image size, got {self.width}x{self.height}")
        if not (self.fx > 0 and self.fy > 0):
            raise ValueError(f"PinholeCamera: expected positive focal lengths, got fx={self.fx}, fy={self.fy}")

    @property
    def K(self) -> np.ndarray:
        """The (3, 3) intrinsic matrix."""
        return np.array([[self.fx, 0.0, self.cx], [0.0, self.fy, self.cy], [0.0, 0.0, 1.0]])

    @classmethod
    def from_K(cls, K: np.ndarray, width: int, height: int) -> PinholeCamera:
        """A camera from a (3, 3) intrinsic matrix and the image size."""
        K = np.asarray(K, dtype=np.float64)
        if K.shape != (3, 3):
            raise ValueError(f"K: expected shape (3, 3), got {K.shape}")
        return cls(int(width), int(height), float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]))

    def scaled(self, factor: float) -> PinholeCamera:
        """The same camera for an image resized by ``factor`` (pixel centres stay consistent)."""
        return PinholeCamera(
            width=round(self.width * factor),
            height=round(self.height * factor),
            fx=self.fx * factor,
            fy=self.fy * factor,
            cx=(self.cx + 0.5) * factor - 0.5,
            cy=(self.cy + 0.5) * factor - 0.5,
        )


def project(camera: PinholeCamera, points_camera_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Project (N, 3) camera-frame points to pixels.

    Returns ``uv`` (N, 2) float pixel coordinates and ``z_m`` (N,) depths. Points at or behind
    the camera (z <= 0) get ``uv = nan``.
    """
    points = np.asarray(points_camera_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_camera_m: expected shape (N, 3), got {points.shape}")
    z = points[:, 2]
    with np.errstate(divide="ignore", invalid="ignore"):
        u = camera.fx * points[:, 0] / z + camera.cx
        v = camera.fy * points[:, 1] / z + camera.cy
    uv = np.stack([u, v], axis=1)
    uv[z <= 0] = np.nan
    return uv, z


def project_to_pixels(camera: PinholeCamera, points_camera_m: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The pixel each of (N, 3) camera-frame points projects to, rounded to the nearest.

    Returns ``pixels`` (N, 2) int64 (u, v), ``z_m`` (N,) depths and ``inside`` (N,) bool: the point
    is in front of the camera and its pixel in the image. ``pixels`` is 0 where ``inside`` is False.
    """
    uv, z = project(camera, points_camera_m)
    with np.errstate(invalid="ignore"):
        pixels = np.rint(uv)
        inside = (
            np.isfinite(pixels).all(axis=1)
            & (pixels[:, 0] >= 0)
            & (pixels[:, 0] < camera.width)
            & (pixels[:, 1] >= 0)
            & (pixels[:, 1] < camera.height)
        )
    return np.where(inside[:, None], pixels, 0).astype(np.int64), z, inside


def backproject(camera: PinholeCamera, uv: np.ndarray, depth_m: np.ndarray) -> np.ndarray:
    """Camera-frame points (N, 3) of pixels ``uv`` (N, 2) at z-depths ``depth_m`` (N,)."""
    uv = np.asarray(uv, dtype=np.float64)
    depth = np.asarray(depth_m, dtype=np.float64).reshape(-1)
    if uv.ndim != 2 or uv.shape[1] != 2:
        raise ValueError(f"uv: expected shape (N, 2), got {uv.shape}")
    if depth.shape[0] != uv.shape[0]:
        raise ValueError(f"depth_m: expected {uv.shape[0]} values to match uv, got {depth.shape[0]}")
    x = (uv[:, 0] - camera.cx) / camera.fx * depth
    y = (uv[:, 1] - camera.cy) / camera.fy * depth
    return np.stack([x, y, depth], axis=1)


def pixel_grid(camera: PinholeCamera) -> np.ndarray:
    """(H, W, 2) float array of every pixel's (u, v)."""
    v, u = np.mgrid[0 : camera.height, 0 : camera.width]
    return np.stack([u, v], axis=-1).astype(np.float64)


def depth_to_points(
    camera: PinholeCamera, depth_m: np.ndarray, mask: np.ndarray | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Back-project a depth image (H, W) in metres to camera-frame points.

    Only pixels with finite positive depth (and inside ``mask`` (H, W) bool, when given) are
    used. Returns ``points_camera_m`` (N, 3) and their pixel coordinates ``uv`` (N, 2) int.
    """
    depth = np.asarray(depth_m)
    if depth.shape != (camera.height, camera.width):
        raise ValueError(
            f"depth_m: expected shape ({camera.height}, {camera.width}) to match the camera, got {depth.shape}"
        )
    valid = np.isfinite(depth) & (depth > 0)
    if mask is not None:
        if mask.shape != depth.shape:
            raise ValueError(f"mask: expected shape {depth.shape}, got {mask.shape}")
        valid &= mask.astype(bool)
    v, u = np.nonzero(valid)
    uv = np.stack([u, v], axis=1)
    return backproject(camera, uv, depth[v, u]), uv


def camera_rays(camera: PinholeCamera) -> np.ndarray:
    """(H, W, 3) camera-frame ray directions with z = 1 through every pixel centre.

    A ray hit at parameter t is at z-depth t.
    """
    grid = pixel_grid(camera)
    x = (grid[..., 0] - camera.cx) / camera.fx
    y = (grid[..., 1] - camera.cy) / camera.fy
    return np.stack([x, y, np.ones_like(x)], axis=-1)
