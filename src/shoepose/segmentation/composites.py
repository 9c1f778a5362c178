"""The report's Algorithm 2: multi-shoe composites of single-shoe DON images, with COCO annotations.

A composite of n frames starts from the first frame's image (the background; its shoe is instance 0)
and pastes each later frame's masked pixels (its DON mask) over the result, in order. Every pixel
belongs to at most one instance, the last one pasted there. An instance left with fewer than
``min_visible_fraction`` of its own mask's pixels, or with none, gets no annotation (its pixels
that stay visible are still in the image). The last pasted instance is never covered, so every
composite has at least one annotation.

Scenes are the sub-directories of the single-scene folder in name order (files beside them, such as
Snakemake's ``.snakemake_timestamp``, are ignored). The last ``max(1, round(val_scene_fraction * S))``
of the S scenes (at most S - 1) make the val split and the others the train split, so val shows
held-out shoes. Frames with an empty DON mask are not used.

The train split may also take rendered clutter scenes (BOP layout, ``render_clutter_train``): each
of their images follows the composites, with one annotation per instance whose visible fraction
(``visib_fract``) is at least ``min_visible_fraction`` and whose visible mask is not empty.
:func:`train_object_ids` names the shoes those scenes may show (the train split's). With
``max_shift`` > 0 each pasted frame (not the background's) moves by a random shift first
(:func:`random_shift`): the single-shoe scenes centre their shoe, so without it every composite piles
its shoes up in the middle of the image. A share of the
train composites (``photo_backgrounds``) paste all their frames' shoes over a view of a real photo
instead of the first frame, and ``photo_negatives`` shoe-free photo views (no annotation) end the
train split (:mod:`shoepose.segmentation.photos`). Output::

    out_dir/{train,val}/images/NNNNNN.png      RGB, NNNNNN = COCO image id (from 1)
    out_dir/{train,val}/annotations.json       COCO (shoepose.io.coco); file_name relative to the
                                               split folder (images/NNNNNN.png); each composite has
                                               "sources": [{"scene": name, "frame": index}, ...] in
                                               paste order, the background first ({"photo": true}
                                               for a photo), each pasted one with its "shift"
                                               [dx, dy] in pixels when max_shift > 0; each rendered clutter image
                                               [{"bop_scene": name, "im_id": id}]
"""

from __future__ import annotations

import functools
import shutil
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from shoepose.config import CompositeCocoConfig
from shoepose.errors import DataFileError
from shoepose.io.bop import read_bop_scene
from shoepose.io.coco import annotation, write_coco
from shoepose.io.don import GROUND_TRUTH_DIR, DonScene, read_don_scene
from shoepose.io.images import PartialFolder, read_yaml, write_rgb
from shoepose.segmentation.photos import bundled_photos, photo_crop

CACHE_FRAMES = 64  # frames (RGB and mask) kept in memory, about 1.2 MB each at 640x480

FrameKey = tuple[str, int]  # (scene name, frame index)


def paste_composite(
    rgbs: list[np.ndarray], masks: list[np.ndarray], min_visible_fraction: float
) -> tuple[np.ndarray, list[np.ndarray], list[int]]:
    """Paste ``masks[i]``'s pixels of ``rgbs[i]`` over ``rgbs[0]`` for i = 1, 2, ... in order.

    rgbs: n >= 1 images (H, W, 3) uint8; masks: n (H, W) bool, instance i's pasted pixels.
    Returns the composite (H, W, 3) uint8, the final (H, W) bool masks of the kept instances (their
    pasted pixels that no later instance covers) and those instances' indices into the inputs, in
    increasing order. An instance is kept when its final mask has at least ``min_visible_fraction``
    of its pasted pixels and at least one pixel.
    """
    if not rgbs or len(rgbs) != len(masks):
        raise ValueError(f"rgbs, masks: expected equally long non-empty lists, got {len(rgbs)} and {len(masks)}")
    height, width = np.shape(rgbs[0])[:2]
    for i, (rgb, mask) in enumerate(zip(rgbs, masks)):
        if np.shape(rgb) != (height, width, 3) or np.asarray(rgb).dtype != np.uint8:
            raise ValueError(
                f"rgbs[{i}]: expected a ({height}, {width}, 3) uint8 array like rgbs[0], "
                f"got {np.asarray(rgb).dtype} {np.shape(rgb)}"
            )
        if np.shape(mask) != (height, width):
            raise ValueError(f"masks[{i}]: expected shape ({height}, {width}) like rgbs[0], got {np.shape(mask)}")
    pasted = [np.asarray(mask, dtype=bool) for mask in masks]
    owner = np.full((height, width), -1, dtype=np.intp)  # the last instance pasted at each pixel; -1: none
    for i, mask in enumerate(pasted):
        owner[mask] = i
    pixels = np.arange(height * width)
    source = np.maximum(owner, 0).reshape(-1) * pixels.size + pixels  # into the stacked images' pixels
    composite = np.take(np.stack(rgbs).reshape(-1, 3), source, axis=0).reshape(height, width, 3)
    visible = np.bincount(owner[owner >= 0], minlength=len(pasted))
    pasted_count = np.array([np.count_nonzero(mask) for mask in pasted])
    keep = np.flatnonzero((visible > 0) & (visible >= min_visible_fraction * pasted_count))
    return composite, [owner == k for k in keep], [int(k) for k in keep]


