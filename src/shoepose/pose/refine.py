"""The final alignment: a local geometric refinement from a registration's pose.

Conventions: template vertices (M, 3) in the template frame with outward unit normals (M, 3),
observation points (N, 3) and their unit normals (N, 3) in the camera frame, metres; poses
``T_camera_template`` (4, 4). With ``cull_back_faces`` only the template vertices facing the camera
take part (the others cannot be in a single view, but would link to clutter or to the near side).

Methods (``REFINE_METHODS``, :func:`refine` picks by ``cfg.refine_method``):

- ``"icp"`` (:func:`point_to_plane_icp`, Open3D): each iteration links every template vertex facing
  the camera at the initial pose to its nearest observation point when that is within
  ``max_distance_m`` and minimises the sum of squared distances to the observation points' tangent
  planes; it stops when fitness and inlier RMSE change by less than ``_RELATIVE_CHANGE`` (Open3D's
  default) or after ``iterations`` iterations.
- ``"filterreg"`` (:func:`geometric_filterreg`): multi-link EM (:mod:`shoepose.pose.multilink`) on
  geometry alone, FilterReg's point-set registration: every observation point within the spatial
  kernel (from ``sigma_init_m``, updated in closed form) pulls a vertex, whatever its descriptor,
  with the outlier term and the M-step of ``cfg``; the vertices facing the camera are re-chosen at
  every pose. A soft, shrinking kernel rather than ICP's hard nearest neighbour: it slides less
  on a template whose shape is not quite the instance's.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import open3d as o3d

from shoepose.config import REFINE_METHODS, RegistrationConfig
from shoepose.geometry.transforms import scale_about
from shoepose.pose.multilink import multilink
from shoepose.pose.observation import facing_camera

_RELATIVE_CHANGE = 1e-6
_POINT_TO_PLANE = o3d.pipelines.registration.TransformationEstimationPointToPlane()


def point_to_plane_icp(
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


def geometric_filterreg(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    centre_template_m: np.ndarray,
    points_camera_m: np.ndarray,
    T_init: np.ndarray,
    scale_init: float,
    sigma_init_m: float,
    iterations: int,
    cfg: RegistrationConfig,
) -> tuple[np.ndarray, float]:
    """``T_camera_template`` (4, 4) and the template's scale about ``centre_template_m`` (3,) refined
    from ``T_init`` (4, 4) and ``scale_init`` by at most ``iterations`` EM iterations of multi-link on
    geometry alone from ``sigma_init_m`` metres (module docstring); the other multi-link settings,
    the scale range too, are ``cfg``'s. Raises :class:`shoepose.pose.multilink.NoCorrespondences`
    when no vertex has an observation point within the kernel."""
    if sigma_init_m < cfg.sigma_min_m or iterations < 1:
        expected = f"sigma_init_m >= sigma_min_m = {cfg.sigma_min_m} and iterations >= 1"
        raise ValueError(f"expected {expected}, got {sigma_init_m} and {iterations}")
    geometric = dataclasses.replace(cfg, sigma_descriptor=np.inf, sigma_init_m=sigma_init_m, multilink_iterations=iterations)
    no_descriptors_template, no_descriptors_camera = np.zeros((len(points_template_m), 1)), np.zeros((len(points_camera_m), 1))
    [(T, _, scale)] = multilink(
        points_template_m, normals_template, no_descriptors_template, points_camera_m, no_descriptors_camera,
        T_init, geometric, np.random.default_rng(0), centre_template_m, scale_init,
    )  # fmt: skip
    return T, scale


def refine(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    centre_template_m: np.ndarray,
    points_camera_m: np.ndarray,
    normals_camera: np.ndarray,
    T_init: np.ndarray,
    scale: float,
    cfg: RegistrationConfig,
) -> tuple[np.ndarray, float]:
    """``T_init`` (4, 4) and the template's ``scale`` about ``centre_template_m`` (3,) refined by
    ``cfg.refine_method`` (one of ``REFINE_METHODS``) with its settings of ``cfg``
    (``refine_max_distance_m`` or ``refine_sigma_init_m``, ``refine_iterations``); ICP keeps the scale."""
    if cfg.refine_method not in REFINE_METHODS:
        raise ValueError(f"refine_method: expected one of {', '.join(REFINE_METHODS)}, got {cfg.refine_method!r}")
    if cfg.refine_method == "icp":
        T = point_to_plane_icp(
            scale_about(points_template_m, centre_template_m, scale), normals_template, points_camera_m, normals_camera,
            T_init, cfg.refine_max_distance_m, cfg.refine_iterations, cfg.cull_back_faces,
        )  # fmt: skip
        return T, scale
    return geometric_filterreg(
        points_template_m, normals_template, centre_template_m, points_camera_m, T_init, scale,
        cfg.refine_sigma_init_m, cfg.refine_iterations, cfg,
    )  # fmt: skip
