"""The M-step of multi-link EM: the pose from the E-step's targets and weights, then the kernel's variance.

FilterReg's M-step (Gao and Tedrake, CVPR 2019): weighted Kabsch in closed form, or one
point-to-plane Gauss-Newton step (optionally with the template's scale as a seventh unknown); then
FilterReg's closed-form variance at the new pose.

Conventions: template vertices ``v_i`` (M, 3) in the template frame; posed vertices ``p_i``, their
rotated normals ``n_i`` and targets ``u_i`` (M, 3), or K independent problems (K, M, 3), in the
camera frame; metres. Poses are ``T_camera_template`` (4, 4); Gauss-Newton steps are twists
``xi = (omega, v)`` (:mod:`shoepose.geometry.twist`) of a left perturbation ``T <- exp(xi) @ T``.
"""

from __future__ import annotations

import numba
import numpy as np

from shoepose.pose.kernel_sums import KernelSums


def weighted_kabsch(points_template_m: np.ndarray, targets_camera_m: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``T_camera_template`` (..., 4, 4) minimising ``sum_i w_i |T v_i - u_i|^2`` over rigid transforms.

    Points (..., M, 3) and targets (..., M, 3) metres, weights (..., M) >= 0 with a positive sum;
    leading dimensions are independent problems (Umeyama's closed form without scale: SVD of the
    weighted cross-covariance, reflection removed).
    """
    w = weights / weights.sum(axis=-1, keepdims=True)
    centre_template = (w[..., None, :] @ points_template_m)[..., 0, :]
    centre_camera = (w[..., None, :] @ targets_camera_m)[..., 0, :]
    H = np.swapaxes(points_template_m - centre_template[..., None, :], -1, -2) @ (
        w[..., None] * (targets_camera_m - centre_camera[..., None, :])
    )
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    sign = np.sign(np.linalg.det(V @ Ut))
    D = np.zeros_like(H)
    D[..., 0, 0], D[..., 1, 1], D[..., 2, 2] = 1.0, 1.0, np.where(sign == 0.0, 1.0, sign)
    R = V @ D @ Ut
    T = np.zeros((*H.shape[:-2], 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = centre_camera - (R @ centre_template[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def point_to_plane_step(
    points_camera_m: np.ndarray,
    normals_camera: np.ndarray,
    targets_camera_m: np.ndarray,
    weights: np.ndarray,
    point_weight: float,
    scale_lever_m: np.ndarray | None = None,
) -> np.ndarray:
    """The Gauss-Newton twist (6,) or (K, 6) for ``sum_i w_i ((n_i . r_i)^2 + point_weight |r_i|^2)`` at
    ``xi = 0``, ``r_i = exp(xi) p_i - u_i``; with ``scale_lever_m``, the twist and the change of log scale
    (7,) or (K, 7).

    The template's vertices at the current pose ``p_i`` and their normals there ``n_i``, the targets
    ``u_i`` (each (M, 3) or (K, M, 3), camera frame, metres) and the weights (M,) or (K, M): K independent
    problems. A plane residual's Jacobian is the row ``[p_i x n_i, n_i]`` and a point residual's the
    rows ``[-hat(p_i), I]``. The point-to-point term keeps the descriptors' pull along the surface,
    which the plane term alone ignores (it slides on a view of few planes). ``scale_lever_m`` (as the
    points): ``dp_i / d log s``, the vertex's offset from the scaling centre rotated into the camera
    frame, when the template's scale is a seventh unknown (:mod:`shoepose.pose.multilink`, "Scale"):
    a seventh column of both Jacobians. Least squares, so a degenerate set gets the minimum-norm step.
    """
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.ndim not in (1, 2) or np.shape(points_camera_m) != (*weights.shape, 3):
        raise ValueError(f"points_camera_m: expected shape {(*weights.shape, 3)} to match weights, "
                         f"got {np.shape(points_camera_m)}")  # fmt: skip
    K, M = (1, *weights.shape) if weights.ndim == 1 else weights.shape

    def stacked(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.reshape(array, (K, M, 3)), dtype=np.float64)

    steps = _point_to_plane_steps(
        stacked(points_camera_m), stacked(normals_camera), stacked(targets_camera_m), weights.reshape(K, M),
        float(point_weight), None if scale_lever_m is None else stacked(scale_lever_m),
    )  # fmt: skip
    return steps[0] if weights.ndim == 1 else steps


@numba.njit(cache=True)
def _point_to_plane_steps(p, n, targets, w, point_weight, lever):
    """The steps (K, U) of :func:`point_to_plane_step`'s K problems: posed vertices p, rotated normals n
    and targets (K, M, 3) metres, weights w (K, M), the point term's weight, and the scale levers
    (K, M, 3) or None; U = 6 unknowns, 7 with the levers (compiled: numpy's calls on the small
    stacks of one EM iteration cost far more than the arithmetic).

    Each vertex of positive weight adds ``w_i (J_plane^T J_plane + point_weight J_point^T J_point)``
    to ``A`` and ``w_i (J_plane^T (n_i . r_i) + point_weight J_point^T r_i)`` to ``b``. ``A`` is
    symmetric positive semi-definite: the step ``-A^+ b`` takes its pseudo-inverse from the
    eigendecomposition, eigenvalues below numpy.linalg.lstsq's cut-off (eps x U x the largest) dropped.
    """
    K, M = w.shape
    U = 6 if lever is None else 7
    A, b, steps = np.zeros((K, U, U)), np.zeros((K, U)), np.zeros((K, U))
    J_plane, J_point, r = np.zeros(U), np.zeros((3, U)), np.zeros(3)
    for k in range(K):
        for i in range(M):
            weight = w[k, i]
            if weight == 0.0:
                continue
            px, py, pz = p[k, i, 0], p[k, i, 1], p[k, i, 2]
            nx, ny, nz = n[k, i, 0], n[k, i, 1], n[k, i, 2]
            for c in range(3):
                r[c] = p[k, i, c] - targets[k, i, c]
            J_plane[0], J_plane[1], J_plane[2] = py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx
            J_plane[3], J_plane[4], J_plane[5] = nx, ny, nz
            # [-hat(p), I]: rows x, y, z
            J_point[0, 0], J_point[0, 1], J_point[0, 2], J_point[0, 3] = 0.0, pz, -py, 1.0
            J_point[1, 0], J_point[1, 1], J_point[1, 2], J_point[1, 4] = -pz, 0.0, px, 1.0
            J_point[2, 0], J_point[2, 1], J_point[2, 2], J_point[2, 5] = py, -px, 0.0, 1.0
            if lever is not None:
                J_plane[6] = nx * lever[k, i, 0] + ny * lever[k, i, 1] + nz * lever[k, i, 2]
                for c in range(3):
                    J_point[c, 6] = lever[k, i, c]
            r_plane = nx * r[0] + ny * r[1] + nz * r[2]
            for a in range(U):
                b[k, a] += weight * (
                    J_plane[a] * r_plane
                    + point_weight * (J_point[0, a] * r[0] + J_point[1, a] * r[1] + J_point[2, a] * r[2])
                )
                for c in range(a, U):
                    A[k, a, c] += weight * (
                        J_plane[a] * J_plane[c]
                        + point_weight
                        * (
                            J_point[0, a] * J_point[0, c]
                            + J_point[1, a] * J_point[1, c]
                            + J_point[2, a] * J_point[2, c]
                        )
                    )
        for a in range(U):
            for c in range(a):
                A[k, a, c] = A[k, c, a]
        eigenvalues, V = np.linalg.eigh(A[k])
        cut = np.finfo(np.float64).eps * U * eigenvalues[U - 1]
        for e in range(U):
            if eigenvalues[e] > cut:
                along = 0.0
                for a in range(U):
                    along += V[a, e] * b[k, a]
                for a in range(U):
                    steps[k, a] -= V[a, e] * along / eigenvalues[e]
    return steps


def variance_m2(posed_m: np.ndarray, sums: KernelSums, outlier_constant: np.ndarray) -> np.ndarray:
    """FilterReg's closed-form sigma^2 (K,) m^2 of the links ``sums`` (K, M, ...) with the K templates
    posed at (K, M, 3) metres, c (K,):
    ``sigma^2 = sum_i sum_j K_ij |p_i - u_j|^2 / (m0_i + c) / (3 sum_i lambda_i)``, with the inlier
    weights ``lambda_i = m0_i / (m0_i + c)``."""
    m0, c = sums.m0, outlier_constant[:, None]
    # sum_j K_ij |p_i - u_j|^2 = m0_i |p_i|^2 - 2 p_i . m1_i + m2_i
    spread = (
        m0 * np.einsum("kmi,kmi->km", posed_m, posed_m) - 2.0 * np.einsum("kmi,kmi->km", posed_m, sums.m1) + sums.m2
    )
    inlier_mass = (m0 / (m0 + c)).sum(axis=1)
    return (np.maximum(spread, 0.0) / (m0 + c)).sum(axis=1) / (3.0 * inlier_mass)