def random_shift(mask: np.ndarray, max_shift: float, rng: np.random.Generator) -> tuple[int, int]:
    """(dx, dy) pixels, uniform over ``max_shift`` of the moves that keep ``mask``'s box (H, W bool)
    inside the image; (0, 0) for an empty mask or ``max_shift`` 0."""
    rows, cols = np.flatnonzero(mask.any(axis=1)), np.flatnonzero(mask.any(axis=0))
    if max_shift == 0 or not rows.size:
        return 0, 0
    height, width = mask.shape
    dx = rng.uniform(-cols[0], width - 1 - cols[-1]) * max_shift
    dy = rng.uniform(-rows[0], height - 1 - rows[-1]) * max_shift
    return round(float(dx)), round(float(dy))


def shifted(image: np.ndarray, dx: int, dy: int) -> np.ndarray:
    """``image`` (H, W, ...) moved by ``dx`` columns and ``dy`` rows, zero where it leaves nothing."""
    out = np.zeros_like(image)
    height, width = image.shape[:2]
    out[max(dy, 0) : height + min(dy, 0), max(dx, 0) : width + min(dx, 0)] = image[
        max(-dy, 0) : height + min(-dy, 0), max(-dx, 0) : width + min(-dx, 0)
    ]
    return out


def _split_scenes(single_scenes_dir: Path, val_scene_fraction: float) -> tuple[list[DonScene], list[DonScene]]:
    """(train scenes, val scenes) in name order; all scenes must share one image size."""
    scene_dirs = sorted(p for p in single_scenes_dir.iterdir() if p.is_dir()) if single_scenes_dir.is_dir() else []
    if len(scene_dirs) < 2:
        raise DataFileError(
            single_scenes_dir, f"expected at least 2 DON scene folders (train and val), found {len(scene_dirs)}"
        )
    scenes = [read_don_scene(d) for d in scene_dirs]
    size = (scenes[0].camera.width, scenes[0].camera.height)
    for scene in scenes:
        if (scene.camera.width, scene.camera.height) != size:
            raise DataFileError(
                scene.scene_dir,
                f"images are {scene.camera.width}x{scene.camera.height}, "
                f"those of {scene_dirs[0].name} {size[0]}x{size[1]}",
            )
    num_val = min(len(scenes) - 1, max(1, round(val_scene_fraction * len(scenes))))
    return scenes[:-num_val], scenes[-num_val:]


def train_object_ids(single_scenes_dir: Path, val_scene_fraction: float) -> list[int]:
    """The obj_ids of the train split's single-shoe scenes (from each one's ground-truth object.yaml)."""
    train_scenes, _ = _split_scenes(Path(single_scenes_dir), val_scene_fraction)
    obj_ids = set()
    for scene in train_scenes:
        path = scene.scene_dir / GROUND_TRUTH_DIR / "object.yaml"
        truth = read_yaml(path) if path.is_file() else None
        if not isinstance(truth, dict) or not isinstance(truth.get("obj_id"), int):
            raise DataFileError(path, f"expected a rendered scene's ground truth {{obj_id: int, ...}}, got {truth!r}")
        obj_ids.add(truth["obj_id"])
    return sorted(obj_ids)


def _usable_frames(scenes: list[DonScene]) -> tuple[list[FrameKey], int]:
    """The frames of ``scenes`` with a non-empty DON mask, and the number with an empty one."""
    usable = []
    for scene in scenes:
        usable += [(scene.scene_dir.name, i) for i in scene.frames if scene.mask(i).any()]
    return usable, sum(len(scene.frames) for scene in scenes) - len(usable)


