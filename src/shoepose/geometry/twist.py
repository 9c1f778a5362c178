"""Twists: the exponential and logarithm maps between se(3) and SE(3).

Conventions (stated once for shoepose):

- A twist ``xi`` is a (6,) float64 vector ``(omega, v)``: ``omega`` (3,) the rotation vector in
  radians (axis times angle), ``v`` (3,) the translational part in metres. Its matrix is
  ``[[hat(omega), v], [0, 0]]`` with ``hat(w) @ x = w x x`` (cross product).
- ``twist_to_transform(xi)`` is the matrix exponential of that 4x4 matrix, a rigid transform
  (``shoepose.geometry.transforms`` conventions), for one twist or a stack of them;
  ``transform_to_twist`` is its inverse (of one transform) with the rotation angle in [0, pi].
  At exactly pi the axis sign is ambiguous; either one is returned.
- The translation of ``exp(xi)`` is ``V(omega) @ v``, not ``v``: ``V = I + (1 - cos a) / a^2 hat
  + (a - sin a) / a^3 hat^2`` with ``a = |omega|``.

Near a = 0 the coefficients of ``R`` and ``V`` (and of ``V^-1``) are replaced by their Taylor series;
near a = pi the logarithm reads the axis from the symmetric part of ``R``, where the antisymmetric
part (proportional to sin a) has lost its precision.
"""

from __future__ import annotations

import numba
import numpy as np

from shoepose.geometry.transforms import _check_shape

_SMALL_ANGLE_RAD = 1e-4  # below it: Taylor series (truncation error ~ a^4 / 5040, far below eps)


def hat(omega: np.ndarray) -> np.ndarray:
    """The skew-symmetric matrices (..., 3, 3) of the vectors ``omega`` (..., 3): ``hat(omega) @ x = omega x x``."""
    omega = np.asarray(omega, dtype=np.float64)
    if omega.ndim == 0 or omega.shape[-1] != 3:
        raise ValueError(f"omega: expected shape (..., 3), got {omega.shape}")
    W = np.zeros((*omega.shape, 3))
    W[..., 2, 1], W[..., 0, 2], W[..., 1, 0] = omega[..., 0], omega[..., 1], omega[..., 2]
    W[..., 1, 2], W[..., 2, 0], W[..., 0, 1] = -omega[..., 0], -omega[..., 1], -omega[..., 2]
    return W


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """The cross products ``a x b`` (..., 3) of vectors (..., 3), ``hat(a) @ b``: numpy.cross's values,
    bit for bit, at a fraction of its per-call cost on the small stacks of the registration loops."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def twist_to_transform(xi: np.ndarray) -> np.ndarray:
    """The rigid transforms ``exp(xi)``, (4, 4) or (K, 4, 4), of the twists ``xi = (omega, v)``, (6,)
    or (K, 6), rad and metres."""
    xi = np.asarray(xi, dtype=np.float64)
    if xi.ndim not in (1, 2) or xi.shape[-1] != 6:
        raise ValueError(f"xi: expected shape (6,) or (K, 6), got {xi.shape}")
    return _exp_stack(np.ascontiguousarray(xi.reshape(-1, 6))).reshape(*xi.shape[:-1], 4, 4)


@numba.njit(cache=True)
def _exp_stack(xi):
    """``exp(xi)`` (K, 4, 4) of twists (K, 6): ``R = I + (sin a / a) W + ((1 - cos a) / a^2) W^2`` and
    ``t = (I + ((1 - cos a) / a^2) W + ((a - sin a) / a^3) W^2) v``, ``W = hat(omega)``, ``a = |omega|``
    (compiled: numpy's calls cost far more than the arithmetic of one EM iteration's few twists)."""
    T = np.zeros((xi.shape[0], 4, 4))
    W, W2 = np.zeros((3, 3)), np.zeros((3, 3))
    for k in range(xi.shape[0]):
        wx, wy, wz = xi[k, 0], xi[k, 1], xi[k, 2]
        a2 = wx * wx + wy * wy + wz * wz
        a = np.sqrt(a2)
        if a < _SMALL_ANGLE_RAD:  # Taylor series: no division by a tiny angle
            s, c, d = 1.0 - a2 / 6.0, 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
        else:
            sin_a, sin_half = np.sin(a), np.sin(0.5 * a)
            s, c, d = sin_a / a, 2.0 * sin_half**2 / a2, (a - sin_a) / (a2 * a)  # 1 - cos a = 2 sin^2(a / 2)
        W[0, 1], W[0, 2], W[1, 0], W[1, 2], W[2, 0], W[2, 1] = -wz, wy, wz, -wx, -wy, wx
        for i in range(3):  # W @ W, by hand: numba's matrix product brings BLAS and seconds of compiling
            for j in range(3):
                W2[i, j] = W[i, 0] * W[0, j] + W[i, 1] * W[1, j] + W[i, 2] * W[2, j]
        for i in range(3):
            for j in range(3):
                T[k, i, j] = s * W[i, j] + c * W2[i, j] + (1.0 if i == j else 0.0)
            T[k, i, 3] = xi[k, 3 + i]
            for j in range(3):
                T[k, i, 3] += (c * W[i, j] + d * W2[i, j]) * xi[k, 3 + j]
        T[k, 3, 3] = 1.0
    return T


def _rotation_log(R: np.ndarray) -> np.ndarray:
    """The rotation vector (3,) of the rotation matrix ``R`` (3, 3), its angle in [0, pi]."""
    antisymmetric = 0.5 * np.array([R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # sin(a) * axis
    sin_a = np.linalg.norm(antisymmetric)
    cos_a = 0.5 * (np.trace(R) - 1.0)
    angle = float(np.arctan2(sin_a, cos_a))
    if cos_a >= 0.0:  # a <= pi / 2: the antisymmetric part is well conditioned
        scale = 1.0 + angle**2 / 6.0 if angle < _SMALL_ANGLE_RAD else angle / sin_a
        return scale * antisymmetric
    # a > pi / 2: (R + R^T) / 2 - cos(a) I = (1 - cos a) axis axis^T, with 1 - cos a in (1, 2]
    outer = (0.5 * (R + R.T) - cos_a * np.eye(3)) / (1.0 - cos_a)
    k = int(np.argmax(np.diag(outer)))
    axis = outer[:, k] / np.sqrt(outer[k, k])
    if axis @ antisymmetric < 0.0:
        axis = -axis
    return angle * axis / np.linalg.norm(axis)


def transform_to_twist(T: np.ndarray) -> np.ndarray:
    """The twist ``(omega, v)`` (6,) with ``exp(xi) = T`` for a rigid transform ``T`` (4, 4), |omega| <= pi."""
    T = _check_shape("T", T, (4, 4))
    omega = _rotation_log(T[:3, :3])
    a = float(np.linalg.norm(omega))
    W = hat(omega)
    if a < _SMALL_ANGLE_RAD:
        e = 1.0 / 12.0 + a * a / 720.0
    else:
        # (1 - a sin a / (2 (1 - cos a))) / a^2 = (1 - (a / 2) cot(a / 2)) / a^2; finite up to a = pi
        e = (1.0 - 0.5 * a / np.tan(0.5 * a)) / a**2
    V_inv = np.eye(3) - 0.5 * W + e * (W @ W)
    return np.concatenate([omega, V_inv @ T[:3, 3]])
