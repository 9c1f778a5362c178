"""Pose errors on hand-computed cases, the BOP results CSV, the matching rule (by hand and on a ci
image), and paired comparisons."""

import numpy as np
import pytest

from shoepose.errors import DataFileError
from shoepose.evaluation.evaluate_poses import models_for_scoring
from shoepose.evaluation.pose_errors import adds_m, match_estimates, rotation_error_deg, translation_error_cm
from shoepose.evaluation.pose_evaluation import (
    ADDS_SUCCESS,
    HEADLINE,
    THRESHOLDS,
    InstanceResult,
    evaluate_estimates,
    mcnemar_exact_p,
    paired_comparison,
)
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate, read_bop_results, scales_path, write_bop_results


def pose(axis, angle_deg, t_m):
    return make_transform(axis_angle_to_matrix(np.asarray(axis, float), np.radians(angle_deg)), np.asarray(t_m, float))


def test_rotation_and_translation_errors_by_hand():
    T_gt = pose([0, 0, 1], 30, [0.1, 0.0, 0.5])
    T_est = pose([0, 0, 1], 42, [0.1, 0.03, 0.54])
    assert rotation_error_deg(T_est, T_gt) == pytest.approx(12.0)
    assert translation_error_cm(T_est, T_gt) == pytest.approx(5.0)  # a 3-4-5 triangle, cm
    with pytest.raises(ValueError, match=r"T_est: expected a \(4, 4\) transform, got shape \(3, 3\)"):
        rotation_error_deg(np.eye(3), T_gt)


def test_adds_by_hand():
    points = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    T_gt = np.eye(4)
    # shifted by 1 cm along y: every point's nearest estimated point is 1 cm away
    assert adds_m(pose([1, 0, 0], 0, [0, 0.01, 0]), T_gt, points) == pytest.approx(0.01)
    # flipped end to end about the midpoint: the two points swap, ADD-S is blind to it
    flip = make_transform(axis_angle_to_matrix(np.array([0.0, 0, 1]), np.pi), np.array([0.1, 0, 0]))
    assert adds_m(flip, T_gt, points) == pytest.approx(0.0, abs=1e-12)
    with pytest.raises(ValueError, match="model_points_m"):
        adds_m(T_gt, T_gt, np.zeros((0, 3)))


def test_bop_results_round_trip(tmp_path):
    estimates = [
        PoseEstimate(3, 7, 1, 0.875, pose([1, 2, 3], 77, [0.05, -0.02, 0.61]), 0.25, 1.125),
        PoseEstimate(3, 8, 1, 0.5, np.eye(4), 0.125),
    ]
    path = tmp_path / "results.csv"
    write_bop_results(path, estimates)
    assert path.read_text().splitlines()[0] == "scene_id,im_id,obj_id,score,R,t,time"
    assert scales_path(path).read_text().splitlines() == ["scene_id,im_id,scale", "3,7,1.125", "3,8,1"]
    back = read_bop_results(path)
    assert [(e.scene_id, e.im_id, e.obj_id, e.score, e.time_s, e.scale) for e in back] == [
        (3, 7, 1, 0.875, 0.25, 1.125),
        (3, 8, 1, 0.5, 0.125, 1.0),
    ]
    for a, b in zip(estimates, back):
        np.testing.assert_allclose(b.T_camera_model, a.T_camera_model, atol=1e-8)
    # a sidecar that disagrees with its CSV is named; a CSV from another tool, without one, is rigid
    scales_path(path).write_text("scene_id,im_id,scale\n3,7,1.125\n")
    with pytest.raises(DataFileError, match="results_scales.csv.*one row per estimate"):
        read_bop_results(path)
    scales_path(path).write_text("scene_id,im_id,scale\n3,7,1.125\n3,9,1\n")
    with pytest.raises(DataFileError, match="results_scales.csv.*line 3"):
        read_bop_results(path)
    scales_path(path).unlink()
    assert [e.scale for e in read_bop_results(path)] == [1.0, 1.0]
    with pytest.raises(ValueError, match="3/7.*scale"):
        write_bop_results(path, [PoseEstimate(3, 7, 1, 0.5, np.eye(4), 0.1, float("nan"))])
    write_bop_results(path, [])
    assert read_bop_results(path) == []
    path.write_text("scene_id,im_id,obj_id,score,R,t,time\n1,2,3,0.5,1 0 0,0 0 0,0.1\n")
    with pytest.raises(DataFileError, match="line 2"):
        read_bop_results(path)


def test_matching_two_estimates_one_ground_truth():
    # both fit the one ground truth; the higher score takes it even though the other fits better
    assert match_estimates(np.array([0.9, 0.4]), np.array([[0.05], [0.01]])) == {0: 0}


def test_matching_one_estimate_two_ground_truths():
    # the estimate takes the ground truth it fits best; the other stays unmatched (a failure)
    assert match_estimates(np.array([0.7]), np.array([[0.2, 0.03]])) == {1: 0}
    assert match_estimates(np.array([]), np.zeros((0, 2))) == {}


