"""The observation of one instance: its masked depth as camera-frame points with descriptors and normals.

Conventions: the OpenCV camera frame and metres (:mod:`shoepose.geometry.camera`); depth is z-depth
in metres, 0 or NaN where the sensor gave none. A descriptor image (H, W, D) holds the D-dimensional
dense descriptor of every pixel (the DON output, float). Normals are unit vectors in the camera frame,
oriented towards the camera centre (the side the sensor saw).

Processing order: the frame's support plane (the table) taken out of its depth, once per frame
(:func:`without_support_plane`) -> pixels inside the mask with valid depth -> voxel down-sampling
(points and descriptors averaged per voxel) -> statistical outlier removal -> normals (Open3D, k
nearest neighbours). An instance left with fewer than ``min_points`` points at any step is returned with
``status = "too_few_points"`` and its normals not estimated (NaN); it is a result, not an error.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import open3d as o3d

from shoepose.config import RegistrationConfig
from shoepose.geometry.camera import PinholeCamera, depth_to_points
from shoepose.geometry.support_plane import support_plane_pixels

STATUSES = ("ok", "too_few_points")


@dataclass(frozen=True)
class Observation:
    """One instance's points, in the camera frame.

    points_camera_m: (N, 3) float64, metres.
    descriptors: (N, D) float64, the descriptor of each point.
    normals_camera: (N, 3) float64 unit vectors towards the camera; NaN when status is not "ok".
    status: "ok", or "too_few_points" when fewer than the required points remained.
    """

    points_camera_m: np.ndarray
    descriptors: np.ndarray
    normals_camera: np.ndarray
    status: str

    def __post_init__(self) -> None:
        n = len(self.points_camera_m)
        if self.points_camera_m.ndim != 2 or self.points_camera_m.shape[1] != 3:
            raise ValueError(f"points_camera_m: expected shape (N, 3), got {self.points_camera_m.shape}")
        if self.descriptors.ndim != 2 or len(self.descriptors) != n:
            raise ValueError(
                f"descriptors: expected shape ({n}, D) to match points_camera_m, got {self.descriptors.shape}"
            )
        if self.normals_camera.shape != (n, 3):
            raise ValueError(
                f"normals_camera: expected shape ({n}, 3) to match points_camera_m, got {self.normals_camera.shape}"
            )
        if self.status not in STATUSES:
            raise ValueError(f"status: expected one of {', '.join(STATUSES)}, got {self.status!r}")


def voxel_average(points_m: np.ndarray, descriptors: np.ndarray, voxel_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """One point per occupied voxel of the grid of ``voxel_size_m`` metres (axis-aligned, origin 0):
    the mean of its points (N, 3) and the mean of their descriptors (N, D); voxels in lexicographic order."""
    if voxel_size_m <= 0:
        raise ValueError(f"voxel_size_m: expected a size > 0, got {voxel_size_m}")
    keys = np.floor(points_m / voxel_size_m).astype(np.int64)
    _, voxel_of_point, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    voxel_of_point = voxel_of_point.reshape(-1)

    def mean(values: np.ndarray) -> np.ndarray:
        columns = [np.bincount(voxel_of_point, values[:, c], len(counts)) for c in range(values.shape[1])]
        return np.stack(columns, axis=1) / counts[:, None]

    return mean(points_m), mean(descriptors)


def _too_few(points_m: np.ndarray, descriptors: np.ndarray) -> Observation:
    return Observation(points_m, descriptors, np.full_like(points_m, np.nan), "too_few_points")


def observation_from_points(
    points_camera_m: np.ndarray,
    descriptors: np.ndarray,
    voxel_size_m: float,
    outlier_neighbours: int,
    outlier_std_ratio: float,
    normal_neighbours: int,
    min_points: int,
) -> Observation:
    """The :class:`Observation` of camera-frame points (N, 3) metres with descriptors (N, D).

    ``voxel_size_m`` > 0: voxel down-sampling (:func:`voxel_average`); 0 keeps every point.
    ``outlier_neighbours`` > 0: Open3D's statistical outlier removal drops points whose mean distance
    to that many neighbours exceeds the cloud's mean by ``outlier_std_ratio`` standard deviations;
    0 keeps them. Normals from the ``normal_neighbours`` nearest points, oriented towards the camera.
    """
    points = np.asarray(points_camera_m, dtype=np.float64)
    features = np.asarray(descriptors, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_camera_m: expected shape (N, 3), got {points.shape}")
    if features.ndim != 2 or len(features) != len(points):
        raise ValueError(
            f"descriptors: expected shape ({len(points)}, D) to match points_camera_m, got {features.shape}"
        )
    if voxel_size_m < 0 or outlier_neighbours < 0 or normal_neighbours < 3 or min_points < 1:
        raise ValueError(
            "expected voxel_size_m >= 0, outlier_neighbours >= 0, normal_neighbours >= 3 and min_points >= 1, got "
            f"{voxel_size_m}, {outlier_neighbours}, {normal_neighbours} and {min_points}"
        )
    if voxel_size_m > 0 and len(points):
        points, features = voxel_average(points, features, voxel_size_m)
    if len(points) < min_points:
        return _too_few(points, features)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if outlier_neighbours > 0:
        cloud, kept = cloud.remove_statistical_outlier(nb_neighbors=outlier_neighbours, std_ratio=outlier_std_ratio)
        points, features = points[kept], features[kept]
        if len(points) < min_points:
            return _too_few(points, features)
    cloud.estimate_normals(o3d.geometry.KDTreeSearchParamKNN(knn=normal_neighbours))
    cloud.orient_normals_towards_camera_location(np.zeros(3))
    return Observation(points, features, np.array(cloud.normals), "ok")


def build_observation(
    camera: PinholeCamera,
    depth_m: np.ndarray,
    mask: np.ndarray,
    descriptor_image: np.ndarray,
    voxel_size_m: float,
    outlier_neighbours: int,
    outlier_std_ratio: float,
    normal_neighbours: int,
    min_points: int,
) -> Observation:
    """The :class:`Observation` of the pixels of ``mask`` (H, W) bool with a valid ``depth_m`` (H, W),
    float metres (0 or NaN: no reading), each with its descriptor from ``descriptor_image`` (H, W, D),
    processed as :func:`observation_from_points` describes."""
    depth = np.asarray(depth_m)
    if depth.ndim != 2 or not np.issubdtype(depth.dtype, np.floating):
        raise ValueError(f"depth_m: expected a float (H, W) image in metres, got {depth.dtype} of shape {depth.shape}")
    mask = np.asarray(mask)
    if mask.dtype != np.bool_:
        raise ValueError(f"mask: expected dtype bool, got {mask.dtype}")
    if mask.shape != depth.shape:
        raise ValueError(f"mask: expected shape {depth.shape} to match depth_m, got {mask.shape}")
    descriptor_image = np.asarray(descriptor_image)
    if descriptor_image.ndim != 3 or descriptor_image.shape[:2] != depth.shape:
        raise ValueError(
            f"descriptor_image: expected shape ({depth.shape[0]}, {depth.shape[1]}, D) to match depth_m, "
            f"got {descriptor_image.shape}"
        )
    points_camera_m, uv = depth_to_points(camera, depth, mask)
    descriptors = descriptor_image[uv[:, 1], uv[:, 0]].astype(np.float64)
    if not np.isfinite(descriptors).all():
        bad = int((~np.isfinite(descriptors)).any(axis=1).sum())
        raise ValueError(f"descriptor_image: non-finite descriptors at {bad} masked pixels with depth")
    return observation_from_points(
        points_camera_m, descriptors, voxel_size_m, outlier_neighbours, outlier_std_ratio, normal_neighbours, min_points
    )


def without_support_plane(camera: PinholeCamera, depth_m: np.ndarray, cfg: RegistrationConfig) -> np.ndarray:
    """``depth_m`` (H, W) metres with the pixels within ``cfg.observation.support_plane_distance_m`` of the frame's
    support plane (:func:`~shoepose.geometry.support_plane.support_plane_pixels`, at least
    ``cfg.observation.support_plane_min_fraction`` of the valid pixels) set to 0, no reading: a copy, or
    ``depth_m`` itself when the distance is 0."""
    if cfg.observation.support_plane_distance_m == 0:
        return depth_m
    on_plane = support_plane_pixels(
        camera, depth_m, cfg.observation.support_plane_distance_m, cfg.observation.support_plane_min_fraction, cfg.seed
    )
    return np.where(on_plane, 0.0, depth_m).astype(np.asarray(depth_m).dtype, copy=False)


def observe(
    camera: PinholeCamera, depth_m: np.ndarray, mask: np.ndarray, descriptor_image: np.ndarray, cfg: RegistrationConfig
) -> Observation:
    """:func:`build_observation` with the observation settings of ``cfg`` (``cfg.observation``)."""
    settings = cfg.observation
    return build_observation(
        camera,
        depth_m,
        mask,
        descriptor_image,
        settings.voxel_size_m,
        settings.outlier_neighbours,
        settings.outlier_std_ratio,
        settings.normal_neighbours,
        settings.min_points,
    )


def facing_camera(points_camera_m: np.ndarray, normals_camera: np.ndarray) -> np.ndarray:
    """(...) bool: which posed template vertices (..., 3), camera frame, metres, with their outward
    unit normals rotated into the camera frame (..., 3), face the camera (at the camera-frame
    origin); only those can be observed."""
    return np.einsum("...i,...i->...", normals_camera, points_camera_m) < 0.0
