"""Pose errors of one estimate against ground truth, and the matching of estimates to ground truth.

Conventions, stated once: poses are ``T_camera_model`` (4, 4) in metres (the model/object frame to
the camera frame); model points are (N, 3) metres in the object frame. Rotation errors are in
degrees, translation errors in centimetres (of the object frame's origin), ADD-S and MSSD in
metres, MSPD in pixels.

Symmetry-aware errors (BOP's) score the estimate against the nearest of the true pose's look-alikes
``T_gt @ S``, ``S`` running over the model's symmetries (:mod:`shoepose.geometry.symmetry`, the
identity among them); for a model without symmetries they are the plain errors.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from shoepose.geometry.camera import PinholeCamera, project
from shoepose.geometry.symmetry import Symmetries
from shoepose.geometry.transforms import make_transform, rotation_angle_deg, transform_points


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected a (4, 4) transform, got shape {T.shape}")
    return T


def _check_points(model_points_m: np.ndarray) -> np.ndarray:
    points = np.asarray(model_points_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"model_points_m: expected a non-empty (N, 3) array, got shape {points.shape}")
    return points


def rotation_error_deg(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Angle of the rotation between the estimated and true object orientations, degrees."""
    return rotation_angle_deg(_check_pose("T_est", T_est)[:3, :3], _check_pose("T_gt", T_gt)[:3, :3])


def translation_error_cm(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Distance between the estimated and true positions of the object frame's origin, cm."""
    return float(100.0 * np.linalg.norm(_check_pose("T_est", T_est)[:3, 3] - _check_pose("T_gt", T_gt)[:3, 3]))


def adds_m(T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray) -> float:
    """ADD-S (Hinterstoisser et al. 2012): the mean over the model points at the true pose of the
    distance to the nearest model point at the estimated pose, metres."""
    points = _check_points(model_points_m)
    estimated = transform_points(_check_pose("T_est", T_est), points)
    distances, _ = cKDTree(estimated).query(transform_points(_check_pose("T_gt", T_gt), points))
    return float(np.mean(distances))


def _symmetric_transforms(T_est: np.ndarray, T_gt: np.ndarray, symmetries: Symmetries) -> np.ndarray:
    """(K, 4, 4) the symmetry transforms to score against; for a model that looks the same at every
    orientation, the one rotation (about the origin) that carries the true orientation onto the estimate's."""
    if symmetries.every_rotation:
        return make_transform(T_gt[:3, :3].T @ T_est[:3, :3], np.zeros(3))[None]
    return symmetries.transforms


def symmetric_rotation_translation_errors(
    T_est: np.ndarray, T_gt: np.ndarray, symmetries: Symmetries
) -> tuple[float, float]:
    """(rotation error degrees, translation error cm) against the true pose's look-alike ``T_gt @ S``
    of least rotation error (ties: the first)."""
    T_est, T_gt = _check_pose("T_est", T_est), _check_pose("T_gt", T_gt)
    look_alikes = T_gt @ _symmetric_transforms(T_est, T_gt, symmetries)
    cosines = (np.einsum("ij,kij->k", T_est[:3, :3], look_alikes[:, :3, :3]) - 1.0) / 2.0
    best = int(np.argmax(cosines))
    return rotation_error_deg(T_est, look_alikes[best]), translation_error_cm(T_est, look_alikes[best])


def _look_alike_points(T_gt: np.ndarray, T_est: np.ndarray, points: np.ndarray, symmetries: Symmetries) -> np.ndarray:
    """(K, N, 3) the model points at each of the true pose's K look-alikes ``T_gt @ S``."""
    look_alikes = T_gt @ _symmetric_transforms(T_est, T_gt, symmetries)
    return np.einsum("kij,nj->kni", look_alikes[:, :3, :3], points) + look_alikes[:, None, :3, 3]


def mssd_m(T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray, symmetries: Symmetries) -> float:
    """MSSD (BOP 2019): the least, over the symmetries, of the largest distance between a model point
    at the estimated pose and at the true pose's look-alike, metres."""
    T_est, T_gt = _check_pose("T_est", T_est), _check_pose("T_gt", T_gt)
    points = _check_points(model_points_m)
    true = _look_alike_points(T_gt, T_est, points, symmetries)
    return float(np.linalg.norm(true - transform_points(T_est, points)[None], axis=2).max(axis=1).min())


def mspd_px(
    T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray, symmetries: Symmetries, camera: PinholeCamera
) -> float:
    """MSPD (BOP 2019): as :func:`mssd_m` with the distance between the points' projections into
    ``camera``, pixels."""
    T_est, T_gt = _check_pose("T_est", T_est), _check_pose("T_gt", T_gt)
    points = _check_points(model_points_m)
    estimated_uv, _ = project(camera, transform_points(T_est, points))
    true = _look_alike_points(T_gt, T_est, points, symmetries)
    true_uv, _ = project(camera, true.reshape(-1, 3))
    distances = np.linalg.norm(true_uv.reshape(len(true), -1, 2) - estimated_uv[None], axis=2)
    return float(distances.max(axis=1).min())


@dataclass(frozen=True)
class SuccessThreshold:
    """Success when the rotation error is below ``deg`` and the translation error below ``cm``."""

    deg: float
    cm: float

    @property
    def name(self) -> str:
        return f"{self.deg:g}deg_{self.cm:g}cm"


def match_estimates(scores: np.ndarray, costs: np.ndarray, admissible: np.ndarray | None = None) -> dict[int, int]:
    """Greedy matching by score (BOP's rule): {ground-truth index: estimate index}.

    ``scores`` (E,) of the estimates; ``costs`` (E, G) the error of estimate e against ground truth
    g (here ADD-S); ``admissible`` (E, G) bool, the pairs that may be matched (BOP: the error is
    within the success threshold; None: every pair). In order of decreasing score, each estimate
    takes the unmatched admissible ground truth it fits best, or none; ground truth that no
    estimate takes stays unmatched (a failure).
    """
    scores = np.asarray(scores, dtype=np.float64)
    costs = np.asarray(costs, dtype=np.float64)
    if costs.ndim != 2 or costs.shape[0] != len(scores):
        raise ValueError(f"costs: expected shape ({len(scores)}, G) to match scores, got {costs.shape}")
    allowed = np.ones(costs.shape, dtype=bool) if admissible is None else np.asarray(admissible, dtype=bool)
    if allowed.shape != costs.shape:
        raise ValueError(f"admissible: expected shape {costs.shape} to match costs, got {allowed.shape}")
    matched: dict[int, int] = {}
    for e in np.argsort(-scores, kind="stable"):
        free = [g for g in range(costs.shape[1]) if g not in matched and allowed[e, g]]
        if free:
            matched[min(free, key=lambda g: costs[e, g])] = int(e)
    return matched