def _write_split(
    split_dir: Path,
    frames: list[FrameKey],
    count: int,
    cfg: CompositeCocoConfig,
    rng: np.random.Generator,
    load: Callable[[FrameKey], tuple[np.ndarray, np.ndarray]],
    photos: tuple[np.ndarray, ...] = (),
) -> tuple[list[dict[str, Any]], list[dict[str, Any]], int]:
    """Write ``count`` composites (image ids from 1); returns their COCO images, annotations and the
    number of dropped instances. With ``photos``, a ``cfg.photo_backgrounds`` share of them paste
    all their frames' shoes over a view of a photo."""
    lo, hi = cfg.instances_range[0], min(cfg.instances_range[1], len(frames))
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    dropped = 0
    for image_id in tqdm(range(1, count + 1), desc=f"composite_coco {split_dir.name}", unit="image"):
        n = int(rng.integers(lo, hi + 1))
        chosen = [frames[i] for i in rng.choice(len(frames), size=n, replace=False)]
        rgbs, masks = (list(arrays) for arrays in zip(*(load(key) for key in chosen)))
        sources: list[dict[str, Any]] = [{"scene": scene, "frame": index} for scene, index in chosen]
        for i in range(1, n) if cfg.max_shift > 0 else ():  # the first frame's shoe stays in its background
            dx, dy = random_shift(masks[i], cfg.max_shift, rng)
            rgbs[i], masks[i] = shifted(rgbs[i], dx, dy), shifted(masks[i], dx, dy)
            sources[i]["shift"] = [dx, dy]
        if photos and rng.random() < cfg.photo_backgrounds:  # every frame's shoe pasted over the photo
            height, width = rgbs[0].shape[:2]
            rgbs, masks = [photo_crop(photos, width, height, rng), *rgbs], [np.zeros((height, width), bool), *masks]
            sources.insert(0, {"photo": True})
        rgb, kept_masks, kept = paste_composite(rgbs, masks, cfg.min_visible_fraction)
        file_name = f"images/{image_id:06d}.png"
        write_rgb(split_dir / file_name, rgb)
        images.append(
            {"id": image_id, "file_name": file_name, "width": rgb.shape[1], "height": rgb.shape[0], "sources": sources}
        )
        for mask in kept_masks:  # ids from 1, one per instance of the whole split
            annotations.append(annotation(len(annotations) + 1, image_id, mask))
        dropped += n - len(kept)
    return images, annotations, dropped


def _add_photo_negatives(
    split_dir: Path, count: int, width: int, height: int, rng: np.random.Generator, images: list[dict]
) -> None:
    """Write ``count`` shoe-free photo views into ``split_dir/images/`` after ``images`` (no annotations)."""
    photos = bundled_photos()
    for _ in tqdm(range(count), desc=f"composite_coco {split_dir.name} (photo negatives)", unit="image"):
        image_id = len(images) + 1
        file_name = f"images/{image_id:06d}.png"
        write_rgb(split_dir / file_name, photo_crop(photos, width, height, rng))
        images.append(
            {"id": image_id, "file_name": file_name, "width": width, "height": height, "sources": [{"photo": True}]}
        )


def _add_clutter_images(
    split_dir: Path, clutter_dir: Path, min_visible_fraction: float, images: list[dict], annotations: list[dict]
) -> int:
    """Copy every image of the BOP scenes under ``clutter_dir`` into ``split_dir/images/`` after
    ``images``, appending its COCO entries to ``images`` and ``annotations``; returns the number of
    instances left out for their visible fraction."""
    if not clutter_dir.is_dir():
        raise DataFileError(clutter_dir, "expected the folder of rendered BOP scenes (render_clutter_train); not found")
    scene_dirs = sorted(p for p in clutter_dir.iterdir() if p.is_dir())
    dropped = 0
    for scene_dir in tqdm(scene_dirs, desc=f"composite_coco {split_dir.name} (rendered clutter)", unit="scene"):
        scene = read_bop_scene(scene_dir)
        for im_id, bop_image in scene.images.items():
            image_id = len(images) + 1
            file_name = f"images/{image_id:06d}.png"
            shutil.copyfile(bop_image.rgb_path, split_dir / file_name)
            images.append(
                {
                    "id": image_id,
                    "file_name": file_name,
                    "width": bop_image.camera.width,
                    "height": bop_image.camera.height,
                    "sources": [{"bop_scene": scene_dir.name, "im_id": im_id}],
                }
            )
            for gt_index, info in enumerate(bop_image.gt_info):
                mask = scene.mask_visib(im_id, gt_index)
                if info["visib_fract"] >= min_visible_fraction and mask.any():
                    annotations.append(annotation(len(annotations) + 1, image_id, mask))
                else:
                    dropped += 1
    return dropped


