"""The ``slic_crops`` stage: the crop dataset the SLIC resolution is tuned on (the report's Fig. 8).

Each detection of the trained Mask R-CNN on a composite val image that matches a ground-truth
instance (mask IoU >= 0.5, greedy by score, each ground truth used once) gives one crop: the RGB,
the ground-truth mask and the predicted mask cut to the detection's box, at the box's native size
and resized to ``size`` x ``size``.

Conventions, stated once:

- Images are (H, W, 3) uint8 RGB, masks (H, W) bool, boxes ``[x0, y0, x1, y1]`` float pixels as
  :func:`~shoepose.segmentation.maskrcnn.predict` returns them.
- The *pixel box* of a box is ``(x0, y0, x1, y1)`` ints: ``floor`` of the first corner, ``ceil``
  of the second, clipped to the image, at least one pixel wide and high. Its pixels are the
  half-open ranges ``rows y0:y1, columns x0:x1``.
- Resizing: RGB with area averaging when a side shrinks and bilinear interpolation otherwise; masks
  with nearest neighbour (OpenCV's ``INTER_NEAREST_EXACT``, pixel centres aligned).

``slic/crops.npz`` holds, for N crops (row i of every array is crop i):

- ``rgb`` (N, S, S, 3) uint8, ``gt`` and ``pred`` (N, S, S) bool: the resized crops;
- ``image_id`` (N,) int64, ``file_name`` (N,) str (relative to the val folder), ``image_hw`` (N, 2)
  int64 (the source image's height and width), ``box_xyxy`` (N, 4) float64 (the detector's box),
  ``box_int`` (N, 4) int64 (its pixel box), ``score`` (N,) float64 (the detection score) and
  ``iou`` (N,) float64 (the full-image mask IoU of the detection with its ground truth);
- the native-size crops, concatenated: ``native_offset`` (N + 1,) int64, and ``native_rgb``
  (P, 3) uint8, ``native_gt`` and ``native_pred`` (P,) bool, crop i being the pixels
  ``native_offset[i]:native_offset[i + 1]`` in row-major order of its pixel box
  (:func:`native_crop` reshapes them).
"""

from __future__ import annotations

import io
import logging
import math
import zipfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from shoepose.errors import DataFileError
from shoepose.io.coco import read_coco, rle_to_mask
from shoepose.io.images import atomic_write_bytes, read_rgb
from shoepose.segmentation.maskrcnn import Detection, mask_iou_matrix, predict

log = logging.getLogger(__name__)

MIN_MATCH_IOU = 0.5
CROP_KEYS = (
    "rgb", "gt", "pred", "image_id", "file_name", "image_hw", "box_xyxy", "box_int", "score", "iou",
    "native_offset", "native_rgb", "native_gt", "native_pred",
)  # fmt: skip

PredictFn = Callable[[Any, np.ndarray, float, float], list[Detection]]


# --------------------------------------------------------------------------- boxes and resizing


def pixel_box(box_xyxy: np.ndarray, image_hw: tuple[int, int]) -> tuple[int, int, int, int]:
    """The pixel box ``(x0, y0, x1, y1)`` (see the module docstring) of a (4,) float box in an image
    of ``image_hw = (H, W)`` pixels."""
    box = np.asarray(box_xyxy, dtype=np.float64)
    if box.shape != (4,) or not np.all(np.isfinite(box)):
        raise ValueError(f"box_xyxy: expected 4 finite numbers [x0, y0, x1, y1], got {box_xyxy!r}")
    height, width = image_hw
    x0 = min(max(math.floor(box[0]), 0), width - 1)
    y0 = min(max(math.floor(box[1]), 0), height - 1)
    x1 = max(min(math.ceil(box[2]), width), x0 + 1)
    y1 = max(min(math.ceil(box[3]), height), y0 + 1)
    return x0, y0, x1, y1


