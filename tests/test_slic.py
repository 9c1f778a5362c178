"""SLIC refinement (Algorithm 1), the mask loss, the k search and the crop dataset, on hand-made data."""

import dataclasses
import json

import numpy as np
import pytest
from skimage.segmentation import slic

from shoepose.config import compose
from shoepose.errors import ConfigError, DataFileError
from shoepose.io.coco import annotation, write_coco
from shoepose.io.images import write_rgb
from shoepose.segmentation.maskrcnn import Detection
from shoepose.segmentation.slic import MaskStats, mask_loss, mask_stats, refine_detection, refine_mask
from shoepose.segmentation.slic_crops import (
    build_crops,
    match_detections,
    native_crop,
    paste_crop,
    pixel_box,
    read_crops,
    write_crops,
)
from shoepose.segmentation.slic_search import (
    DESCENT,
    GRID,
    AverageLoss,
    average_loss,
    grid_values,
    run_search,
    sample_indices,
    search_k,
)

SLIC = compose(["profile=demo"]).slic  # the report's search: 30 ks over [0, 1000], descent in [250, 550]


def shoe_image(height=60, width=80, seed=0):
    """A noisy grey background with a red ellipse (the 'shoe'); returns (rgb, ellipse mask)."""
    rng = np.random.default_rng(seed)
    rows, cols = np.mgrid[:height, :width]
    shoe = ((rows - height / 2) / (height / 3)) ** 2 + ((cols - width / 2) / (width / 3)) ** 2 <= 1
    rgb = np.where(shoe[..., None], [200, 40, 30], [90, 90, 90]) + rng.normal(0, 6, (height, width, 3))
    return np.clip(rgb, 0, 255).astype(np.uint8), shoe


# --------------------------------------------------------------------------- refinement


def test_refined_mask_is_the_union_of_the_superpixels_it_touches():
    rgb, shoe = shoe_image()
    mask = shoe.copy()
    mask[:, 40:] = False  # the detector missed the right half
    refined = refine_mask(rgb, mask, n_segments=50, compactness=10.0, sigma=0.0)
    labels = slic(rgb, n_segments=50, compactness=10.0, sigma=0, convert2lab=True, start_label=0, channel_axis=-1)
    assert refined.dtype == bool and refined.shape == mask.shape
    assert np.all(refined[mask])
    np.testing.assert_array_equal(refined, np.isin(labels, np.unique(labels[mask])))
    assert refined.sum() > mask.sum()


def test_empty_full_and_k0_masks():
    rgb, shoe = shoe_image()
    empty, full = np.zeros_like(shoe), np.ones_like(shoe)
    assert not refine_mask(rgb, empty, 50, 10.0, 0.0).any()
    assert refine_mask(rgb, full, 50, 10.0, 0.0).all()
    unchanged = refine_mask(rgb, shoe, 0, 10.0, 0.0)
    np.testing.assert_array_equal(unchanged, shoe)
    assert unchanged is not shoe


def test_refine_mask_rejects_bad_input():
    rgb, shoe = shoe_image()
    with pytest.raises(ValueError, match="uint8"):
        refine_mask(rgb.astype(np.float32), shoe, 50, 10.0, 0.0)
    with pytest.raises(ValueError, match=r"\(60, 80\) bool"):
        refine_mask(rgb, shoe[:10], 50, 10.0, 0.0)
    with pytest.raises(ValueError, match="k >= 0"):
        refine_mask(rgb, shoe, -1, 10.0, 0.0)
    with pytest.raises(ConfigError, match="slic.colour_space = 'hsv'"):
        compose(["slic.colour_space=hsv"])


@pytest.mark.parametrize("mode", ["resize100", "native"])
def test_refine_detection_contains_the_mask_and_keeps_the_outside(mode):
    rgb, shoe = shoe_image(90, 120)
    mask = shoe.copy()
    mask[:, 60:] = False
    mask[0, 0] = True  # outside the box
    box = np.array([18.4, 13.2, 101.0, 76.7])
    refined = refine_detection(rgb, box, mask, dataclasses.replace(SLIC, n_segments=60, mode=mode))
    x0, y0, x1, y1 = pixel_box(box, rgb.shape[:2])
    outside = np.ones_like(mask)
    outside[y0:y1, x0:x1] = False
    assert refined.shape == mask.shape and np.all(refined[mask])
    np.testing.assert_array_equal(refined[outside], mask[outside])
    assert refined.sum() > mask.sum()


