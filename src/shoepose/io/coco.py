"""COCO instance annotations for the one class we detect, and the clutter scenes as COCO ground truth.

A COCO file (JSON)::

    {"images":      [{id, file_name, width, height, ...}],
     "annotations": [{id, image_id, category_id, segmentation, area, bbox, iscrowd}],
     "categories":  [{"id": 1, "name": "shoe"}]}

Ids count from 1. ``segmentation`` is a compressed RLE ``{"size": [H, W], "counts": str}`` that
pycocotools encodes from the Fortran-ordered uint8 mask (its ``counts`` bytes are decoded to a str
for JSON). ``area`` is the mask's pixel count; ``bbox`` is ``[x, y, w, h]``
in pixels as pycocotools computes it (a one-pixel mask is 1 wide). Extra keys in an image entry
(provenance) are allowed, as COCO allows them. In code a mask is (H, W) bool.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from pycocotools import mask as mask_utils

from shoepose.errors import DataFileError
from shoepose.io.bop import read_bop_scene
from shoepose.io.images import read_json, write_json

SHOE_CATEGORY = {"id": 1, "name": "shoe"}
IMAGE_KEYS = ("id", "file_name", "width", "height")
ANNOTATION_KEYS = ("id", "image_id", "category_id", "segmentation", "area", "bbox", "iscrowd")


def mask_to_rle(mask: np.ndarray) -> dict[str, Any]:
    """COCO RLE ``{"size": [H, W], "counts": str}`` of an (H, W) bool mask."""
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask: expected shape (H, W), got {mask.shape}")
    rle = mask_utils.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(n) for n in rle["size"]], "counts": rle["counts"].decode("ascii")}


def rle_to_mask(rle: dict[str, Any]) -> np.ndarray:
    """(H, W) bool mask of a COCO RLE (``counts`` str or bytes)."""
    return mask_utils.decode(rle).astype(bool)


def annotation(ann_id: int, image_id: int, mask: np.ndarray) -> dict[str, Any]:
    """The COCO annotation of one shoe instance with the (H, W) bool ``mask``."""
    rle = mask_to_rle(mask)
    return {
        "id": int(ann_id),
        "image_id": int(image_id),
        "category_id": SHOE_CATEGORY["id"],
        "segmentation": rle,
        "area": int(np.count_nonzero(mask)),
        "bbox": [float(v) for v in mask_utils.toBbox(rle)],
        "iscrowd": 0,
    }


def coco_dataset(images: list[dict[str, Any]], annotations: list[dict[str, Any]]) -> dict[str, Any]:
    """The COCO dict of ``images`` and ``annotations`` with our one category."""
    return {"images": images, "annotations": annotations, "categories": [dict(SHOE_CATEGORY)]}


def write_coco(path: str | Path, images: list[dict[str, Any]], annotations: list[dict[str, Any]]) -> None:
    """Write a COCO file (see the module docstring) atomically; ValueError on a repeated image or
    annotation id."""
    for section, entries in (("images", images), ("annotations", annotations)):
        repeated = _repeated_id(entries)
        if repeated is not None:
            raise ValueError(f"{path}: {section}: id {repeated} is used more than once")
    write_json(path, coco_dataset(images, annotations))


def _repeated_id(entries: list[dict[str, Any]]) -> Any:
    """The first id that occurs twice in ``entries``, or None. pycocotools indexes images and
    annotations by id: a repeated one silently replaces the other (and COCOeval scores against the
    survivor only)."""
    seen = set()
    for entry in entries:
        if entry["id"] in seen:
            return entry["id"]
        seen.add(entry["id"])
    return None


def _check_entries(path: Path, dataset: dict[str, Any], section: str, keys: tuple[str, ...]) -> None:
    entries = dataset.get(section)
    if not isinstance(entries, list):
        raise DataFileError(path, f"missing key '{section}' (a list)")
    for i, entry in enumerate(entries):
        missing = [key for key in keys if not isinstance(entry, dict) or key not in entry]
        if missing:
            raise DataFileError(path, f"{section}[{i}]: missing key '{missing[0]}'")


def read_coco(path: str | Path) -> dict[str, Any]:
    """The content of a COCO file, with its sections and the keys of their entries checked."""
    path = Path(path)
    dataset = read_json(path)
    if not isinstance(dataset, dict):
        raise DataFileError(path, "expected a COCO object with images, annotations and categories")
    _check_entries(path, dataset, "images", IMAGE_KEYS)
    _check_entries(path, dataset, "annotations", ANNOTATION_KEYS)
    _check_entries(path, dataset, "categories", ("id", "name"))
    for section in ("images", "annotations"):
        repeated = _repeated_id(dataset[section])
        if repeated is not None:
            raise DataFileError(path, f"{section}: id {repeated} is used more than once (ids must be unique)")
    return dataset


def bop_scenes_to_coco(clutter_dir: str | Path, min_visible_pixels: int) -> tuple[dict[str, Any], list[Path]]:
    """The BOP scenes under ``clutter_dir`` as a COCO ground-truth dict, and its image paths.

    Scenes are the sub-directories in name order; each BOP image is one COCO image (ids from 1 in
    scene, then im_id order) whose ``file_name`` is the absolute rgb path, with ``scene`` and
    ``im_id`` kept as provenance. Each ground-truth instance whose mask_visib has at least
    ``min_visible_pixels`` pixels, and at least one, is one annotation with that mask. The paths are in image-id order.
    """
    clutter_dir = Path(clutter_dir)
    scene_dirs = sorted(p for p in clutter_dir.iterdir() if p.is_dir()) if clutter_dir.is_dir() else []
    if not scene_dirs:
        raise DataFileError(clutter_dir, "expected a folder of BOP scene folders, found none")
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    paths: list[Path] = []
    for scene_dir in scene_dirs:
        scene = read_bop_scene(scene_dir)
        for im_id, bop_image in scene.images.items():
            image_id = len(images) + 1
            rgb_path = bop_image.rgb_path.resolve()
            images.append(
                {
                    "id": image_id,
                    "file_name": str(rgb_path),
                    "width": bop_image.camera.width,
                    "height": bop_image.camera.height,
                    "scene": scene_dir.name,
                    "im_id": im_id,
                }
            )
            paths.append(rgb_path)
            for gt_index in range(len(bop_image.gts)):
                mask = scene.mask_visib(im_id, gt_index)
                if np.count_nonzero(mask) >= max(min_visible_pixels, 1):
                    annotations.append(annotation(len(annotations) + 1, image_id, mask))
    return coco_dataset(images, annotations), paths
