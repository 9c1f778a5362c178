"""Twists: the exponential and logarithm maps between se(3) and SE(3).

Conventions (stated once for shoepose):

- A twist ``xi`` is a (6,) float64 vector ``(omega, v)``: ``omega`` (3,) the rotation vector in
  radians (axis times angle), ``v`` (3,) the translational part in metres. Its matrix is
  ``[[hat(omega), v], [0, 0]]`` with ``hat(w) @ x = w x x`` (cross product).
- ``twist_to_transform(xi)`` is the matrix exponential of that 4x4 matrix, a rigid transform
  (``shoepose.geometry.transforms`` conventions); ``transform_to_twist`` is its inverse with the
  rotation angle in [0, pi]. At exactly pi the axis sign is ambiguous; either one is returned.
- The translation of ``exp(xi)`` is ``V(omega) @ v``, not ``v``: ``V = I + (1 - cos a) / a^2 hat
  + (a - sin a) / a^3 hat^2`` with ``a = |omega|``.

Near a = 0 the coefficients of ``R`` and ``V`` (and of ``V^-1``) are replaced by their Taylor series;
near a = pi the logarithm reads the axis from the symmetric part of ``R``, where the antisymmetric
part (proportional to sin a) has lost its precision.
"""

from __future__ import annotations

import numpy as np

from shoepose.geometry.transforms import _check_shape, make_transform

_SMALL_ANGLE_RAD = 1e-4  # below it: Taylor series (truncation error ~ a^4 / 5040, far below eps)


def hat(omega: np.ndarray) -> np.ndarray:
    """The (3, 3) skew-symmetric matrix of the (3,) vector ``omega``: ``hat(omega) @ x = omega x x``."""
    x, y, z = _check_shape("omega", np.reshape(omega, -1), (3,))
    return np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])


def _exp_coefficients(angle_rad: float) -> tuple[float, float, float]:
    """``sin a / a``, ``(1 - cos a) / a^2`` and ``(a - sin a) / a^3`` for ``a = angle_rad >= 0``."""
    a = angle_rad
    if a < _SMALL_ANGLE_RAD:
        a2 = a * a
        return 1.0 - a2 / 6.0, 0.5 - a2 / 24.0, 1.0 / 6.0 - a2 / 120.0
    half_sinc = np.sin(0.5 * a) / (0.5 * a)
    return np.sin(a) / a, 0.5 * half_sinc**2, (a - np.sin(a)) / a**3  # 1 - cos a = 2 sin^2(a / 2)


def twist_to_transform(xi: np.ndarray) -> np.ndarray:
    """The rigid transform (4, 4) ``exp(xi)`` of the twist ``xi = (omega, v)`` (6,), rad and metres."""
    xi = _check_shape("xi", np.reshape(xi, -1), (6,))
    omega, v = xi[:3], xi[3:]
    W = hat(omega)
    W2 = W @ W
    s, c, d = _exp_coefficients(float(np.linalg.norm(omega)))
    R = np.eye(3) + s * W + c * W2
    V = np.eye(3) + c * W + d * W2
    return make_transform(R, V @ v)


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
