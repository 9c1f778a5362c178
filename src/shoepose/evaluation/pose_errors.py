"""Pose errors of one estimate against ground truth, and the matching of estimates to ground truth.

Conventions, stated once: poses are ``T_camera_model`` (4, 4) in metres (the model/object frame to
the camera frame); model points are (N, 3) metres in the object frame. Rotation errors are in
degrees, translation errors in centimetres (of the object frame's origin), ADD-S in metres.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from shoepose.geometry.transforms import rotation_angle_deg, transform_points


def _check_pose(name: str, T: np.ndarray) -> np.ndarray:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"{name}: expected a (4, 4) transform, got shape {T.shape}")
    return T


def rotation_error_deg(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Angle of the rotation between the estimated and true object orientations, degrees."""
    return rotation_angle_deg(_check_pose("T_est", T_est)[:3, :3], _check_pose("T_gt", T_gt)[:3, :3])


def translation_error_cm(T_est: np.ndarray, T_gt: np.ndarray) -> float:
    """Distance between the estimated and true positions of the object frame's origin, cm."""
    return float(100.0 * np.linalg.norm(_check_pose("T_est", T_est)[:3, 3] - _check_pose("T_gt", T_gt)[:3, 3]))


def adds_m(T_est: np.ndarray, T_gt: np.ndarray, model_points_m: np.ndarray) -> float:
    """ADD-S (Hinterstoisser et al. 2012): the mean over the model points at the true pose of the
    distance to the nearest model point at the estimated pose, metres."""
    points = np.asarray(model_points_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) == 0:
        raise ValueError(f"model_points_m: expected a non-empty (N, 3) array, got shape {points.shape}")
    estimated = transform_points(_check_pose("T_est", T_est), points)
    distances, _ = cKDTree(estimated).query(transform_points(_check_pose("T_gt", T_gt), points))
    return float(np.mean(distances))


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
