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
held-out shoes. Frames with an empty DON mask are not used. Output::

    out_dir/{train,val}/images/NNNNNN.png      composite RGB, NNNNNN = COCO image id (from 1)
    out_dir/{train,val}/annotations.json       COCO (shoepose.io.coco); file_name relative to the
                                               split folder (images/NNNNNN.png); each image has
                                               "sources": [{"scene": name, "frame": index}, ...] in
                                               paste order, the background first
"""

from __future__ import annotations

import functools
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from tqdm import tqdm

from shoepose.config import CompositeCocoConfig
from shoepose.errors import DataFileError
from shoepose.io.coco import annotation, write_coco
from shoepose.io.don import DonScene, read_don_scene
from shoepose.io.images import PartialFolder, write_rgb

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
) -> tuple[int, int]:
    """Write ``count`` composites and their annotations.json; returns (annotations, dropped instances)."""
    lo, hi = cfg.instances_range[0], min(cfg.instances_range[1], len(frames))
    images: list[dict[str, Any]] = []
    annotations: list[dict[str, Any]] = []
    dropped = 0
    for image_id in tqdm(range(1, count + 1), desc=f"composite_coco {split_dir.name}", unit="image"):
        n = int(rng.integers(lo, hi + 1))
        chosen = [frames[i] for i in rng.choice(len(frames), size=n, replace=False)]
        loaded = [load(key) for key in chosen]
        rgb, masks, kept = paste_composite([f[0] for f in loaded], [f[1] for f in loaded], cfg.min_visible_fraction)
        file_name = f"images/{image_id:06d}.png"
        write_rgb(split_dir / file_name, rgb)
        images.append({
            "id": image_id,
            "file_name": file_name,
            "width": rgb.shape[1],
            "height": rgb.shape[0],
            "sources": [{"scene": scene, "frame": index} for scene, index in chosen],
        })
        for mask in masks:  # ids from 1, one per instance of the whole split
            annotations.append(annotation(len(annotations) + 1, image_id, mask))
        dropped += n - len(kept)
    write_coco(split_dir / "annotations.json", images, annotations)
    return len(annotations), dropped


def composite_coco(single_scenes_dir: Path, cfg: CompositeCocoConfig, out_dir: Path) -> dict[str, float]:
    """Write ``cfg.num_train`` train and ``cfg.num_val`` val composites into ``out_dir`` (module docstring).

    Each composite pastes n frames, n uniform in ``cfg.instances_range`` (inclusive, and at most the
    split's usable frames), drawn uniformly without repetition from its split's usable frames.
    Deterministic for ``cfg.seed``. ``out_dir`` must not exist; it appears only when complete.
    Returns metrics: images and scenes per split, frames skipped for an empty mask, instances
    (annotations) per image, dropped instances, and composites per second (reading the frames,
    pasting, and writing the PNG and annotations).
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
        train_annotations, train_dropped = _write_split(partial_dir / "train", train_frames, cfg.num_train, cfg, train_rng, load)
        val_annotations, val_dropped = _write_split(partial_dir / "val", val_frames, cfg.num_val, cfg, val_rng, load)
        seconds = time.perf_counter() - start
    num_images = cfg.num_train + cfg.num_val
    return {
        "train_images": cfg.num_train,
        "val_images": cfg.num_val,
        "train_scenes": len(train_scenes),
        "val_scenes": len(val_scenes),
        "empty_mask_frames": train_empty + val_empty,
        "instances_per_image": (train_annotations + val_annotations) / num_images,
        "dropped_instances": train_dropped + val_dropped,
        "composites_per_second": num_images / seconds if seconds > 0 else 0.0,
    }
