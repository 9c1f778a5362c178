"""Multi-view depth consistency: how well one view's depth, carried by the poses, predicts another's.

Each pixel of view A with a depth reading is back-projected to a 3-D point, moved into view B's
camera frame with ``T_camera_b_world @ T_world_camera_a``, and projected into B (pixel centres at
integer coordinates). Where the four pixels around the projection are inside B's image and all have
a depth reading, one sample is ``|z of the point in B - B's depth|`` in metres, B's depth
interpolated bilinearly between those four pixels (so that a slanted surface does not show up as
an error of up to half a pixel's depth change).

Occlusion rule: none is applied. A point of A that B sees behind a nearer surface, or one that lands
on a depth edge, gives a large difference and is kept, so summarise the samples with robust
statistics (median, percentiles), not the mean or the maximum.
"""

from __future__ import annotations

import numpy as np

from shoepose.geometry.camera import PinholeCamera, depth_to_points, project
from shoepose.geometry.transforms import invert_transform, transform_points


def reprojection_depth_error(
    camera_a: PinholeCamera,
    depth_a_m: np.ndarray,
    T_world_camera_a: np.ndarray,
    camera_b: PinholeCamera,
    depth_b_m: np.ndarray,
    T_world_camera_b: np.ndarray,
) -> np.ndarray:
    """(N,) float64 absolute depth differences in metres, one per pixel of A that lands on a valid
    pixel of B; depths are (H, W) metres with 0 (or NaN) = no reading, poses (4, 4)."""
    depth_b = np.asarray(depth_b_m, dtype=np.float64)
    if depth_b.shape != (camera_b.height, camera_b.width):
        raise ValueError(f"depth_b_m: expected shape ({camera_b.height}, {camera_b.width}), got {depth_b.shape}")
    points_a, _ = depth_to_points(camera_a, depth_a_m)
    points_b = transform_points(invert_transform(T_world_camera_b) @ T_world_camera_a, points_a)
    uv, z = project(camera_b, points_b)
    in_front = z > 0
    uv, z = uv[in_front], z[in_front]
    u0 = np.floor(uv[:, 0]).astype(np.int64)
    v0 = np.floor(uv[:, 1]).astype(np.int64)
    inside = (u0 >= 0) & (u0 + 1 < camera_b.width) & (v0 >= 0) & (v0 + 1 < camera_b.height)
    u0, v0, uv, z = u0[inside], v0[inside], uv[inside], z[inside]
    du, dv = uv[:, 0] - u0, uv[:, 1] - v0
    corners = np.stack([depth_b[v0, u0], depth_b[v0, u0 + 1], depth_b[v0 + 1, u0], depth_b[v0 + 1, u0 + 1]], axis=1)
    weights = np.stack([(1 - du) * (1 - dv), du * (1 - dv), (1 - du) * dv, du * dv], axis=1)
    valid = np.all(np.isfinite(corners) & (corners > 0), axis=1)
    measured = np.sum(corners[valid] * weights[valid], axis=1)
    return np.abs(z[valid] - measured)