# --------------------------------------------------------------------------- the loss


def test_mask_loss_by_hand():
    gt = np.zeros((4, 4), bool)
    gt[1:3, 1:3] = True  # n = 4
    refined = np.zeros((4, 4), bool)
    refined[1:3, 1] = True
    refined[1, 2] = True  # 3 of the 4 ground-truth pixels: m = 1
    refined[0, 0] = refined[3, 3] = True  # e = 2
    assert mask_stats(refined, gt) == MaskStats(missing=1, extra=2, n_gt=4, iou=3 / 6)
    assert mask_loss(refined, gt) == pytest.approx((25 * 1 + 2) / 4)
    assert mask_loss(refined, gt, weight_missing=1) == pytest.approx(3 / 4)
    assert mask_loss(gt, gt) == 0.0
    assert mask_loss(np.zeros_like(gt), gt) == pytest.approx(25.0)
    assert mask_loss(np.ones_like(gt), gt) == pytest.approx(12 / 4)
    with pytest.raises(ValueError, match="empty ground-truth"):
        mask_loss(refined, np.zeros_like(gt))
    with pytest.raises(ValueError, match="differ in shape"):
        mask_loss(refined, gt[:3])


# --------------------------------------------------------------------------- the search


def parabola(seed, minimum=407):
    """avgLoss-like: 0.6 at ``minimum``, rising by 0.1 over 90 ks, plus seeded noise far below one step."""
    noise = np.random.default_rng(seed).uniform(0, 1e-7, 1001)
    return lambda k: 0.6 + 1.25e-5 * (k - minimum) ** 2 + noise[k]


@pytest.mark.parametrize("window_from_grid", [False, True])
def test_search_finds_the_minimum_and_records_every_evaluation(window_from_grid):
    settings = dataclasses.replace(SLIC, window_from_grid=window_from_grid)
    loss, calls = parabola(seed=1), []

    def recorded(k):
        calls.append(k)
        return loss(k)

    result = search_k(recorded, settings)
    assert result.best_k == 407 and result.best_loss == pytest.approx(loss(407))
    assert [e.k for e in result.evaluations] == calls
    assert len(set(calls)) == len(calls)
    assert [e.avg_loss for e in result.evaluations] == [loss(k) for k in calls]
    grid = grid_values(settings)
    assert len(grid) == 30 and grid[0] == 0 and grid[-1] == 1000 and grid[1] == 34
    assert [e.phase for e in result.evaluations] == [GRID] * 30 + [DESCENT] * (len(calls) - 30)
    low, high = result.window
    assert all(low <= e.k <= high for e in result.evaluations[30:])
    if not window_from_grid:
        assert result.window == (250, 550) and calls[30:32] == [330, 333]


def test_search_is_deterministic_and_returns_the_best_of_all_evaluations():
    settings = dataclasses.replace(SLIC, max_iterations=3)
    assert search_k(parabola(seed=2), settings) == search_k(parabola(seed=2), settings)
    # A grid point that beats everything the descent sees is still the answer.
    result = search_k(lambda k: -1.0 if k == 34 else parabola(seed=2)(k), settings)
    assert result.best_k == 34 and result.best_loss == -1.0


# --------------------------------------------------------------------------- the crop dataset

HEIGHT, WIDTH = 40, 60


def rect(y0, y1, x0, x1):
    mask = np.zeros((HEIGHT, WIDTH), bool)
    mask[y0:y1, x0:x1] = True
    return mask


@pytest.fixture
def coco_val(tmp_path):
    """One 40 x 60 val image with shoes A (rows 5:15, cols 10:30) and B (rows 20:36, cols 36:52)."""
    rgb = np.random.default_rng(3).integers(0, 256, (HEIGHT, WIDTH, 3), dtype=np.uint8)
    write_rgb(tmp_path / "images" / "000007.png", rgb)
    image = {"id": 7, "file_name": "images/000007.png", "width": WIDTH, "height": HEIGHT}
    a, b = rect(5, 15, 10, 30), rect(20, 36, 36, 52)
    write_coco(tmp_path / "annotations.json", [image], [annotation(1, 7, a), annotation(2, 7, b)])
    detections = [
        Detection(0.7, np.array([9.0, 4.0, 31.0, 16.0]), rect(5, 15, 11, 30)),  # A again: A is taken
        Detection(0.8, np.array([36.0, 20.0, 52.0, 36.0]), rect(20, 36, 37, 52)),  # B, IoU 15/16
        Detection(0.9, np.array([10.2, 4.7, 29.5, 15.0]), a),  # A, IoU 1
        Detection(0.95, np.array([0.0, 30.0, 8.0, 40.0]), rect(30, 40, 0, 8)),  # nothing
    ]
    return tmp_path, rgb, (a, b), detections


