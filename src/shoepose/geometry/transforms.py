"""Rigid transforms as 4x4 homogeneous matrices.

Conventions (stated once, used everywhere in shoepose):

- ``T_a_b`` is a (4, 4) float64 matrix that maps points in frame b to frame a:
  ``p_a = T_a_b @ p_b``. Composition reads left to right: ``T_a_c = T_a_b @ T_b_c``.
- Rotations are (3, 3) proper orthonormal matrices; translations are in metres.
- Quaternions are ``(w, x, y, z)`` with w >= 0 (the DON pose YAML order).
"""

from __future__ import annotations

import numpy as np


def _check_shape(name: str, array: np.ndarray, shape: tuple[int | None, ...]) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != len(shape) or any(s is not None and s != d for s, d in zip(shape, array.shape)):
        expected = "x".join("N" if s is None else str(s) for s in shape)
        raise ValueError(f"{name}: expected shape ({expected}), got {array.shape}")
    return array


def make_transform(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The (4, 4) transform with rotation ``R`` (3, 3) and translation ``t`` (3,) in metres."""
    R = _check_shape("R", R, (3, 3))
    t = _check_shape("t", np.reshape(t, -1), (3,))
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


def invert_transform(T_a_b: np.ndarray) -> np.ndarray:
    """``T_b_a`` from ``T_a_b`` (4, 4), using the rigid structure (no general inverse)."""
    T_a_b = _check_shape("T_a_b", T_a_b, (4, 4))
    R = T_a_b[:3, :3]
    t = T_a_b[:3, 3]
    return make_transform(R.T, -R.T @ t)


def transform_points(T_a_b: np.ndarray, points_b: np.ndarray) -> np.ndarray:
    """Map (N, 3) points in frame b to frame a with ``T_a_b`` (4, 4)."""
    T_a_b = _check_shape("T_a_b", T_a_b, (4, 4))
    points_b = _check_shape("points_b", points_b, (None, 3))
    return points_b @ T_a_b[:3, :3].T + T_a_b[:3, 3]


def rotate_vectors(T_a_b: np.ndarray, vectors_b: np.ndarray) -> np.ndarray:
    """Rotate (N, 3) direction vectors (normals) from frame b to frame a."""
    T_a_b = _check_shape("T_a_b", T_a_b, (4, 4))
    vectors_b = _check_shape("vectors_b", vectors_b, (None, 3))
    return vectors_b @ T_a_b[:3, :3].T


def axis_angle_to_matrix(axis: np.ndarray, angle_rad: float) -> np.ndarray:
    """Rotation matrix (3, 3) of ``angle_rad`` about the (3,) ``axis`` (need not be unit)."""
    axis = _check_shape("axis", np.reshape(axis, -1), (3,))
    norm = np.linalg.norm(axis)
    if norm == 0.0:
        raise ValueError("axis: expected a non-zero vector, got (0, 0, 0)")
    x, y, z = axis / norm
    K = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.eye(3) + np.sin(angle_rad) * K + (1.0 - np.cos(angle_rad)) * (K @ K)


def quaternion_to_matrix(q_wxyz: np.ndarray) -> np.ndarray:
    """Rotation matrix (3, 3) of the quaternion ``(w, x, y, z)`` (normalised here)."""
    q = _check_shape("q_wxyz", np.reshape(q_wxyz, -1), (4,))
    norm = np.linalg.norm(q)
    if not np.isfinite(norm) or norm < 1e-12:
        raise ValueError(f"q_wxyz: expected a finite non-zero quaternion, got {q.tolist()}")
    w, x, y, z = q / norm
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
            [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
            [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
        ]
    )


def matrix_to_quaternion(R: np.ndarray) -> np.ndarray:
    """Quaternion ``(w, x, y, z)`` with w >= 0 of a (3, 3) rotation matrix."""
    R = _check_shape("R", R, (3, 3))
    # Shepperd's method: pivot on the largest of the four squared components.
    trace = np.trace(R)
    candidates = np.array([trace, R[0, 0], R[1, 1], R[2, 2]])
    i = int(np.argmax(candidates))
    if i == 0:
        s = 2.0 * np.sqrt(1.0 + trace)
        q = [0.25 * s, (R[2, 1] - R[1, 2]) / s, (R[0, 2] - R[2, 0]) / s, (R[1, 0] - R[0, 1]) / s]
    elif i == 1:
        s = 2.0 * np.sqrt(1.0 + R[0, 0] - R[1, 1] - R[2, 2])
        q = [(R[2, 1] - R[1, 2]) / s, 0.25 * s, (R[0, 1] + R[1, 0]) / s, (R[0, 2] + R[2, 0]) / s]
    elif i == 2:
        s = 2.0 * np.sqrt(1.0 + R[1, 1] - R[0, 0] - R[2, 2])
        q = [(R[0, 2] - R[2, 0]) / s, (R[0, 1] + R[1, 0]) / s, 0.25 * s, (R[1, 2] + R[2, 1]) / s]
    else:
        s = 2.0 * np.sqrt(1.0 + R[2, 2] - R[0, 0] - R[1, 1])
        q = [(R[1, 0] - R[0, 1]) / s, (R[0, 2] + R[2, 0]) / s, (R[1, 2] + R[2, 1]) / s, 0.25 * s]
    q = np.asarray(q)
    q /= np.linalg.norm(q)
    return q if q[0] >= 0 else -q


def look_at(eye_world: np.ndarray, target_world: np.ndarray, up_world=(0.0, 0.0, 1.0)) -> np.ndarray:
    """``T_world_camera`` of an OpenCV camera at ``eye_world`` looking at ``target_world``.

    The camera's z axis points at the target, its y axis points down, away from ``up_world``.
    """
    eye = _check_shape("eye_world", np.reshape(eye_world, -1), (3,))
    target = _check_shape("target_world", np.reshape(target_world, -1), (3,))
    up = _check_shape("up_world", np.reshape(up_world, -1), (3,))
    z_axis = target - eye
    if np.linalg.norm(z_axis) < 1e-9:
        raise ValueError("look_at: eye_world and target_world coincide")
    z_axis /= np.linalg.norm(z_axis)
    x_axis = np.cross(z_axis, up)
    if np.linalg.norm(x_axis) < 1e-9:
        raise ValueError("look_at: viewing direction is parallel to up_world")
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    return make_transform(np.stack([x_axis, y_axis, z_axis], axis=1), eye)


def rotation_angle_deg(R_a: np.ndarray, R_b: np.ndarray) -> float:
    """Angle in degrees of the rotation ``R_a^T R_b`` between two (3, 3) rotations."""
    R_a = _check_shape("R_a", R_a, (3, 3))
    R_b = _check_shape("R_b", R_b, (3, 3))
    cos = (np.trace(R_a.T @ R_b) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))))


def scale_about(points_m: np.ndarray, centre_m: np.ndarray, scale: float) -> np.ndarray:
    """Points (N, 3) metres scaled by ``scale`` (> 0) about ``centre_m`` (3,): ``c + s (p - c)``, in their own frame."""
    points_m = _check_shape("points_m", points_m, (None, 3))
    centre_m = _check_shape("centre_m", np.reshape(centre_m, -1), (3,))
    if not scale > 0:
        raise ValueError(f"scale: expected a factor > 0, got {scale}")
    return centre_m + scale * (points_m - centre_m)
