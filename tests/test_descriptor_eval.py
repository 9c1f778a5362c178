"""The descriptor evaluation's best-match errors and cross-instance ground truth on hand-made images."""

import numpy as np
import pytest

from shoepose.descriptors.evaluation import best_match_errors, cross_instance_matches, summarise
from shoepose.geometry.camera import PinholeCamera

H, W = 12, 16
CAMERA = PinholeCamera(fx=20.0, fy=20.0, cx=7.5, cy=5.5, width=W, height=H)


def coordinate_image(shift_u=0):
    """(H, W, 3) descriptors that name each pixel: (u - shift, v, 0) scaled; unique per pixel."""
    v, u = np.mgrid[0:H, 0:W].astype(np.float32)
    return np.stack([(u - shift_u) / W, v / H, np.zeros_like(u)], axis=-1)


def test_perfect_descriptors_find_every_true_match():
    a, b = coordinate_image(), coordinate_image(shift_u=3)  # B shows A's pixel (u, v) at (u + 3, v)
    uv_a = np.array([[0, 0], [5, 7], [12, 11]])
    uv_b = uv_a + [3, 0]
    depth = np.full((H, W), 0.5, np.float32)
    errors = best_match_errors(a, b, uv_a, uv_b, CAMERA, depth)
    np.testing.assert_array_equal(errors.pixel, 0)
    np.testing.assert_array_equal(errors.cm_3d, 0)
    np.testing.assert_array_equal(errors.fraction_closer, 0)


def test_wrong_best_match_is_measured_in_pixels_cm_and_false_positives():
    a, b = coordinate_image(), coordinate_image()
    uv_a = np.array([[4, 4]])
    uv_b = np.array([[8, 4]])  # the claimed true match is 4 px to the right of the best one
    depth = np.full((H, W), 0.5, np.float32)
    errors = best_match_errors(a, b, uv_a, uv_b, CAMERA, depth)
    assert errors.pixel[0] == pytest.approx(4.0)
    assert errors.cm_3d[0] == pytest.approx(100 * 4 * 0.5 / CAMERA.fx)  # 4 px at 0.5 m, fx 20
    # pixels strictly closer to (4, 4) than (8, 4) is in descriptor space: |du| < 4 within the row, etc.
    d = np.linalg.norm(b - a[4, 4], axis=-1)
    assert errors.fraction_closer[0] == pytest.approx((d < d[4, 8]).mean())
    depth[4, 4] = 0  # no depth at the best match: the 3-D error is undefined, not zero
    assert np.isnan(best_match_errors(a, b, uv_a, uv_b, CAMERA, depth).cm_3d[0])
    stats = summarise(best_match_errors(a, b, uv_a, uv_b, CAMERA, depth))
    assert stats["matches"] == 1 and stats["fraction_3d_undefined"] == 1.0 and np.isnan(stats["error_3d_cm_median"])


def test_cross_instance_matches_take_the_nearest_object_coordinate():
    coords_a = np.full((H, W, 3), np.nan, np.float32)
    coords_b = np.full((H, W, 3), np.nan, np.float32)
    coords_a[2, 3] = [0.00, 0.0, 0.0]
    coords_a[2, 4] = [0.05, 0.0, 0.0]  # nothing in B within 1 cm of it: dropped
    coords_b[7, 9] = [0.004, 0.0, 0.0]
    coords_b[7, 10] = [0.02, 0.0, 0.0]
    mask_a, mask_b = np.isfinite(coords_a).all(-1), np.isfinite(coords_b).all(-1)
    uv_a, uv_b = cross_instance_matches(coords_a, mask_a, coords_b, mask_b, 10, 0.01, np.random.default_rng(0))
    np.testing.assert_array_equal(uv_a, [[3, 2]])
    np.testing.assert_array_equal(uv_b, [[9, 7]])


def test_shape_mismatch_is_a_clear_error():
    with pytest.raises(ValueError, match=r"\(M, 2\)"):
        best_match_errors(
            coordinate_image(),
            coordinate_image(),
            np.zeros((3, 2), int),
            np.zeros((2, 2), int),
            CAMERA,
            np.ones((H, W)),
        )


def test_a_baseline_model_is_scored_on_the_same_matches(pipeline, tmp_path):
    """``eval_descriptors.baseline_model``: the same network gives the same summary (the draws do
    not depend on the descriptors); an untrained one scores worse, and both reach eval.json."""
    import dataclasses
    import json

    import torch

    from shoepose.config import read_config
    from shoepose.descriptors.evaluation import evaluate_descriptors
    from shoepose.descriptors.network import build_descriptor_net, save_descriptor_net
    from shoepose.paths import ResultPaths

    paths = ResultPaths(pipeline / "results" / "ci")
    cfg = read_config(paths.config_yaml)
    same = dataclasses.replace(cfg.eval_descriptors, baseline_model=str(paths.descriptors_model))
    metrics = evaluate_descriptors(
        same, cfg.descriptors, paths.descriptors_model, paths.single_scenes_dir, tmp_path / "same"
    )
    for kind in ("within_scene", "across_instances"):
        assert metrics[f"baseline_{kind}_pixel_error_median"] == metrics[f"{kind}_pixel_error_median"]

    torch.manual_seed(0)
    untrained = tmp_path / "untrained.pt"
    save_descriptor_net(
        untrained, build_descriptor_net(dataclasses.replace(cfg.descriptors, weights=None)), cfg.descriptors
    )
    other = dataclasses.replace(cfg.eval_descriptors, baseline_model=str(untrained))
    metrics = evaluate_descriptors(
        other, cfg.descriptors, paths.descriptors_model, paths.single_scenes_dir, tmp_path / "other"
    )
    record = json.loads((tmp_path / "other" / "eval.json").read_text())
    assert record["baseline"]["model"] == str(untrained)
    assert record["baseline"]["within_scene"]["matches"] == record["within_scene"]["matches"] > 0
    assert metrics["baseline_within_scene_pixel_error_median"] != metrics["within_scene_pixel_error_median"]
    assert (tmp_path / "other" / "eval_cdf.png").stat().st_size > 0


def test_a_missing_baseline_model_is_named(pipeline, tmp_path):
    import dataclasses

    from shoepose.config import read_config
    from shoepose.descriptors.evaluation import evaluate_descriptors
    from shoepose.errors import DataFileError
    from shoepose.paths import ResultPaths

    paths = ResultPaths(pipeline / "results" / "ci")
    cfg = read_config(paths.config_yaml)
    missing = dataclasses.replace(cfg.eval_descriptors, baseline_model=str(tmp_path / "nowhere.pt"))
    with pytest.raises(DataFileError, match="nowhere.pt"):
        evaluate_descriptors(
            missing, cfg.descriptors, paths.descriptors_model, paths.single_scenes_dir, tmp_path / "out"
        )
    assert not (tmp_path / "out" / "eval.json").exists()
