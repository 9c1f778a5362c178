"""Mask R-CNN: build, train (loss falls, resume repeats an uninterrupted run), load, predict.

The data is a tiny COCO folder of coloured ellipses ("shoes") on a noisy grey texture, 128x96.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch
from pycocotools import mask as mask_utils
from recording_run import RecordingRun

from shoepose.config import compose
from shoepose.errors import DataFileError
from shoepose.segmentation.maskrcnn import (
    Detection,
    build_maskrcnn,
    drop_duplicates,
    load_maskrcnn,
    predict,
    train_maskrcnn,
)
from shoepose.segmentation.maskrcnn_eval import shoe_free_detections

WIDTH, HEIGHT = 128, 96


def _texture(rng: np.random.Generator) -> np.ndarray:
    noise = rng.normal(0, 12, (HEIGHT // 8, WIDTH // 8, 3))
    return np.clip(150 + cv2.resize(noise, (WIDTH, HEIGHT)), 0, 255).astype(np.uint8)


def _write_coco(split_dir: Path, num_images: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    (split_dir / "images").mkdir(parents=True)
    images, annotations = [], []
    for image_id in range(1, num_images + 1):
        rgb = _texture(rng)
        masks = []
        for _ in range(int(rng.integers(1, 3))):
            mask = np.zeros((HEIGHT, WIDTH), np.uint8)
            centre = (int(rng.integers(25, WIDTH - 25)), int(rng.integers(20, HEIGHT - 20)))
            axes = (int(rng.integers(12, 22)), int(rng.integers(7, 12)))
            cv2.ellipse(mask, centre, axes, float(rng.uniform(0, 180)), 0, 360, 1, -1)
            rgb[mask > 0] = rng.integers(0, 255, 3)
            masks = [m & (1 - mask) for m in masks] + [mask]
        name = f"images/{image_id:06d}.png"
        cv2.imwrite(str(split_dir / name), rgb[:, :, ::-1])
        images.append({"id": image_id, "file_name": name, "width": WIDTH, "height": HEIGHT})
        for mask in masks:
            rle = mask_utils.encode(np.asfortranarray(mask))
            bbox = [float(v) for v in mask_utils.toBbox(rle)]
            rle["counts"] = rle["counts"].decode()
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": 1,
                    "segmentation": rle,
                    "area": float(mask.sum()),
                    "bbox": bbox,
                    "iscrowd": 0,
                }
            )
    categories = [{"id": 1, "name": "shoe"}]
    (split_dir / "annotations.json").write_text(
        json.dumps({"images": images, "annotations": annotations, "categories": categories})
    )


@pytest.fixture(scope="module")
def coco_dir(tmp_path_factory) -> Path:
    split_dir = tmp_path_factory.mktemp("coco") / "train"
    _write_coco(split_dir, num_images=4, seed=0)
    return split_dir


@pytest.fixture(scope="module")
def ci_cfg():
    cfg = compose(["profile=ci"]).maskrcnn
    return dataclasses.replace(cfg, device="cpu", min_size=HEIGHT, max_size=WIDTH, log_every=1)


@pytest.fixture(scope="module")
def trained(ci_cfg, coco_dir, tmp_path_factory):
    """20 iterations on the 4 images: (config, out_dir, recorded run, returned metrics)."""
    cfg = dataclasses.replace(ci_cfg, iterations=20, lr_steps=[16], warmup_iterations=3, checkpoint_every=10)
    out_dir = tmp_path_factory.mktemp("trained")
    run = RecordingRun()
    metrics = train_maskrcnn(cfg, coco_dir, out_dir, run=run)
    return cfg, out_dir, run, metrics


def test_training_lowers_the_loss_and_logs_every_step(trained):
    cfg, out_dir, run, metrics = trained
    assert [step for step, _ in run.metrics] == list(range(1, 21))
    assert {"loss", "loss_mask", "loss_classifier", "loss_objectness", "lr"} <= set(run.metrics[0][1])
    losses = [values["loss"] for _, values in run.metrics]
    assert np.mean(losses[-5:]) < 0.8 * np.mean(losses[:5])
    assert metrics["iterations"] == 20 and metrics["seconds"] > 0 and metrics["images_per_second"] > 0
    assert run.metrics[-1][1]["lr"] == pytest.approx(cfg.base_lr * cfg.gamma)


def test_files_load_with_weights_only(trained):
    cfg, out_dir, _, _ = trained
    checkpoint = torch.load(out_dir / "checkpoint.pt", weights_only=True)
    assert checkpoint["iteration"] == 20 and set(checkpoint["rng"]) >= {"torch"}
    model, stored = load_maskrcnn(out_dir / "model.pt", expected_cfg=cfg)
    assert stored == cfg and not model.training


def test_the_imagenet_checkpoint_is_recorded_in_the_model_file_and_the_run(trained):
    cfg, out_dir, run, _ = trained
    assert cfg.weights == "imagenet"
    record = torch.load(out_dir / "model.pt", weights_only=True)["imagenet_weights"]
    assert record == run.params["imagenet_weights"]
    assert record["file"] == "efficientnet-lite0-57934424.pth" and len(record["sha256"]) == 64


def _final_state(out_dir: Path) -> tuple[dict, dict]:
    checkpoint = torch.load(out_dir / "checkpoint.pt", weights_only=True)
    return checkpoint, torch.load(out_dir / "model.pt", weights_only=True)["state_dict"]


def test_resumed_run_ends_where_an_uninterrupted_one_does(ci_cfg, coco_dir, tmp_path):
    cfg = dataclasses.replace(ci_cfg, iterations=6, lr_steps=[4], warmup_iterations=2, checkpoint_every=3)
    train_maskrcnn(cfg, coco_dir, tmp_path / "straight")
    with pytest.raises(KeyboardInterrupt):  # stops after step 4, the checkpoint is at 3
        train_maskrcnn(cfg, coco_dir, tmp_path / "resumed", run=RecordingRun(stop_after=4))
    assert torch.load(tmp_path / "resumed" / "checkpoint.pt", weights_only=True)["iteration"] == 3
    resumed_run = RecordingRun()
    train_maskrcnn(cfg, coco_dir, tmp_path / "resumed", run=resumed_run)
    assert [step for step, _ in resumed_run.metrics] == [4, 5, 6]

    straight, straight_weights = _final_state(tmp_path / "straight")
    resumed, resumed_weights = _final_state(tmp_path / "resumed")
    assert resumed["iteration"] == straight["iteration"] == 6
    assert resumed["scheduler"]["_last_lr"] == pytest.approx(straight["scheduler"]["_last_lr"])
    for name, value in straight_weights.items():
        torch.testing.assert_close(resumed_weights[name], value, rtol=1e-4, atol=1e-5, msg=name)


def test_resume_refuses_a_checkpoint_of_other_settings(trained, coco_dir, tmp_path):
    cfg, out_dir, _, _ = trained
    other = tmp_path / "other"
    other.mkdir()
    (other / "checkpoint.pt").write_bytes((out_dir / "checkpoint.pt").read_bytes())
    with pytest.raises(DataFileError, match="base_lr"):
        train_maskrcnn(dataclasses.replace(cfg, base_lr=cfg.base_lr * 2), coco_dir, other)


def test_predict_finds_nothing_on_an_empty_table(ci_cfg):
    torch.manual_seed(0)
    untrained = build_maskrcnn(ci_cfg)  # its class scores stay near 0.5
    empty = _texture(np.random.default_rng(7))
    assert predict(untrained, empty, score_threshold=0.9, mask_threshold=0.5) == []


def test_predict_gives_full_resolution_detections_best_first(trained, coco_dir):
    _, out_dir, _, _ = trained
    model, _ = load_maskrcnn(out_dir / "model.pt")
    rgb = cv2.imread(str(coco_dir / "images" / "000001.png"))[:, :, ::-1].copy()
    detections = predict(model, rgb, score_threshold=0.0, mask_threshold=0.5)
    assert detections, "a threshold of 0 keeps every detection"
    assert min(d.score for d in detections) < 0.05, "boxes below torchvision's own threshold pass too"
    assert model.roi_heads.score_thresh == 0.05, "predict restores the model's box threshold"
    assert all(isinstance(d, Detection) for d in detections)
    assert [d.score for d in detections] == sorted((d.score for d in detections), reverse=True)
    assert all(
        d.mask.shape == (HEIGHT, WIDTH) and d.mask.dtype == bool and d.box_xyxy.shape == (4,) for d in detections
    )


def _box_detection(score, top, left, height, width):
    mask = np.zeros((10, 10), dtype=bool)
    mask[top : top + height, left : left + width] = True
    return Detection(score, np.array([left, top, left + width, top + height], float), mask)


def test_drop_duplicates_keeps_the_best_of_overlapping_masks():
    best = _box_detection(0.9, 0, 0, 4, 4)  # 16 pixels
    duplicate = _box_detection(0.8, 0, 1, 4, 4)  # IoU 12 / 20 = 0.6 with best
    neighbour = _box_detection(0.7, 0, 3, 4, 4)  # IoU 4 / 28 with best, 8 / 24 = 0.33 with duplicate
    apart = _box_detection(0.6, 6, 6, 3, 3)
    detections = [best, duplicate, neighbour, apart]
    assert drop_duplicates(detections, 0.5) == [best, neighbour, apart]
    assert drop_duplicates(detections, 0.1) == [best, apart]  # neighbour overlaps best by 0.14
    assert drop_duplicates(detections, 1.0) == detections
    assert drop_duplicates([], 0.4) == []
    with pytest.raises(ValueError, match="max_mask_iou.*got 0"):
        drop_duplicates(detections, 0)


@pytest.mark.parametrize(
    "image, words",
    [
        (np.zeros((HEIGHT, WIDTH, 3), np.float32), "float32"),
        (np.zeros((HEIGHT, WIDTH), np.uint8), "(96, 128)"),
        (np.zeros((HEIGHT, WIDTH, 4), np.uint8), "(96, 128, 4)"),
    ],
)
def test_predict_rejects_images_of_wrong_shape_or_dtype(ci_cfg, image, words):
    model = build_maskrcnn(ci_cfg)
    with pytest.raises(ValueError, match=r"\(H, W, 3\) uint8") as error:
        predict(model, image, 0.5, 0.5)
    assert words in str(error.value)


def test_absent_weights_file_is_a_data_file_error(ci_cfg, tmp_path):
    with pytest.raises(DataFileError, match="not found") as error:
        build_maskrcnn(dataclasses.replace(ci_cfg, weights=str(tmp_path / "absent.pt")))
    assert error.value.path == tmp_path / "absent.pt"


def test_backbone_weights_load_and_heads_keep_their_init(ci_cfg, tmp_path):
    source = build_maskrcnn(ci_cfg)
    source.roi_heads.box_predictor.cls_score = torch.nn.Linear(ci_cfg.box_head_dim, 91)  # a COCO-sized classifier
    path = tmp_path / "coco_like.pt"
    torch.save(source.state_dict(), path)
    torch.manual_seed(1)
    model = build_maskrcnn(dataclasses.replace(ci_cfg, weights=str(path)))
    for name, value in source.backbone.state_dict().items():
        torch.testing.assert_close(model.backbone.state_dict()[name], value, msg=name)
    assert model.roi_heads.box_predictor.cls_score.weight.shape == (2, ci_cfg.box_head_dim)


def test_model_file_of_another_architecture_is_refused(trained, tmp_path):
    cfg, out_dir, _, _ = trained
    backbone = "efficientnet_lite1" if cfg.backbone != "efficientnet_lite1" else "efficientnet_lite0"
    other = dataclasses.replace(cfg, backbone=backbone, mask_resolution=14)
    with pytest.raises(DataFileError, match="backbone") as error:
        load_maskrcnn(out_dir / "model.pt", expected_cfg=other)
    assert "mask_resolution" in str(error.value) and "norm" not in str(error.value)


def test_missing_or_corrupt_model_file_is_a_data_file_error(tmp_path):
    with pytest.raises(DataFileError, match="not found"):
        load_maskrcnn(tmp_path / "model.pt")
    (tmp_path / "model.pt").write_bytes(b"not a torch file")
    with pytest.raises(DataFileError, match="corrupt"):
        load_maskrcnn(tmp_path / "model.pt")


def test_shoe_free_images_count_the_detections_the_pose_stages_would_take(trained, tmp_path):
    _, out_dir, _, _ = trained
    model, _ = load_maskrcnn(out_dir / "model.pt")
    folder = tmp_path / "rooms"
    folder.mkdir()
    rng = np.random.default_rng(3)
    for name in ("a.png", "b.jpg"):
        cv2.imwrite(str(folder / name), cv2.resize(_texture(rng), (2 * WIDTH, 2 * HEIGHT)))
    (folder / "notes.txt").write_text("not an image")
    detection = dataclasses.replace(compose(["profile=ci"]).detection, score_threshold=0.0, duplicate_mask_iou=1.0)
    counted, examples = shoe_free_detections(model, folder, WIDTH, detection)
    assert sorted(counted["images"]) == ["a.png", "b.jpg"]
    assert [rgb.shape for rgb, _ in examples] == [(HEIGHT, WIDTH, 3)] * 2
    half = cv2.resize(cv2.imread(str(folder / "a.png"))[:, :, ::-1], (WIDTH, HEIGHT), interpolation=cv2.INTER_AREA)
    expected = predict(model, half, 0.0, detection.mask_threshold)
    assert counted["images"]["a.png"] == [round(d.score, 4) for d in expected]
    assert counted["detections"] == sum(len(v) for v in counted["images"].values()) > 0
    strict = dataclasses.replace(detection, score_threshold=1.0)
    assert shoe_free_detections(model, folder, WIDTH, strict)[0]["detections"] == 0
    with pytest.raises(DataFileError, match="shoe_free_dir"):
        shoe_free_detections(model, tmp_path / "absent", WIDTH, detection)
