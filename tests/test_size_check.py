"""The size check: a mask's extent in depth, measured on point sets and rendered depth of known size,
robust to stray pixels, and which masks it keeps."""

from __future__ import annotations

import numpy as np
import pytest

from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import axis_angle_to_matrix
from shoepose.pose.size_check import MIN_POINTS, check_sizes, class_length_m, mask_extent_m, principal_extent_m

CAMERA = PinholeCamera(width=160, height=120, fx=150.0, fy=150.0, cx=79.5, cy=59.5)
SPAN = 0.96  # the 2nd-98th percentile span of a uniform distribution, as a share of its length


def box_points_m(size_m: tuple[float, float, float], n: int, seed: int) -> np.ndarray:
    """(n, 3) points uniform in a box of ``size_m``, turned at random and moved 1 m away."""
    rng = np.random.default_rng(seed)
    points = rng.uniform(-0.5, 0.5, (n, 3)) * np.asarray(size_m)
    R = axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, np.pi))
    return points @ R.T + np.array([0.1, -0.2, 1.0])


def test_the_extent_of_a_turned_box_is_its_length():
    for seed in range(3):
        extent = principal_extent_m(box_points_m((0.3, 0.1, 0.05), 4000, seed))
        assert extent == pytest.approx(SPAN * 0.3, rel=0.03)


def test_a_few_stray_points_do_not_change_the_extent():
    points = box_points_m((0.3, 0.1, 0.05), 4000, 0)
    strays = np.random.default_rng(1).uniform(-3, 3, (40, 3)) + np.array([0, 0, 4.0])  # 1 % of them, metres away
    assert principal_extent_m(np.vstack([points, strays])) == pytest.approx(principal_extent_m(points), rel=0.05)


def test_too_few_points_have_no_extent_and_a_wrong_shape_is_refused():
    assert np.isnan(principal_extent_m(np.zeros((MIN_POINTS - 1, 3))))
    with pytest.raises(ValueError, match=r"points_m: expected shape \(N, 3\)"):
        principal_extent_m(np.zeros((100, 2)))


def test_a_mask_on_a_wall_at_one_metre_spans_its_pixels_width():
    """A fronto-parallel wall 1 m away: a mask 60 px wide spans 60 / fx metres; NaN and 0 depth are
    no readings."""
    depth_m = np.ones((CAMERA.height, CAMERA.width))
    depth_m[:, :10] = np.nan
    depth_m[:, 150:] = 0.0
    mask = np.zeros(depth_m.shape, bool)
    mask[50:70, 40:100] = True
    assert mask_extent_m(CAMERA, depth_m, mask) == pytest.approx(SPAN * 60 / CAMERA.fx, rel=0.03)
    wide = np.ones(depth_m.shape, bool)  # only the 140 columns with a reading count
    assert mask_extent_m(CAMERA, depth_m, wide) == pytest.approx(SPAN * 140 / CAMERA.fx, rel=0.03)


def test_the_check_keeps_masks_up_to_the_longest_extent():
    depth_m = np.ones((CAMERA.height, CAMERA.width))
    small, large, unread = (np.zeros(depth_m.shape, bool) for _ in range(3))
    small[50:70, 40:70] = True  # 30 px: 0.19 m
    large[10:110, 10:150] = True  # 140 px: 0.90 m
    unread[0, : MIN_POINTS - 1] = True  # too few pixels: no extent, kept for the registration to report
    keep, extents = check_sizes(CAMERA, depth_m, [small, large, unread], max_extent_m=0.5)
    assert keep.tolist() == [True, False, True]
    assert extents[1] == pytest.approx(SPAN * 140 / CAMERA.fx, rel=0.03) and np.isnan(extents[2])
    keep, extents = check_sizes(CAMERA, depth_m, [small, large], max_extent_m=0.0)  # no check
    assert keep.tolist() == [True, True] and np.isnan(extents).all()
    assert check_sizes(CAMERA, depth_m, [], max_extent_m=0.5)[0].shape == (0,)
    with pytest.raises(ValueError, match="max_extent_m"):
        check_sizes(CAMERA, depth_m, [small], max_extent_m=-1.0)


def test_the_class_length_is_the_longest_template():
    templates = [box_points_m((0.25, 0.1, 0.08), 2000, 0), box_points_m((0.3, 0.1, 0.08), 2000, 1)]
    assert class_length_m(templates) == pytest.approx(SPAN * 0.3, rel=0.03)
    with pytest.raises(ValueError, match="at least one template"):
        class_length_m([])