def test_matching_within_a_criterion():
    # the better-scoring estimate fits the ground truth outside the criterion: it takes nothing, and
    # the other, within it, takes the ground truth (without a criterion the first would)
    costs, scores = np.array([[0.2], [0.01]]), np.array([0.9, 0.4])
    assert match_estimates(scores, costs, admissible=np.array([[False], [True]])) == {0: 1}
    assert match_estimates(scores, costs) == {0: 0}
    assert match_estimates(scores, costs, admissible=np.zeros((2, 1), bool)) == {}
    with pytest.raises(ValueError, match=r"admissible: expected shape \(2, 1\)"):
        match_estimates(scores, costs, admissible=np.ones((1, 2), bool))


def test_bop_rule_on_a_ci_image(pipeline):
    """A ci clutter image with two shoes, their true poses as estimates and a stray estimate 30 cm
    off: scored best, the stray takes a place among the n = 2 counted and fits neither shoe, so the
    shoe whose true estimate it pushes out fails; scored worst, it is not counted and both succeed."""
    results = pipeline / "results" / "ci"
    clutter = results / "scenes" / "clutter"
    scene = read_bop_scene(clutter / "000000")
    image = scene.images[0]
    assert len(image.gts) == 2
    truths = [gt.T_camera_model for gt in image.gts]
    stray_pose = truths[1] @ make_transform(np.eye(3), np.array([0.3, 0.0, 0.0]))
    points = models_for_scoring(results / "objects" / "models", results / "objects" / "models_info.json")

    def scored(stray_score):
        estimates = [
            PoseEstimate(0, 0, 1, stray_score, stray_pose, 0.0),
            PoseEstimate(0, 0, 1, 0.5, truths[0], 0.0),
            PoseEstimate(0, 0, 1, 0.4, truths[1], 0.0),
        ]
        return [r for r in evaluate_estimates(estimates, clutter, *points) if (r.scene_id, r.im_id) == (0, 0)]

    first, second = scored(0.9)
    assert all(first.successes.values()) and not any(second.successes.values())
    assert first.matched and second.matched  # without a criterion the two counted take one shoe each
    assert set(first.successes) == {t.name for t in THRESHOLDS} | {ADDS_SUCCESS}
    assert all(r.success(HEADLINE) and r.adds_success() for r in scored(0.1))


def results_of(successes, visible=None):
    """One InstanceResult per entry of ``successes`` (True: within 1 deg and 1 mm, False: unmatched)."""
    visible = visible or [1.0] * len(successes)
    nan = float("nan")
    return [
        InstanceResult(
            scene_id=0,
            im_id=0,
            gt_index=g,
            obj_id=1,
            visib_fract=v,
            matched=ok,
            rotation_error_deg=1.0 if ok else nan,
            translation_error_cm=0.1 if ok else nan,
            rotation_error_plain_deg=1.0 if ok else nan,
            translation_error_plain_cm=0.1 if ok else nan,
            adds_m=0.001 if ok else nan,
            mssd_m=0.002 if ok else nan,
            mspd_px=1.5 if ok else nan,
            diameter_m=0.3,
            successes={**{t.name: ok for t in THRESHOLDS}, ADDS_SUCCESS: ok},
        )
        for g, (ok, v) in enumerate(zip(successes, visible))
    ]


def test_mcnemar_exact_p_by_hand():
    # 10 discordant instances, all one way: two-sided 2 * 0.5^10
    assert mcnemar_exact_p(10, 0) == pytest.approx(2 * 0.5**10)
    # 3 against 1: P(X <= 1) + P(X >= 3) for X ~ Binomial(4, 1/2) = (1 + 4 + 4 + 1) / 16
    assert mcnemar_exact_p(3, 1) == pytest.approx(10 / 16)
    assert mcnemar_exact_p(0, 0) == 1.0
    with pytest.raises(ValueError, match="only_a, only_b"):
        mcnemar_exact_p(-1, 2)


def test_paired_comparison_counts_instance_by_instance():
    a = results_of([True, True, True, False, False], visible=[1.0, 0.2, 0.9, 0.8, 0.1])
    b = results_of([True, False, False, True, False], visible=[1.0, 0.2, 0.9, 0.8, 0.1])
    row = paired_comparison(a, b)
    assert (row["both"], row["only_a"], row["only_b"], row["neither"]) == (1, 2, 1, 1)
    assert row["difference"] == pytest.approx(0.2) and row["p_mcnemar"] == pytest.approx(1.0)
    visible = paired_comparison(a, b, min_visib_fract=0.3)  # instances 0, 2 and 3
    assert (visible["instances"], visible["only_a"], visible["only_b"]) == (3, 1, 1)
    with pytest.raises(ValueError, match="the same instances"):
        paired_comparison(a, b[:4])
