"""The registration fitness, shared by every method; the BOP score starts from it
(:func:`shoepose.pose.turn_check.estimate_score`).

The fraction of template vertices whose nearest observation point, at a pose ``T_camera_template``,
lies within ``inlier_distance_m``. A single view sees at most about half of a closed template, so a
correct pose scores well below 1.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from shoepose.geometry.transforms import transform_points


def observation_tree(points_camera_m: np.ndarray) -> cKDTree:
    """The KD-tree of observation points (N, 3) metres that :func:`fitness` queries: built by the sliding
    midpoint rule without shrinking its nodes' boxes (SciPy's ``balanced_tree=False,
    compact_nodes=False``), half the build time of SciPy's default on an observation of a few thousand
    points, its queries as fast within an inlier distance, and exact all the same."""
    return cKDTree(points_camera_m, balanced_tree=False, compact_nodes=False)


def fitness(
    points_template_m: np.ndarray, T_camera_template: np.ndarray, tree_camera: cKDTree, inlier_distance_m: float
) -> float:
    """The fraction of template vertices (M, 3) within ``inlier_distance_m`` of an observation point at
    pose ``T_camera_template`` (4, 4); ``tree_camera`` holds the observation's points (metres)."""
    points_camera_m = transform_points(T_camera_template, points_template_m)
    distances, _ = tree_camera.query(points_camera_m, distance_upper_bound=inlier_distance_m)
    return float(np.mean(np.isfinite(distances)))