def resize_rgb(rgb: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """``rgb`` (h, w, 3) uint8 resized to ``size_hw = (h', w')``: area averaging where a side shrinks,
    bilinear otherwise."""
    shrinking = size_hw[0] < rgb.shape[0] or size_hw[1] < rgb.shape[1]
    interpolation = cv2.INTER_AREA if shrinking else cv2.INTER_LINEAR
    return cv2.resize(rgb, (size_hw[1], size_hw[0]), interpolation=interpolation)


def resize_mask(mask: np.ndarray, size_hw: tuple[int, int]) -> np.ndarray:
    """(h, w) bool ``mask`` resized to ``size_hw = (h', w')`` with nearest neighbour."""
    resized = cv2.resize(mask.astype(np.uint8), (size_hw[1], size_hw[0]), interpolation=cv2.INTER_NEAREST_EXACT)
    return resized.astype(bool)


def paste_crop(crop_mask: np.ndarray, box_int: tuple[int, int, int, int], image_hw: tuple[int, int]) -> np.ndarray:
    """The (H, W) bool image mask of a crop-space (h, w) bool mask: resized (nearest) to the pixel box
    ``box_int`` and placed there; False outside the box. ``image_hw = (H, W)``."""
    x0, y0, x1, y1 = box_int
    full = np.zeros(image_hw, dtype=bool)
    full[y0:y1, x0:x1] = resize_mask(crop_mask, (y1 - y0, x1 - x0))
    return full


# --------------------------------------------------------------------------- matching


def match_detections(
    detections: list[Detection], gt_masks: list[np.ndarray], min_iou: float = MIN_MATCH_IOU
) -> list[tuple[int, int, float]]:
    """``(detection index, ground-truth index, mask IoU)`` of each match, greedy by decreasing score:
    a detection takes the unused ground truth of highest IoU if that IoU is at least ``min_iou``."""
    if not detections or not gt_masks:
        return []
    iou = mask_iou_matrix([d.mask for d in detections], gt_masks)
    used = np.zeros(len(gt_masks), dtype=bool)
    matches = []
    for d in np.argsort([-det.score for det in detections], kind="stable"):
        candidates = np.where(used, -1.0, iou[d])
        g = int(np.argmax(candidates))
        if candidates[g] >= min_iou:
            used[g] = True
            matches.append((int(d), g, float(iou[d, g])))
    return matches


# --------------------------------------------------------------------------- the dataset


def build_crops(
    model: Any,
    coco_val_dir: str | Path,
    score_threshold: float,
    mask_threshold: float,
    size: int = 100,
    max_images: int | None = None,
    predict_fn: PredictFn = predict,
) -> dict[str, np.ndarray]:
    """The crop dataset (the arrays of the module docstring) of the COCO folder ``coco_val_dir``
    (``annotations.json`` + images), images in id order, the first ``max_images`` of them (all when
    None). ``predict_fn(model, rgb, score_threshold, mask_threshold)`` gives an image's detections
    (:func:`~shoepose.segmentation.maskrcnn.predict` by default; tests pass a stand-in). A match
    whose ground truth is empty inside the pixel box is left out, with a log line."""
    if size < 1:
        raise ValueError(f"size: expected a positive crop side in pixels, got {size}")
    coco_val_dir = Path(coco_val_dir)
    dataset = read_coco(coco_val_dir / "annotations.json")
    annotations: dict[int, list[dict[str, Any]]] = {}
    for ann in dataset["annotations"]:
        annotations.setdefault(ann["image_id"], []).append(ann)
    images = sorted(dataset["images"], key=lambda image: image["id"])[:max_images]

    rows: dict[str, list[Any]] = {key: [] for key in CROP_KEYS if key != "native_offset"}
    left_out = 0
    for image in images:
        rgb = read_rgb(coco_val_dir / image["file_name"])
        if rgb.shape[:2] != (image["height"], image["width"]):
            raise DataFileError(
                coco_val_dir / image["file_name"],
                f"image is {rgb.shape[1]}x{rgb.shape[0]}, annotations say {image['width']}x{image['height']}",
            )
        gt_masks = [rle_to_mask(ann["segmentation"]) for ann in annotations.get(image["id"], [])]
        detections = predict_fn(model, rgb, score_threshold, mask_threshold)
        for d, g, iou in match_detections(detections, gt_masks):
            box = pixel_box(detections[d].box_xyxy, rgb.shape[:2])
            x0, y0, x1, y1 = box
            crop_gt = gt_masks[g][y0:y1, x0:x1]
            small_gt = resize_mask(crop_gt, (size, size))
            if not crop_gt.any() or not small_gt.any():
                left_out += 1
                continue
            crop_rgb, crop_pred = rgb[y0:y1, x0:x1], detections[d].mask[y0:y1, x0:x1]
            rows["rgb"].append(resize_rgb(crop_rgb, (size, size)))
            rows["gt"].append(small_gt)
            rows["pred"].append(resize_mask(crop_pred, (size, size)))
            rows["image_id"].append(image["id"])
            rows["file_name"].append(image["file_name"])
            rows["image_hw"].append(rgb.shape[:2])
            rows["box_xyxy"].append(np.asarray(detections[d].box_xyxy, dtype=np.float64))
            rows["box_int"].append(box)
            rows["score"].append(detections[d].score)
            rows["iou"].append(iou)
            rows["native_rgb"].append(crop_rgb.reshape(-1, 3))
            rows["native_gt"].append(crop_gt.reshape(-1))
            rows["native_pred"].append(crop_pred.reshape(-1))
    if left_out:
        log.info("slic_crops: left out %d matches whose ground truth is empty inside the box", left_out)
    return _as_arrays(rows, size)


def _as_arrays(rows: dict[str, list[Any]], size: int) -> dict[str, np.ndarray]:
    lengths = [len(pixels) for pixels in rows["native_gt"]]
    return {
        "rgb": np.asarray(rows["rgb"], dtype=np.uint8).reshape(-1, size, size, 3),
        "gt": np.asarray(rows["gt"], dtype=bool).reshape(-1, size, size),
        "pred": np.asarray(rows["pred"], dtype=bool).reshape(-1, size, size),
        "image_id": np.asarray(rows["image_id"], dtype=np.int64),
        "file_name": np.asarray(rows["file_name"], dtype=str),
        "image_hw": np.asarray(rows["image_hw"], dtype=np.int64).reshape(-1, 2),
        "box_xyxy": np.asarray(rows["box_xyxy"], dtype=np.float64).reshape(-1, 4),
        "box_int": np.asarray(rows["box_int"], dtype=np.int64).reshape(-1, 4),
        "score": np.asarray(rows["score"], dtype=np.float64),
        "iou": np.asarray(rows["iou"], dtype=np.float64),
        "native_offset": np.concatenate([[0], np.cumsum(lengths, dtype=np.int64)]).astype(np.int64),
        "native_rgb": np.concatenate(rows["native_rgb"] or [np.zeros((0, 3), np.uint8)]),
        "native_gt": np.concatenate(rows["native_gt"] or [np.zeros(0, bool)]),
        "native_pred": np.concatenate(rows["native_pred"] or [np.zeros(0, bool)]),
    }


def native_crop(crops: dict[str, np.ndarray], i: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Crop ``i`` at its box's native size: RGB (h, w, 3) uint8, ground truth and prediction (h, w) bool."""
    x0, y0, x1, y1 = (int(v) for v in crops["box_int"][i])
    pixels = slice(int(crops["native_offset"][i]), int(crops["native_offset"][i + 1]))
    shape = (y1 - y0, x1 - x0)
    return (
        crops["native_rgb"][pixels].reshape(*shape, 3),
        crops["native_gt"][pixels].reshape(shape),
        crops["native_pred"][pixels].reshape(shape),
    )


def write_crops(path: str | Path, crops: dict[str, np.ndarray]) -> None:
    """Write the crop dataset to ``path`` (compressed ``.npz``) atomically."""
    missing = [key for key in CROP_KEYS if key not in crops]
    if missing:
        raise ValueError(f"crops: missing arrays {missing}")
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **{key: crops[key] for key in CROP_KEYS})
    atomic_write_bytes(path, buffer.getvalue())


def read_crops(path: str | Path) -> dict[str, np.ndarray]:
    """The crop dataset in ``path``, its arrays and their lengths checked."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as archive:
            crops = {key: archive[key] for key in archive.files}
    except (OSError, ValueError, zipfile.BadZipFile) as error:
        raise DataFileError(path, f"not a readable .npz file ({error})") from None
    missing = [key for key in CROP_KEYS if key not in crops]
    if missing:
        raise DataFileError(path, f"missing arrays {missing}")
    n = len(crops["rgb"])
    offsets = crops["native_offset"]
    wrong = [key for key in CROP_KEYS if not key.startswith("native_") and len(crops[key]) != n]
    if len(offsets) != n + 1:
        wrong.append("native_offset")
    else:
        wrong += [key for key in ("native_rgb", "native_gt", "native_pred") if len(crops[key]) != offsets[-1]]
    if wrong:
        raise DataFileError(path, f"arrays {wrong} disagree with the {n} crops of 'rgb' and their native_offset")
    return crops