def test_pixel_box_and_paste():
    assert pixel_box(np.array([10.2, 4.7, 29.5, 15.0]), (HEIGHT, WIDTH)) == (10, 4, 30, 15)
    assert pixel_box(np.array([-3.2, 5.5, 70.1, 39.9]), (HEIGHT, WIDTH)) == (0, 5, 60, 40)
    assert pixel_box(np.array([10.0, 10.0, 10.0, 10.0]), (HEIGHT, WIDTH)) == (10, 10, 11, 11)
    with pytest.raises(ValueError, match="4 finite numbers"):
        pixel_box(np.array([0.0, 1.0, 2.0]), (HEIGHT, WIDTH))
    crop = np.zeros((2, 2), bool)
    crop[0, 1] = True  # the top-right quarter of a 4 x 6 box at x0 = 3, y0 = 2
    expected = np.zeros((HEIGHT, WIDTH), bool)
    expected[2:4, 6:9] = True
    np.testing.assert_array_equal(paste_crop(crop, (3, 2, 9, 6), (HEIGHT, WIDTH)), expected)


def test_match_detections_is_greedy_by_score():
    a, b = rect(5, 15, 10, 30), rect(20, 36, 36, 52)
    weaker, stronger = Detection(0.5, np.zeros(4), a), Detection(0.6, np.zeros(4), rect(5, 15, 12, 30))
    assert match_detections([weaker, stronger], [b, a]) == [(1, 1, pytest.approx(0.9))]
    assert match_detections([], [a]) == [] and match_detections([weaker], []) == []


def test_build_crops_boxes_sizes_and_mapping_back(coco_val, tmp_path):
    folder, rgb, (a, b), detections = coco_val
    seen = []

    def fake_predict(model, image, score_threshold, mask_threshold):
        seen.append((model, image.shape, score_threshold, mask_threshold))
        return detections

    crops = build_crops("model", folder, 0.5, 0.4, size=16, predict_fn=fake_predict)
    assert seen == [("model", (HEIGHT, WIDTH, 3), 0.5, 0.4)]
    assert crops["rgb"].shape == (2, 16, 16, 3) and crops["gt"].shape == crops["pred"].shape == (2, 16, 16)
    assert crops["score"].tolist() == [0.9, 0.8]
    np.testing.assert_allclose(crops["iou"], [1.0, 15 / 16])
    assert crops["box_int"].tolist() == [[10, 4, 30, 15], [36, 20, 52, 36]]
    np.testing.assert_array_equal(crops["box_xyxy"][0], detections[2].box_xyxy)
    assert crops["image_id"].tolist() == [7, 7] and crops["file_name"].tolist() == ["images/000007.png"] * 2
    assert crops["image_hw"].tolist() == [[HEIGHT, WIDTH]] * 2

    for i, (gt_mask, det) in enumerate([(a, detections[2]), (b, detections[1])]):
        x0, y0, x1, y1 = crops["box_int"][i]
        native_rgb, native_gt, native_pred = native_crop(crops, i)
        np.testing.assert_array_equal(native_rgb, rgb[y0:y1, x0:x1])
        box = (int(x0), int(y0), int(x1), int(y1))
        np.testing.assert_array_equal(paste_crop(native_gt, box, (HEIGHT, WIDTH)), gt_mask)
        np.testing.assert_array_equal(paste_crop(native_pred, box, (HEIGHT, WIDTH)), det.mask)
    # B's box is 16 x 16, so its resized crop is its native crop and maps back exactly.
    np.testing.assert_array_equal(crops["rgb"][1], rgb[20:36, 36:52])
    np.testing.assert_array_equal(paste_crop(crops["pred"][1], (36, 20, 52, 36), (HEIGHT, WIDTH)), detections[1].mask)

    write_crops(tmp_path / "slic" / "crops.npz", crops)
    back = read_crops(tmp_path / "slic" / "crops.npz")
    assert back.keys() == crops.keys()
    for key in crops:
        np.testing.assert_array_equal(back[key], crops[key])
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(DataFileError, match="bad.npz"):
        read_crops(tmp_path / "bad.npz")


