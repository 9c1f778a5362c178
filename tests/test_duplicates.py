"""Second estimates of one shoe: hand-made cases of the greedy rule."""

import numpy as np
import pytest

from shoepose.geometry.transforms import make_transform
from shoepose.pose.duplicates import duplicate_poses


def _at(*origins_m):
    return np.stack([make_transform(np.eye(3), np.asarray(o, dtype=float)) for o in origins_m])


def test_the_better_estimate_of_a_shoe_stands():
    poses = _at([0, 0, 0.6], [0.03, 0, 0.6], [0.10, 0, 0.6])
    np.testing.assert_array_equal(duplicate_poses(np.array([0.5, 0.6, 0.4]), poses, 0.04), [True, False, False])
    np.testing.assert_array_equal(duplicate_poses(np.array([0.5, 0.6, 0.4]), poses, 0.0), [False, False, False])


def test_only_kept_estimates_suppress():
    """C is 3 cm from B but 6 cm from A: B is A's duplicate, so C stands."""
    poses = _at([0, 0, 0.6], [0.03, 0, 0.6], [0.06, 0, 0.6])
    np.testing.assert_array_equal(duplicate_poses(np.array([0.9, 0.8, 0.7]), poses, 0.04), [False, True, False])


def test_ties_keep_the_earlier_and_none_is_fine():
    poses = _at([0, 0, 0.6], [0.01, 0, 0.6])
    np.testing.assert_array_equal(duplicate_poses(np.array([0.5, 0.5]), poses, 0.04), [False, True])
    assert duplicate_poses(np.zeros(0), np.zeros((0, 4, 4)), 0.04).shape == (0,)


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"T_camera_model: expected shape \(2, 4, 4\)"):
        duplicate_poses(np.zeros(2), np.zeros((3, 4, 4)), 0.04)
    with pytest.raises(ValueError, match=r"scores: expected shape \(P,\)"):
        duplicate_poses(np.zeros((2, 1)), np.zeros((2, 4, 4)), 0.04)
    with pytest.raises(ValueError, match="min_distance_m"):
        duplicate_poses(np.zeros(1), np.zeros((1, 4, 4)), -1.0)