def composite_coco(
    single_scenes_dir: Path, cfg: CompositeCocoConfig, out_dir: Path, clutter_train_dir: Path | None = None
) -> dict[str, float]:
    """Write ``cfg.num_train`` train and ``cfg.num_val`` val composites into ``out_dir`` (module docstring),
    and the images of the rendered clutter scenes under ``clutter_train_dir`` (when given) into train.

    Each composite pastes n frames, n uniform in ``cfg.instances_range`` (inclusive, and at most the
    split's usable frames), drawn uniformly without repetition from its split's usable frames.
    Deterministic for ``cfg.seed``. ``out_dir`` must not exist; it appears only when complete.
    Returns metrics: images and scenes per split, the rendered clutter images in train, frames
    skipped for an empty mask, instances (annotations) per image, dropped instances, and images per
    second (reading the frames, pasting, and writing the PNG and annotations).
    """
    single_scenes_dir = Path(single_scenes_dir)
    train_scenes, val_scenes = _split_scenes(single_scenes_dir, cfg.val_scene_fraction)
    scenes = {scene.scene_dir.name: scene for scene in train_scenes + val_scenes}

    @functools.lru_cache(maxsize=CACHE_FRAMES)
    def load(key: FrameKey) -> tuple[np.ndarray, np.ndarray]:
        scene = scenes[key[0]]
        rgb, mask = scene.rgb(key[1]), scene.mask(key[1])
        rgb.flags.writeable = mask.flags.writeable = False  # shared by every composite that uses it
        return rgb, mask

    train_frames, train_empty = _usable_frames(train_scenes)
    val_frames, val_empty = _usable_frames(val_scenes)
    for split, frames in (("train", train_frames), ("val", val_frames)):
        if len(frames) < cfg.instances_range[0]:
            raise DataFileError(
                single_scenes_dir,
                f"the {split} scenes have {len(frames)} frames with a non-empty mask, "
                f"fewer than the {cfg.instances_range[0]} instances a composite needs at least",
            )
    train_rng, val_rng = (np.random.default_rng(s) for s in np.random.SeedSequence(cfg.seed).spawn(2))
    with PartialFolder(out_dir) as partial_dir:
        start = time.perf_counter()
        photos = bundled_photos() if cfg.photo_backgrounds > 0 else ()
        train_images, train_annotations, train_dropped = _write_split(
            partial_dir / "train", train_frames, cfg.num_train, cfg, train_rng, load, photos
        )
        if clutter_train_dir is not None:
            train_dropped += _add_clutter_images(
                partial_dir / "train",
                Path(clutter_train_dir),
                cfg.min_visible_fraction,
                train_images,
                train_annotations,
            )
        size = (train_scenes[0].camera.width, train_scenes[0].camera.height)
        _add_photo_negatives(partial_dir / "train", cfg.photo_negatives, *size, train_rng, train_images)
        val_images, val_annotations, val_dropped = _write_split(
            partial_dir / "val", val_frames, cfg.num_val, cfg, val_rng, load
        )
        for split, split_images, split_annotations in (
            ("train", train_images, train_annotations), ("val", val_images, val_annotations)
        ):  # fmt: skip
            write_coco(partial_dir / split / "annotations.json", split_images, split_annotations)
        seconds = time.perf_counter() - start
    num_images = len(train_images) + len(val_images)
    return {
        "train_images": len(train_images),
        "val_images": len(val_images),
        "train_clutter_images": len(train_images) - cfg.num_train - cfg.photo_negatives,
        "train_photo_negatives": cfg.photo_negatives,
        "train_scenes": len(train_scenes),
        "val_scenes": len(val_scenes),
        "empty_mask_frames": train_empty + val_empty,
        "instances_per_image": (len(train_annotations) + len(val_annotations)) / num_images,
        "dropped_instances": train_dropped + val_dropped,
        "images_per_second": num_images / seconds if seconds > 0 else 0.0,
    }