# --------------------------------------------------------------------------- avgLoss and the stage


@pytest.fixture
def small_crops():
    """Six 32 x 32 crops of shoe images whose predicted mask misses the shoe's right third."""
    rgbs, gts, preds = [], [], []
    for seed in range(6):
        rgb, shoe = shoe_image(32, 32, seed)
        pred = shoe.copy()
        pred[:, 21:] = False
        rgbs.append(rgb), gts.append(shoe), preds.append(pred)
    n = len(rgbs)
    return {
        "rgb": np.array(rgbs), "gt": np.array(gts), "pred": np.array(preds),
        "box_int": np.tile([0, 0, 32, 32], (n, 1)),
        "native_offset": np.arange(n + 1) * 32 * 32,
        "native_rgb": np.concatenate([r.reshape(-1, 3) for r in rgbs]),
        "native_gt": np.concatenate([g.reshape(-1) for g in gts]),
        "native_pred": np.concatenate([p.reshape(-1) for p in preds]),
    }  # fmt: skip


def test_average_loss_sample_and_cache(small_crops):
    settings = dataclasses.replace(SLIC, sample_size=4)
    indices = sample_indices(6, settings.sample_size, seed=5)
    np.testing.assert_array_equal(indices, sample_indices(6, 4, seed=5))
    assert len(set(indices.tolist())) == 4
    assert sample_indices(6, 100, seed=5).tolist() == list(range(6))
    unrefined = np.mean([mask_loss(small_crops["pred"][i], small_crops["gt"][i]) for i in indices])
    assert average_loss(small_crops, 0, settings, indices) == pytest.approx(unrefined)
    cached = AverageLoss(small_crops, settings, indices)
    assert cached(20) == average_loss(small_crops, 20, settings, indices) < unrefined
    first = cached.stats(20)
    cached(20)
    assert cached.stats(20) is first and list(cached.cache) == [20]


def test_run_search_writes_its_files(small_crops, tmp_path):
    settings = dataclasses.replace(SLIC,
        sample_size=5, grid_points=4, grid_range=(0, 60), window=(10, 50), descent_starts=(20, 23),
        max_iterations=2, examples=2,
    )  # fmt: skip
    metrics = run_search(small_crops, settings, tmp_path)
    search = json.loads((tmp_path / "search.json").read_text())
    assert (tmp_path / "loss_curve.png").stat().st_size > 0 and (tmp_path / "examples.png").stat().st_size > 0
    evaluations = search["evaluations"]
    assert [e["k"] for e in evaluations[:4]] == [0, 20, 40, 60] and evaluations[4]["phase"] == DESCENT
    best = min(evaluations, key=lambda e: (e["avg_loss"], e["k"]))
    assert search["k_star"] == best["k"] == metrics["k_star"] and search["avg_loss_k_star"] == best["avg_loss"]
    assert search["avg_loss_unrefined"] == evaluations[0]["avg_loss"] > search["avg_loss_k_star"]
    refined = search["at_k_star"]["refined"]
    assert refined["avg_loss"] == pytest.approx(25 * refined["missing_fraction"] + refined["extra_fraction"])
    native = search["native_size_comparison"]
    assert set(native) == {"k", "unrefined", "resize100", "native"} and native["native"]["ms_per_instance"] > 0
    assert metrics["avg_loss_refined"] == search["avg_loss_k_star"]


def test_run_search_on_no_crops_is_a_documented_empty_result(small_crops, tmp_path):
    empty = {key: value[:0] for key, value in small_crops.items()}
    assert run_search(empty, SLIC, tmp_path) == {"n_crops": 0.0}
    search = json.loads((tmp_path / "search.json").read_text())
    assert search["n_crops"] == 0 and search["k_star"] is None and search["evaluations"] == []
    assert (tmp_path / "loss_curve.png").stat().st_size > 0 and (tmp_path / "examples.png").stat().st_size > 0
