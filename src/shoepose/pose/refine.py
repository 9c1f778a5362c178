"""The final alignment: local point-to-plane ICP from a registration's pose (Open3D).

Conventions: template vertices (M, 3) in the template frame, observation points (N, 3) and their
unit normals (N, 3) in the camera frame, metres; poses ``T_camera_template`` (4, 4). With
``cull_back_faces`` only the template vertices facing the camera at the initial pose take part (the
others cannot be in a single view, but would link to clutter or to the near side). Each ICP
iteration links every template vertex to its nearest observation point when that is within
``max_distance_m`` and minimises the sum of squared distances to the observation points' tangent
planes; it stops when fitness and inlier RMSE change by less than ``_RELATIVE_CHANGE`` (Open3D's
default) or after ``iterations`` iterations.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from shoepose.pose.observation import facing_camera

_RELATIVE_CHANGE = 1e-6
_POINT_TO_PLANE = o3d.pipelines.registration.TransformationEstimationPointToPlane()


def refine(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    points_camera_m: np.ndarray,
    normals_camera: np.ndarray,
    T_init: np.ndarray,
    max_distance_m: float,
    iterations: int,
    cull_back_faces: bool,
) -> np.ndarray:
    """``T_camera_template`` (4, 4) refined from ``T_init`` (4, 4) by point-to-plane ICP (module docstring)."""
    if max_distance_m <= 0 or iterations < 1:
        raise ValueError(f"expected max_distance_m > 0 and iterations >= 1, got {max_distance_m} and {iterations}")
    T_init = np.asarray(T_init, dtype=np.float64)
    if cull_back_faces:
        points_template_m = points_template_m[facing_camera(T_init, points_template_m, normals_template)]
    source = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_template_m))
    target = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_camera_m))
    target.normals = o3d.utility.Vector3dVector(normals_camera)
    criteria = o3d.pipelines.registration.ICPConvergenceCriteria(
        relative_fitness=_RELATIVE_CHANGE, relative_rmse=_RELATIVE_CHANGE, max_iteration=iterations
    )
    result = o3d.pipelines.registration.registration_icp(
        source, target, max_distance_m, T_init, _POINT_TO_PLANE, criteria
    )
    return np.array(result.transformation)
