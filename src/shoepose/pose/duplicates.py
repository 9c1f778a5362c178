"""Second estimates of one shoe: non-maximum suppression of one image's poses.

Conventions: poses are ``T_camera_model`` (4, 4) of the class's object frame, metres; a higher score
is better (the registration fitness, the BOP score).

One shoe can be estimated more than once in an image: Mask R-CNN reports it in two masks that
overlap too little for ``detection.duplicate_mask_iou`` (one of them over its neighbour too), and
the rest of a mask (:mod:`shoepose.pose.mask_rest`) can find it again. BOP's rule counts only an
image's n best-scoring estimates (n: its shoes), so a second estimate of one shoe, right or wrong,
takes the place of another shoe's. Two shoes cannot lie closer, centre to centre, than about their
width, so an estimate whose object-frame origin lies within ``min_distance_m`` of a better-scoring
one's is a second estimate of the same shoe: it is a duplicate, and the better one stands.
"""

from __future__ import annotations

import numpy as np


def duplicate_poses(scores: np.ndarray, T_camera_model: np.ndarray, min_distance_m: float) -> np.ndarray:
    """(P,) bool, True for each estimate whose origin lies within ``min_distance_m`` of the origin of a
    better-scoring estimate that is not itself a duplicate (greedy, best first; ties keep the earlier).

    ``scores`` (P,); ``T_camera_model`` (P, 4, 4) metres; ``min_distance_m`` 0: none is a duplicate.
    """
    scores = np.asarray(scores, dtype=np.float64)
    poses = np.asarray(T_camera_model, dtype=np.float64)
    if scores.ndim != 1:
        raise ValueError(f"scores: expected shape (P,), got {scores.shape}")
    if poses.shape != (len(scores), 4, 4):
        raise ValueError(f"T_camera_model: expected shape ({len(scores)}, 4, 4) to match scores, got {poses.shape}")
    if not min_distance_m >= 0:
        raise ValueError(f"min_distance_m: expected a distance >= 0, got {min_distance_m}")
    origins_m = poses[:, :3, 3]
    duplicate = np.zeros(len(scores), dtype=bool)
    kept: list[int] = []
    for k in np.argsort(-scores, kind="stable"):
        if kept and np.linalg.norm(origins_m[kept] - origins_m[k], axis=1).min() < min_distance_m:
            duplicate[k] = True
        else:
            kept.append(k)
    return duplicate
