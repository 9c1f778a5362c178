"""The final alignment: a local geometric refinement from a registration's pose.

Conventions: template vertices (M, 3) in the template frame with outward unit normals (M, 3),
observation points (N, 3) and their unit normals (N, 3) in the camera frame, metres; poses
``T_camera_template`` (4, 4). With ``cull_back_faces`` only the template vertices facing the camera
take part (the others cannot be in a single view, but would link to clutter or to the near side).

Methods (``REFINE_METHODS``, :func:`refine` picks by ``cfg.refine.method``):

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
from shoepose.geometry.transforms import rotate_vectors, scale_about, transform_points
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
        facing = facing_camera(transform_points(T_init, points_template_m), rotate_vectors(T_init, normals_template))
        points_template_m = points_template_m[facing]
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
    scale_init: np.ndarray,
    sigma_init_m: float,
    iterations: int,
    cfg: RegistrationConfig,
) -> list[tuple[np.ndarray, float] | None]:
    """For each start ``T_init`` (P, 4, 4) at ``scale_init`` (P,), ``T_camera_template`` (4, 4) and the
    template's scale about ``centre_template_m`` (3,) refined by at most ``iterations`` EM iterations
    of multi-link on geometry alone from ``sigma_init_m`` metres (module docstring), the starts side
    by side; the other multi-link settings, the scale range too, are ``cfg``'s. None for a start
    from which no vertex has an observation point within the kernel."""
    if sigma_init_m < cfg.multilink.sigma_min_m or iterations < 1:
        expected = f"sigma_init_m >= sigma_min_m = {cfg.multilink.sigma_min_m} and iterations >= 1"
        raise ValueError(f"expected {expected}, got {sigma_init_m} and {iterations}")
    geometry_alone = dataclasses.replace(
        cfg.multilink, sigma_descriptor=np.inf, sigma_init_m=sigma_init_m, iterations=iterations
    )
    geometric = dataclasses.replace(cfg, multilink=geometry_alone)
    no_descriptors_template, no_descriptors_camera = (
        np.zeros((len(points_template_m), 1)),
        np.zeros((len(points_camera_m), 1)),
    )
    runs = multilink(
        points_template_m, normals_template, no_descriptors_template, points_camera_m, no_descriptors_camera,
        T_init, geometric, np.random.default_rng(0), centre_template_m, scale_init,
    )  # fmt: skip
    return [None if run is None else (run[0], run[2]) for run in runs]


def refine(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    centre_template_m: np.ndarray,
    points_camera_m: np.ndarray,
    normals_camera: np.ndarray,
    poses: list[tuple[np.ndarray, float]],
    cfg: RegistrationConfig,
) -> list[tuple[np.ndarray, float] | None]:
    """Each of ``poses``, ``(T_camera_template (4, 4), scale)`` with the template's scale about
    ``centre_template_m`` (3,), refined by ``cfg.refine.method`` (one of ``REFINE_METHODS``) with its
    settings of ``cfg.refine`` (``max_distance_m`` or ``sigma_init_m``, ``iterations``);
    ICP keeps the scale. None where geometric FilterReg's kernel reaches no observation point."""
    if cfg.refine.method not in REFINE_METHODS:
        raise ValueError(f"refine.method: expected one of {', '.join(REFINE_METHODS)}, got {cfg.refine.method!r}")
    if not poses:
        return []
    if cfg.refine.method == "icp":
        return [
            (point_to_plane_icp(
                scale_about(points_template_m, centre_template_m, scale), normals_template, points_camera_m,
                normals_camera, T, cfg.refine.max_distance_m, cfg.refine.iterations, cfg.cull_back_faces,
            ), scale)
            for T, scale in poses
        ]  # fmt: skip
    return geometric_filterreg(
        points_template_m, normals_template, centre_template_m, points_camera_m,
        np.stack([T for T, _ in poses]), np.array([scale for _, scale in poses]),
        cfg.refine.sigma_init_m, cfg.refine.iterations, cfg,
    )  # fmt: skip
