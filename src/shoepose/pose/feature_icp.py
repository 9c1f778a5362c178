"""Feature ICP, the report's baseline: descriptor nearest neighbours, then Gauss-Newton on the twist.

Conventions: template points ``v_i`` (M, 3) in the template frame, observation points ``u_j`` (N, 3)
in the camera frame, metres; the pose is ``T_camera_template`` (4, 4). Pose updates are left
perturbations ``T <- exp(xi) @ T`` with the twist ``xi = (omega, v)`` of :mod:`shoepose.geometry.twist`.

Our reading of the report's eq. (1): every template vertex i is matched once, to the observation
point whose descriptor is nearest to its own (Euclidean, a KD-tree); these correspondences do not
depend on the pose, so ``min_T sum_i |T v_i - u_i|^2`` is a fixed-correspondence least-squares
problem, and "iterated" means the Gauss-Newton iterations on it, started from the identity rotation
with the centroids aligned, until the update is tiny. There is no geometric re-association: that is
the local refinement's job (:mod:`shoepose.pose.refine`), run afterwards as in the report's Fig. 12.
Gauss-Newton converges to the Kabsch solution of these correspondences, quadratically when they are
right and only linearly when many are wrong (its curvature model ignores the large residuals): on
the benchmark's instances 30 iterations end within 1.5 deg of that optimum.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from shoepose.geometry.transforms import make_transform, transform_points
from shoepose.geometry.twist import cross, hat, twist_to_transform


def descriptor_nearest_neighbours(
    descriptors_template: np.ndarray, descriptors_camera: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """For each template descriptor (M, D), the index (M,) of the nearest observation descriptor
    (N, D) and the Euclidean distance (M,) to it, in descriptor units."""
    distances, indices = cKDTree(descriptors_camera).query(descriptors_template)
    return indices, distances


def point_to_point_cost(
    T_camera_template: np.ndarray, points_template_m: np.ndarray, targets_camera_m: np.ndarray
) -> float:
    """``sum_i |T v_i - u_i|^2`` in m^2 for template points (M, 3) and their targets (M, 3)."""
    residuals = transform_points(T_camera_template, points_template_m) - targets_camera_m
    return float(np.einsum("ij,ij->", residuals, residuals))


def point_to_point_normal_equations(
    points_camera_m: np.ndarray, residuals_m: np.ndarray, weights: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """``(A, b)`` (..., 6, 6) and (..., 6) of the Gauss-Newton system ``A xi = -b`` for
    ``sum_i w_i |exp(xi) p_i - u_i|^2``.

    ``p_i`` (..., M, 3) are the template vertices at the current pose, ``r_i = p_i - u_i`` (..., M, 3)
    their residuals, ``w_i`` (..., M) the weights; leading dimensions are independent problems. The
    Jacobian of ``exp(xi) p_i - u_i`` at xi = 0 is ``[-hat(p_i), I]`` (3, 6), so
    ``A = sum_i w_i [[|p_i|^2 I - p_i p_i^T, hat(p_i)], [-hat(p_i), I]]`` and ``b = sum_i w_i [p_i x r_i, r_i]``.
    """
    p, r, w = points_camera_m, residuals_m, weights
    wp = w[..., None] * p
    A = np.zeros((*w.shape[:-1], 6, 6))
    A[..., :3, :3] = (w * np.einsum("...ij,...ij->...i", p, p)).sum(axis=-1)[..., None, None] * np.eye(3) - (
        np.swapaxes(p, -1, -2) @ wp
    )
    A[..., :3, 3:] = hat(wp.sum(axis=-2))
    A[..., 3:, :3] = -A[..., :3, 3:]
    A[..., 3:, 3:] = w.sum(axis=-1)[..., None, None] * np.eye(3)
    return A, np.concatenate([cross(wp, r).sum(axis=-2), (w[..., None, :] @ r)[..., 0, :]], axis=-1)


def point_to_point_step(
    T_camera_template: np.ndarray, points_template_m: np.ndarray, targets_camera_m: np.ndarray
) -> np.ndarray:
    """The Gauss-Newton twist (6,) for ``sum_i |exp(xi) T v_i - u_i|^2`` at ``xi = 0``, template
    vertices (M, 3) and targets (M, 3); least squares, so a degenerate set (e.g. collinear points)
    gets the minimum-norm step."""
    p = transform_points(T_camera_template, points_template_m)
    A, b = point_to_point_normal_equations(p, p - targets_camera_m, np.ones(len(p)))
    return np.linalg.lstsq(A, -b, rcond=None)[0]


def feature_icp(
    points_template_m: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    T_init: np.ndarray | None,
    max_iterations: int,
    tolerance: float,
) -> tuple[np.ndarray, int]:
    """``T_camera_template`` (4, 4) by feature ICP and the number of Gauss-Newton iterations run.

    Template points (M, 3) metres with descriptors (M, D); observation points (N, 3) with (N, D).
    Starts from ``T_init`` (4, 4) when given, else from the identity rotation with the template's
    centroid moved onto its targets' centroid. Stops when the update twist's norm (radians and
    metres together) falls below ``tolerance``, or after ``max_iterations`` iterations.
    """
    nearest, _ = descriptor_nearest_neighbours(descriptors_template, descriptors_camera)
    targets = points_camera_m[nearest]
    if T_init is None:
        T = make_transform(np.eye(3), targets.mean(axis=0) - points_template_m.mean(axis=0))
    else:
        T = np.asarray(T_init, dtype=np.float64)
    for iteration in range(1, max_iterations + 1):
        xi = point_to_point_step(T, points_template_m, targets)
        T = twist_to_transform(xi) @ T
        if np.linalg.norm(xi) < tolerance:
            return T, iteration
    return T, max_iterations
