"""Whether a detection is the class's size: its mask's extent in the frame's depth against the class template's length.

A Mask R-CNN trained on synthetic shoes also fires on shoe-like things of another size (a white
chair seat a metre across, in the shoe-free living-room frames); the depth says how large the masked
thing is, and a shoe is never several times as long as the class template.

Conventions: the OpenCV camera frame and metres; depth is z-depth in metres, 0 or NaN where the
sensor gave none (the support plane already taken out, :func:`~shoepose.pose.observation.without_support_plane`,
so a mask spilling onto the table does not count the table). The *extent* of a set of points is
their span along their first principal axis between the ``EXTENT_PERCENTILES`` (robust to a few
stray pixels behind the object's edge, :func:`principal_extent_m`). The class *length* is the largest extent among the class
templates' points.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from shoepose.geometry.camera import PinholeCamera, depth_to_points

EXTENT_PERCENTILES = (2.0, 98.0)
MIN_POINTS = 20  # a mask with fewer depth readings has no extent (NaN): the registration reports it


def principal_extent_m(points_m: np.ndarray) -> float:
    """The span (metres) of ``points_m`` (N, 3) along their first principal axis, between the
    :data:`EXTENT_PERCENTILES`; NaN for fewer than :data:`MIN_POINTS` points. The axis is that of the
    points nearest their median (all but the farthest 2 %), so a few stray points do not turn it."""
    points_m = np.asarray(points_m, dtype=np.float64)
    if points_m.ndim != 2 or points_m.shape[1] != 3:
        raise ValueError(f"points_m: expected shape (N, 3), got {points_m.shape}")
    if len(points_m) < MIN_POINTS:
        return float("nan")
    centred = points_m - np.median(points_m, axis=0)
    distances = np.linalg.norm(centred, axis=1)
    core = centred[distances <= np.percentile(distances, EXTENT_PERCENTILES[1])]  # stray points would turn the axis
    axis = np.linalg.eigh(core.T @ core)[1][:, -1]  # the eigenvector of the largest eigenvalue
    low, high = np.percentile(centred @ axis, EXTENT_PERCENTILES)
    return float(high - low)


def mask_extent_m(camera: PinholeCamera, depth_m: np.ndarray, mask: np.ndarray) -> float:
    """:func:`principal_extent_m` of the points of ``mask`` (H, W) bool with a reading in ``depth_m``
    (H, W) metres; NaN when fewer than :data:`MIN_POINTS` pixels have one."""
    points_m, _ = depth_to_points(camera, depth_m, mask)
    return principal_extent_m(points_m)


def class_length_m(template_points_m: Sequence[np.ndarray]) -> float:
    """The class's length (metres): the largest :func:`principal_extent_m` of the templates' points,
    each (M_k, 3)."""
    if not len(template_points_m):
        raise ValueError("template_points_m: expected at least one template")
    return max(principal_extent_m(points) for points in template_points_m)


def check_sizes(
    camera: PinholeCamera, depth_m: np.ndarray, masks: Sequence[np.ndarray], max_extent_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """Which of ``masks`` (N of (H, W) bool) are the class's size in ``depth_m`` (H, W) metres.

    Returns ``keep`` (N,) bool, the masks whose :func:`mask_extent_m` is at most ``max_extent_m``
    (a NaN extent, too few readings, is kept for the registration to report), and the extents (N,)
    metres. ``max_extent_m`` 0: no check, every mask kept and nothing measured (extents NaN).
    """
    if max_extent_m < 0:
        raise ValueError(f"max_extent_m: expected 0 (no check) or a positive length, got {max_extent_m}")
    if max_extent_m == 0:
        return np.ones(len(masks), bool), np.full(len(masks), np.nan)
    extents = np.array([mask_extent_m(camera, depth_m, mask) for mask in masks], dtype=np.float64).reshape(-1)
    return ~(extents > max_extent_m), extents  # NaN > x is False
