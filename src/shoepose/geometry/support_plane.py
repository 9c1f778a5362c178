"""The support plane of an RGB-D frame: the table or floor the objects rest on.

Conventions: the OpenCV camera frame and metres (:mod:`shoepose.geometry.camera`); depth is z-depth
in metres, 0 or NaN where the sensor gave none. A plane is (n, d) with unit normal n (3,) and offset
d (metres): the points p with n . p + d = 0.

The support plane is taken to be the frame's dominant plane: the plane that RANSAC (Open3D's
``segment_plane``, 3-point samples) finds holding the most valid pixels of a seeded random sample of
at most :data:`FIT_POINTS`, refitted to its inliers. A frame whose dominant plane holds fewer than a
given fraction of its valid pixels has no support plane (a close-up of an object, a cluttered shelf):
nothing is removed.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from shoepose.geometry.camera import PinholeCamera, depth_to_points

FIT_POINTS = 5000  # the sample RANSAC fits to: the plane's pixels are classified at full resolution
RANSAC_ITERATIONS = 1000  # at a 0.2 inlier fraction 1 sample in 125 is all inliers: 1000 miss with p = 3e-4


def dominant_plane(points_camera_m: np.ndarray, distance_m: float, seed: int) -> tuple[np.ndarray, float, np.ndarray]:
    """The plane (n (3,), d metres) holding the most of ``points_camera_m`` (N, 3) within ``distance_m``,
    and which of them it holds ((N,) bool). RANSAC on a sample drawn with ``seed`` (module docstring)."""
    points = np.asarray(points_camera_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 3:
        raise ValueError(f"points_camera_m: expected shape (N, 3) with N >= 3, got {points.shape}")
    if not distance_m > 0:
        raise ValueError(f"distance_m: expected a distance > 0, got {distance_m}")
    rng = np.random.default_rng(seed)
    sample = points[rng.choice(len(points), FIT_POINTS, replace=False)] if len(points) > FIT_POINTS else points
    o3d.utility.random.seed(seed)
    plane, _ = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(sample)).segment_plane(
        distance_threshold=distance_m, ransac_n=3, num_iterations=RANSAC_ITERATIONS
    )
    normal, offset = np.asarray(plane[:3]), float(plane[3])
    scale = np.linalg.norm(normal)
    normal, offset = normal / scale, offset / scale
    return normal, offset, np.abs(points @ normal + offset) < distance_m


def support_plane_pixels(
    camera: PinholeCamera, depth_m: np.ndarray, distance_m: float, min_fraction: float, seed: int
) -> np.ndarray:
    """(H, W) bool: the pixels of ``depth_m`` (H, W) metres whose points lie within ``distance_m`` of the
    frame's support plane (module docstring); all False when its dominant plane holds fewer than
    ``min_fraction`` of the valid pixels, or fewer than 3 pixels are valid."""
    if not 0 <= min_fraction <= 1:
        raise ValueError(f"min_fraction: expected a fraction in [0, 1], got {min_fraction}")
    points, uv = depth_to_points(camera, depth_m)
    on_plane = np.zeros((camera.height, camera.width), dtype=bool)
    if len(points) < 3:
        return on_plane
    _, _, near = dominant_plane(points, distance_m, seed)
    if near.mean() < min_fraction:
        return on_plane
    on_plane[uv[near, 1], uv[near, 0]] = True
    return on_plane
