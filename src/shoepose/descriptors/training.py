"""Training the Dense Object Net on single-object DON scenes: resumable, DDP under torchrun.

Conventions, stated once:

- Data: the scene folders of ``single_scenes_dir`` in name order, the last ``val_scenes`` held out
  (:func:`~shoepose.descriptors.scenes.split_scenes`). Only the DON layout is read
  (:mod:`shoepose.io.don`: RGB, depth, masks, camera poses; the rendered depth where a scene has
  one, as DON trained), so DON's own logs train too; our renderer's ground truth only with
  ``object_coordinates`` (below). Which object
  a scene shows comes from its name (:func:`~shoepose.descriptors.scenes.object_id_of`). All
  scenes must share one image size. Frames are read when a pair needs them, not kept: a 320x240
  frame (RGB, depth and mask PNGs) reads in 3-5 ms, so the 2-4 frames of a pair cost under 2% of a
  320x240 training step on the CPU (1.6 s on one thread), while keeping them would hold 0.6 MB a
  frame (430 MB for the demo's 720, far more for DON's logs). With ``num_workers`` > 0 the reading
  overlaps the step.
- Pairs, DON's data types, drawn with the normalised ``pair_mix`` frequencies:

  * ``within_scene``: two views of one scene whose cameras are ``min_camera_motion_m`` apart;
    ``matches_per_pair`` pixels of A's mask matched in B
    (:func:`~shoepose.descriptors.correspondences.find_matches`), kept where they land on B's mask
    too (a match joins two object pixels; a replaced background in B would break one that does
    not); object and background non-matches per match.
  * ``different_object``: one view each of two scenes showing different objects; no matches,
    ``CROSS_OBJECT_SAMPLES_PER_MATCH * matches_per_pair`` cross-object non-matches (DON's 10,000
    at its 5,000 matches).
  * ``synthetic_multi_object``: DON's merge of two within-scene pairs of two objects. The second
    object's masked pixels are pasted over both views of the first, at a random shift per image
    that keeps the pasted mask inside the image (our shoes are all rendered near the image centre:
    in place, 64-78% of the smaller mask lies under the other on the ci scenes). Matches of both
    objects, half the budget each, the first object's dropped where the paste covers them in either
    image; object (on the union of both masks) and background non-matches, and cross-object
    non-matches between the first object in one image and the second in the other, both ways.

  * ``clutter``: two shoes drawn at random from the views of ``clutter_scenes_dir`` (our renderer's
    BOP scenes of render_clutter_train, with their ``object_coords/``), each shoe at least
    ``CLUTTER_MIN_VISIBLE_FRACTION`` visible. Each image is the crop around that shoe's visible mask,
    as at inference around a Mask R-CNN mask, with the other shoes, the distractors and the table
    that occlude or surround it left in (no background replacement). No matches or non-matches:
    the pair trains the coordinate channels alone, on shoes that the single-shoe scenes never show
    occluded, their neighbours keeping their own coordinates and the rest the background target.

  A view pair that yields no match is redrawn, up to ``MAX_VIEW_DRAWS`` times.
- Augmentation, per image: with ``background_replace_prob`` everything outside its object mask
  becomes a random solid colour or two-colour gradient, half the time with uniform noise of
  +-``BACKGROUND_NOISE`` levels (DON's code, ``domain_randomize_background``). Another training
  frame would put our table and other shoes in the background, where they would count as
  background non-matches of every shoe pixel. With ``colour_jitter_prob`` its hue is turned by a
  random angle and its saturation and brightness scaled (:func:`jitter_colours`; our shoes differ
  mostly in colour, and a network that matches by colour does not carry over to another shoe).
  With ``crop_size`` > 0 it becomes the crop of its mask's box (:mod:`shoepose.descriptors.crops`),
  the box's side scaled by a factor drawn uniformly from ``crop_scale_range`` and its centre moved
  by up to ``CROP_SHIFT_JITTER`` of the side; matches and non-matches follow their pixels into the crops,
  and one with a pixel outside either crop is dropped (so background non-matches lie near the
  shoe). With ``rotate_180_prob`` the image is rotated by 180 degrees (DON's only geometric
  augmentation); flat index i becomes N - 1 - i for an image of N pixels.
- Iteration ``it`` trains on ``batch_size`` pairs (summed over ranks); pair ``j`` is a pure
  function of ``(seed, it, j)`` (:func:`sample_pair`). Nothing else is random during training
  (no dropout), so with the model, optimizer and scheduler states of a checkpoint a resumed run
  repeats an uninterrupted one exactly on the CPU with the same number of threads (on CUDA up to
  the non-deterministic atomic adds of cuDNN's and ``index_select``'s backward). The loss of an
  iteration is the mean over its pairs of :func:`~shoepose.descriptors.loss.pixelwise_contrastive_loss`
  on the first ``descriptor_dim`` channels.
- ``object_coordinates``: each frame also reads the renderer's object coordinates
  (``processed/ground_truth/NNNNNN_object_coords.png``; a missing one is a DataFileError naming the
  setting), which follow their pixels through the paste, the crop (nearest pixel) and the rotation;
  ``coordinate_loss_weight`` times the mean over a pair's two images of
  :func:`~shoepose.descriptors.coordinate_loss.object_coordinate_loss` on the last three channels
  is added to the pair's loss (logged as ``coordinate_loss``).
  Adam, lr x ``lr_decay`` every ``lr_decay_every`` iterations. ``step`` in logged metrics is the
  number of completed iterations.
- Files: ``out_dir/checkpoint.pt`` (model, optimizer, scheduler, iteration, RNG states, config) and
  ``out_dir/model.pt`` (:func:`~shoepose.descriptors.network.save_descriptor_net`), both written
  atomically and loadable with ``torch.load(..., weights_only=True)``.
"""

from __future__ import annotations

import dataclasses
import logging
import math
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from tqdm import tqdm

from shoepose.checkpoints import resume_checkpoint, save_checkpoint
from shoepose.colour_jitter import jitter_colours
from shoepose.config import DescriptorsConfig, PairMixConfig
from shoepose.descriptors.coordinate_loss import object_coordinate_loss
from shoepose.descriptors.correspondences import (
    find_matches,
    flat_index,
    pick_frame_pair,
    sample_cross_object_pairs,
    sample_non_matches,
)
from shoepose.descriptors.crops import crop_coordinates, crop_image, image_to_crop, jittered_box, mask_box
from shoepose.descriptors.loss import LOSS_NAMES, pixelwise_contrastive_loss
from shoepose.descriptors.network import build_descriptor_net, save_descriptor_net
from shoepose.descriptors.scenes import object_id_of, scene_dirs, split_scenes
from shoepose.devices import start_distributed, torch_device
from shoepose.errors import ConfigError, DataFileError
from shoepose.imagenet_backbone import imagenet_record
from shoepose.io.bop import BopScene, read_bop_scene
from shoepose.io.don import GROUND_TRUTH_DIR, DonScene, object_coords_name, read_don_scene
from shoepose.io.images import read_object_coords

log = logging.getLogger(__name__)

MODEL_NAME = "model.pt"
CHECKPOINT_NAME = "checkpoint.pt"
# settings a resumed run may change without changing its result
RESUME_FREE_KEYS = ("checkpoint_every", "log_every", "num_workers", "device")
PAIR_KINDS = ("within_scene", "different_object", "synthetic_multi_object", "clutter")
MATCHED_KINDS = ("within_scene", "synthetic_multi_object")  # the kinds whose pairs have matches
CLUTTER_MIN_VISIBLE_FRACTION = 0.1  # a clutter pair's shoes show at least this share of their silhouette
MAX_VIEW_DRAWS = 10
CROSS_OBJECT_SAMPLES_PER_MATCH = 2
BACKGROUND_NOISE = 50
CROP_SHIFT_JITTER = 0.1  # the training crop box's centre moves by up to this share of its side
RECENT_ITERATIONS = 20  # returned losses are means over this many last iterations
LOGGED = LOSS_NAMES + ("hard_negative_fraction",)
COORDINATE_LOSS = "coordinate_loss"  # logged beside LOGGED with descriptors.object_coordinates


# --------------------------------------------------------------------------- the data


@dataclass
class Frame:
    """One view: rgb (H, W, 3) uint8, depth_m (H, W) float32 metres, mask (H, W) bool, T_world_camera
    (4, 4), object_coords_m (H, W, 3) float32 class-frame metres, NaN off the object (None unless
    the scenes were read with object coordinates)."""

    rgb: np.ndarray
    depth_m: np.ndarray
    mask: np.ndarray
    T_world_camera: np.ndarray
    object_coords_m: np.ndarray | None = None


class TrainingScenes:
    """The training scenes: the single-shoe scenes ``single_dirs`` (DON layout) with cameras, poses
    and object names read up front, frames on demand (with their object coordinates when
    ``object_coordinates``); the shoes of the clutter scenes ``clutter_dirs`` (BOP layout) that
    clutter pairs draw from."""

    def __init__(
        self, single_dirs: list[Path], object_coordinates: bool = False, clutter_dirs: list[Path] = ()
    ) -> None:
        self.object_coordinates = object_coordinates
        self.scenes: list[DonScene] = [read_don_scene(d) for d in single_dirs]
        self.object_ids = [object_id_of(d) for d in single_dirs]
        self.frame_indices = [sorted(scene.frames) for scene in self.scenes]
        self.T_world_cameras = [
            np.stack([scene.frames[i].T_world_camera for i in indices])
            for scene, indices in zip(self.scenes, self.frame_indices)
        ]
        first = self.scenes[0].camera
        for scene in self.scenes:
            if (scene.camera.width, scene.camera.height) != (first.width, first.height):
                raise DataFileError(
                    scene.scene_dir,
                    f"images are {scene.camera.width}x{scene.camera.height}, those of {self.scenes[0].scene_dir.name} "
                    f"{first.width}x{first.height}: all training scenes must share one size",
                )
        self.width, self.height = first.width, first.height
        self.clutter_scenes: list[BopScene] = [read_bop_scene(d) for d in clutter_dirs]
        self.clutter_shoes = [  # (scene number, im_id, gt index) of each shoe visible enough
            (s, im_id, g)
            for s, scene in enumerate(self.clutter_scenes)
            for im_id, image in scene.images.items()
            for g, info in enumerate(image.gt_info)
            if info["visib_fract"] >= CLUTTER_MIN_VISIBLE_FRACTION
        ]
        self.clutter_obj_ids = sorted(
            {gt.obj_id for scene in self.clutter_scenes for image in scene.images.values() for gt in image.gts}
        )

    def __len__(self) -> int:
        return len(self.scenes)

    def frame(self, scene: int, row: int) -> Frame:
        """Frame number ``row`` (in index order) of scene number ``scene``."""
        don, index = self.scenes[scene], self.frame_indices[scene][row]
        coords = None
        if self.object_coordinates:
            path = don.scene_dir / GROUND_TRUTH_DIR / object_coords_name(index)
            if not path.is_file():
                raise DataFileError(
                    path,
                    "missing: descriptors.object_coordinates = true trains on the renderer's object "
                    "coordinates of every frame; set it to false for scenes without them",
                )
            coords = read_object_coords(path)
        return Frame(don.rgb(index), don.depth_m(index), don.mask(index), don.frames[index].T_world_camera, coords)

    def clutter_shoe(self, shoe: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rgb (H, W, 3) uint8, its visible mask (H, W) bool, object_coords_m (H, W, 3) float32, NaN off
        every shoe) of clutter shoe number ``shoe`` of :attr:`clutter_shoes`."""
        s, im_id, g = self.clutter_shoes[shoe]
        scene = self.clutter_scenes[s]
        path = scene.object_coords_path(im_id)
        if not path.is_file():
            raise DataFileError(
                path,
                "missing: descriptors.pair_mix.clutter > 0 trains on our renderer's clutter scenes, which have one",
            )
        return scene.rgb(im_id), scene.mask_visib(im_id, g), scene.object_coords_m(im_id)

    def other_objects(self, scene: int) -> np.ndarray:
        """The scene numbers showing another object than scene number ``scene``."""
        return np.array([s for s, obj in enumerate(self.object_ids) if obj != self.object_ids[scene]], dtype=np.int64)


@dataclass
class TrainingPair:
    """An image pair and its pixel pairs (flat indices ``v * W + u``, (N,) int64 each).

    rgb_a, rgb_b: (H, W, 3) uint8 as the network sees them (augmented); matches: (index_a, index_b);
    non_matches: kind -> (index_a, index_b), kinds of :data:`~shoepose.descriptors.loss.NON_MATCH_KINDS`;
    coords_a, coords_b: (H, W, 3) float32 object coordinates of those pixels (metres, NaN off the
    objects), or None without object coordinates.
    """

    kind: str
    rgb_a: np.ndarray
    rgb_b: np.ndarray
    matches: tuple[np.ndarray, np.ndarray]
    non_matches: dict[str, tuple[np.ndarray, np.ndarray]]
    coords_a: np.ndarray | None = None
    coords_b: np.ndarray | None = None


def pair_kind_probabilities(mix: PairMixConfig) -> np.ndarray:
    """(3,) probabilities of :data:`PAIR_KINDS`: the ``pair_mix`` frequencies normalised."""
    weights = np.array([getattr(mix, kind) for kind in PAIR_KINDS], dtype=np.float64)
    return weights / weights.sum()


def random_background(height: int, width: int, rng: np.random.Generator) -> np.ndarray:
    """(H, W, 3) uint8: a random solid colour or two-colour gradient, half the time with noise (DON's)."""
    first = rng.integers(0, 256, 3).astype(np.float64)
    if rng.random() < 0.5:
        image = np.broadcast_to(first, (height, width, 3))
    else:
        second = rng.integers(0, 256, 3).astype(np.float64)
        vertical = rng.random() < 0.5
        t = np.linspace(0, 1, height)[:, None, None] if vertical else np.linspace(0, 1, width)[None, :, None]
        image = first * (1 - t) + second * t + np.zeros((height, width, 1))
    if rng.random() < 0.5:
        shape = (height, width, 3)
        image = image + rng.integers(0, BACKGROUND_NOISE, shape) - rng.integers(0, BACKGROUND_NOISE, shape)
    return np.clip(image, 0, 255).astype(np.uint8)


def replace_background(rgb: np.ndarray, mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``rgb`` (H, W, 3) uint8 with every pixel outside ``mask`` (H, W) bool from :func:`random_background`."""
    out = random_background(rgb.shape[0], rgb.shape[1], rng)
    out[mask] = rgb[mask]
    return out


def random_offset(mask: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """(2,) int64 shift (du, dv), uniform over the shifts that keep the non-empty (H, W) ``mask`` in the image."""
    v, u = np.nonzero(mask)
    height, width = mask.shape
    return np.array([rng.integers(-u.min(), width - u.max()), rng.integers(-v.min(), height - v.max())], dtype=np.int64)


def paste_object(
    rgb: np.ndarray, rgb_top: np.ndarray, mask_top: np.ndarray, offset_uv: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Paste the ``mask_top`` pixels of ``rgb_top`` over ``rgb`` shifted by ``offset_uv`` (du, dv).

    rgb, rgb_top: (H, W, C) images of one dtype (uint8 RGB, or float32 object coordinates); mask_top:
    (H, W) bool whose shifted pixels stay inside the image (:func:`random_offset`). Returns the
    composite (H, W, C) and the pasted pixels (H, W) bool.
    """
    v, u = np.nonzero(mask_top)
    pasted_v, pasted_u = v + offset_uv[1], u + offset_uv[0]
    out = rgb.copy()
    out[pasted_v, pasted_u] = rgb_top[v, u]
    pasted = np.zeros(mask_top.shape, dtype=bool)
    pasted[pasted_v, pasted_u] = True
    return out, pasted


def _views_with_matches(
    scenes: TrainingScenes, scene: int, cfg: DescriptorsConfig, num_samples: int, rng: np.random.Generator
) -> tuple[Frame, Frame, np.ndarray, np.ndarray]:
    """(frame A, frame B, uv_a, uv_b): a far-enough view pair and its matches that land on B's mask."""
    camera = scenes.scenes[scene].camera
    for _ in range(MAX_VIEW_DRAWS):
        i, j = pick_frame_pair(scenes.T_world_cameras[scene], cfg.min_camera_motion_m, rng)
        a, b = scenes.frame(scene, i), scenes.frame(scene, j)
        uv_a, uv_b = find_matches(
            camera,
            a.depth_m,
            a.T_world_camera,
            a.mask,
            camera,
            b.depth_m,
            b.T_world_camera,
            num_samples,
            cfg.occlusion_margin_m,
            rng,
        )
        on_b = b.mask[uv_b[:, 1], uv_b[:, 0]]
        if on_b.any() or num_samples == 0:
            return a, b, uv_a[on_b], uv_b[on_b]
    raise DataFileError(
        scenes.scenes[scene].scene_dir,
        f"{MAX_VIEW_DRAWS} view pairs at least descriptors.min_camera_motion_m = {cfg.min_camera_motion_m} m "
        "apart gave no match on both object masks: are its masks empty or its depth images blank?",
    )


def _view_with_object(scenes: TrainingScenes, scene: int, rng: np.random.Generator) -> Frame:
    for _ in range(MAX_VIEW_DRAWS):
        frame = scenes.frame(scene, int(rng.integers(len(scenes.frame_indices[scene]))))
        if frame.mask.any():
            return frame
    raise DataFileError(scenes.scenes[scene].scene_dir, f"{MAX_VIEW_DRAWS} random views all have an empty object mask")


def _non_matches(
    uv_a: np.ndarray, uv_b: np.ndarray, mask_b: np.ndarray, width: int, cfg: DescriptorsConfig, rng: np.random.Generator
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Object and background non-matches of the matches ``uv_a`` -> ``uv_b``, as flat index pairs."""
    flat_a = flat_index(uv_a, width)
    sampled = sample_non_matches(uv_b, mask_b, cfg.non_matches_per_match, cfg.background_non_match_fraction, rng)
    return {kind: (flat_a[rows], flat_b) for kind, (rows, flat_b) in sampled.items()}


def _augmented(
    pair: TrainingPair,
    mask_a: np.ndarray,
    mask_b: np.ndarray,
    cfg: DescriptorsConfig,
    rng: np.random.Generator,
    replace_backgrounds: bool = True,
) -> TrainingPair:
    """Background replacement (never without ``replace_backgrounds``), colour jitter, the object crop
    and 180-degree rotation of each image (module docstring), the pixel indices following."""
    rgbs, rotated, boxes = [pair.rgb_a, pair.rgb_b], [False, False], [None, None]
    coords = [pair.coords_a, pair.coords_b]
    for side, mask in enumerate((mask_a, mask_b)):
        replace, rotated[side] = rng.random() < cfg.background_replace_prob, rng.random() < cfg.rotate_180_prob
        if replace and replace_backgrounds:
            rgbs[side] = replace_background(rgbs[side], mask, rng)
        if rng.random() < cfg.colour_jitter_prob:
            rgbs[side] = jitter_colours(rgbs[side], rng)
        if cfg.crop_size:
            boxes[side] = jittered_box(mask_box(mask), cfg.crop_scale_range, CROP_SHIFT_JITTER, rng)
            rgbs[side] = crop_image(rgbs[side], boxes[side], cfg.crop_size)
            if coords[side] is not None:
                coords[side] = crop_coordinates(coords[side], boxes[side], cfg.crop_size)
        if rotated[side]:
            rgbs[side] = np.ascontiguousarray(rgbs[side][::-1, ::-1])
            if coords[side] is not None:
                coords[side] = np.ascontiguousarray(coords[side][::-1, ::-1])

    def moved(index_a: np.ndarray, index_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        indices, keep = [index_a, index_b], np.ones(len(index_a), dtype=bool)
        for side, mask in enumerate((mask_a, mask_b)):
            if boxes[side] is not None:
                indices[side], inside = _index_in_crop(indices[side], mask.shape[1], boxes[side], cfg.crop_size)
                keep &= inside
        moved_indices = []
        for side, (index, mask) in enumerate(zip(indices, (mask_a, mask_b))):
            pixels = cfg.crop_size**2 if boxes[side] is not None else mask.size
            moved_indices.append(pixels - 1 - index[keep] if rotated[side] else index[keep])
        return moved_indices[0], moved_indices[1]

    non_matches = {kind: moved(*indices) for kind, indices in pair.non_matches.items()}
    return TrainingPair(pair.kind, rgbs[0], rgbs[1], moved(*pair.matches), non_matches, coords[0], coords[1])


def _index_in_crop(
    index: np.ndarray, width: int, box: tuple[float, float, float], size: int
) -> tuple[np.ndarray, np.ndarray]:
    """(flat indices in the crop, (N,) bool inside it) of the (N,) flat image pixel indices ``index``."""
    uv = np.stack([index % width, index // width], axis=1)
    crop_uv = np.rint(image_to_crop(uv, box, size)).astype(np.int64)
    inside = ((crop_uv >= 0) & (crop_uv < size)).all(axis=1)
    return np.where(inside, crop_uv[:, 1] * size + crop_uv[:, 0], 0), inside


def _no_pixels() -> tuple[np.ndarray, np.ndarray]:
    return np.zeros(0, np.int64), np.zeros(0, np.int64)


def within_scene_pair(scenes: TrainingScenes, cfg: DescriptorsConfig, rng: np.random.Generator) -> TrainingPair:
    """Two views of one random scene, their matches and non-matches (module docstring), augmented."""
    scene = int(rng.integers(len(scenes)))
    a, b, uv_a, uv_b = _views_with_matches(scenes, scene, cfg, cfg.matches_per_pair, rng)
    width = scenes.width
    pair = TrainingPair(
        "within_scene",
        a.rgb,
        b.rgb,
        (flat_index(uv_a, width), flat_index(uv_b, width)),
        _non_matches(uv_a, uv_b, b.mask, width, cfg, rng),
        a.object_coords_m,
        b.object_coords_m,
    )
    return _augmented(pair, a.mask, b.mask, cfg, rng)


def different_object_pair(scenes: TrainingScenes, cfg: DescriptorsConfig, rng: np.random.Generator) -> TrainingPair:
    """One view each of two scenes of different objects and their cross-object non-matches, augmented."""
    scene_a = int(rng.integers(len(scenes)))
    others = scenes.other_objects(scene_a)
    scene_b = int(others[rng.integers(len(others))])
    a, b = _view_with_object(scenes, scene_a, rng), _view_with_object(scenes, scene_b, rng)
    cross = sample_cross_object_pairs(a.mask, b.mask, CROSS_OBJECT_SAMPLES_PER_MATCH * cfg.matches_per_pair, rng)
    pair = TrainingPair(
        "different_object", a.rgb, b.rgb, _no_pixels(), {"cross_object": cross}, a.object_coords_m, b.object_coords_m
    )
    return _augmented(pair, a.mask, b.mask, cfg, rng)


def synthetic_multi_object_pair(
    scenes: TrainingScenes, cfg: DescriptorsConfig, rng: np.random.Generator
) -> TrainingPair:
    """DON's synthetic multi-object pair (module docstring): a second object pasted into a within-scene pair."""
    scene = int(rng.integers(len(scenes)))
    others = scenes.other_objects(scene)
    top_scene = int(others[rng.integers(len(others))])
    base_count = math.ceil(cfg.matches_per_pair / 2)
    a1, a2, base_1, base_2 = _views_with_matches(scenes, scene, cfg, base_count, rng)
    b1, b2, top_1, top_2 = _views_with_matches(scenes, top_scene, cfg, cfg.matches_per_pair - base_count, rng)
    offset_1, offset_2 = random_offset(b1.mask, rng), random_offset(b2.mask, rng)
    rgb_1, pasted_1 = paste_object(a1.rgb, b1.rgb, b1.mask, offset_1)
    rgb_2, pasted_2 = paste_object(a2.rgb, b2.rgb, b2.mask, offset_2)
    coords_1 = coords_2 = None
    if a1.object_coords_m is not None:
        coords_1 = paste_object(a1.object_coords_m, b1.object_coords_m, b1.mask, offset_1)[0]
        coords_2 = paste_object(a2.object_coords_m, b2.object_coords_m, b2.mask, offset_2)[0]
    uncovered = ~pasted_1[base_1[:, 1], base_1[:, 0]] & ~pasted_2[base_2[:, 1], base_2[:, 0]]
    uv_1 = np.concatenate([base_1[uncovered], top_1 + offset_1])
    uv_2 = np.concatenate([base_2[uncovered], top_2 + offset_2])
    union_1, union_2 = a1.mask | pasted_1, a2.mask | pasted_2
    width = scenes.width
    non_matches = _non_matches(uv_1, uv_2, union_2, width, cfg, rng)
    num_cross = CROSS_OBJECT_SAMPLES_PER_MATCH * cfg.matches_per_pair
    base_to_top = sample_cross_object_pairs(a1.mask & ~pasted_1, pasted_2, num_cross // 2, rng)
    top_to_base = sample_cross_object_pairs(pasted_1, a2.mask & ~pasted_2, num_cross - num_cross // 2, rng)
    non_matches["cross_object"] = tuple(np.concatenate(side) for side in zip(base_to_top, top_to_base))
    pair = TrainingPair(
        "synthetic_multi_object",
        rgb_1,
        rgb_2,
        (flat_index(uv_1, width), flat_index(uv_2, width)),
        non_matches,
        coords_1,
        coords_2,
    )
    return _augmented(pair, union_1, union_2, cfg, rng)


def clutter_pair(scenes: TrainingScenes, cfg: DescriptorsConfig, rng: np.random.Generator) -> TrainingPair:
    """Two random clutter shoes, each in its own view's crop with its surroundings (module docstring), augmented."""
    (rgb_a, mask_a, coords_a), (rgb_b, mask_b, coords_b) = (
        scenes.clutter_shoe(int(rng.integers(len(scenes.clutter_shoes)))) for _ in range(2)
    )
    pair = TrainingPair("clutter", rgb_a, rgb_b, _no_pixels(), {}, coords_a, coords_b)
    return _augmented(pair, mask_a, mask_b, cfg, rng, replace_backgrounds=False)


_PAIR_MAKERS = {
    "within_scene": within_scene_pair,
    "different_object": different_object_pair,
    "synthetic_multi_object": synthetic_multi_object_pair,
    "clutter": clutter_pair,
}


def sample_pair(scenes: TrainingScenes, cfg: DescriptorsConfig, iteration: int, slot: int) -> TrainingPair:
    """Pair ``slot`` of ``iteration``'s batch: a pure function of ``(cfg.seed, iteration, slot)``."""
    rng = np.random.default_rng([cfg.seed, iteration, slot])
    kind = PAIR_KINDS[rng.choice(len(PAIR_KINDS), p=pair_kind_probabilities(cfg.pair_mix))]
    return _PAIR_MAKERS[kind](scenes, cfg, rng)


def check_pairs_possible(scenes: TrainingScenes, cfg: DescriptorsConfig, held_out_objects: list[str] = ()) -> None:
    """ConfigError naming the setting when a pair kind of non-zero frequency cannot be drawn from ``scenes``,
    or when its clutter scenes show a shoe of ``held_out_objects`` (the held-out scenes' object names)."""
    probabilities = dict(zip(PAIR_KINDS, pair_kind_probabilities(cfg.pair_mix)))
    if probabilities["clutter"] > 0:
        _check_clutter_possible(scenes, cfg, held_out_objects)
    objects = sorted(set(scenes.object_ids))
    for kind in ("different_object", "synthetic_multi_object"):
        if probabilities[kind] > 0 and len(objects) < 2:
            raise ConfigError(
                f"descriptors.pair_mix.{kind} = {getattr(cfg.pair_mix, kind)!r}: expected 0, the {len(scenes)} "
                f"training scenes show fewer than two objects ({objects}); render more shoes or lower "
                "descriptors.val_scenes"
            )
    if probabilities["within_scene"] > 0 or probabilities["synthetic_multi_object"] > 0:
        for scene, T_world_cameras in zip(scenes.scenes, scenes.T_world_cameras):
            try:
                pick_frame_pair(T_world_cameras, cfg.min_camera_motion_m, np.random.default_rng(0))
            except ValueError as error:
                setting = f"descriptors.min_camera_motion_m = {cfg.min_camera_motion_m}"
                raise ConfigError(f"{setting}: {scene.scene_dir}: {error}") from None


def _check_clutter_possible(scenes: TrainingScenes, cfg: DescriptorsConfig, held_out_objects: list[str]) -> None:
    setting = f"descriptors.pair_mix.clutter = {cfg.pair_mix.clutter!r}"
    if not scenes.clutter_shoes:
        raise ConfigError(
            f"{setting}: expected clutter scenes with a shoe at least {CLUTTER_MIN_VISIBLE_FRACTION:.0%} visible, "
            f"found none in {len(scenes.clutter_scenes)} scenes"
        )
    seen_held_out = sorted({f"{i:06d}" for i in scenes.clutter_obj_ids} & set(held_out_objects))
    if seen_held_out:
        raise ConfigError(
            f"{setting}: the clutter scenes show the held-out shoes {seen_held_out} of descriptors.val_scenes; "
            "expected render_clutter_train to show training shoes alone (composite_coco.val_scene_fraction "
            "holding out at least descriptors.val_scenes scenes)"
        )
    if not cfg.crop_size:
        for scene in scenes.clutter_scenes:
            camera = next(iter(scene.images.values())).camera
            if (camera.width, camera.height) != (scenes.width, scenes.height):
                raise DataFileError(
                    scene.scene_dir,
                    f"images are {camera.width}x{camera.height}, the single-shoe scenes' {scenes.width}x"
                    f"{scenes.height}: whole-image training (descriptors.crop_size = 0) needs one size",
                )


class _IterationPairs(torch.utils.data.Dataset):
    """Item ``i``: this rank's pairs of iteration ``start + i`` (slots rank, rank + world, ...)."""

    def __init__(self, scenes: TrainingScenes, cfg: DescriptorsConfig, start: int, rank: int, world: int) -> None:
        self.scenes, self.cfg, self.start, self.rank, self.world = scenes, cfg, start, rank, world

    def __len__(self) -> int:
        return self.cfg.iterations - self.start

    def __getitem__(self, i: int) -> list[TrainingPair]:
        slots = range(self.rank, self.cfg.batch_size, self.world)
        return [sample_pair(self.scenes, self.cfg, self.start + i, j) for j in slots]


def _as_list(batch: list) -> list:
    return batch


# --------------------------------------------------------------------------- training


def train_descriptors(
    cfg: DescriptorsConfig,
    single_scenes_dir: Path,
    out_dir: Path,
    run: Any = None,
    clutter_scenes_dir: Path | None = None,
) -> dict[str, float]:
    """Train the descriptor network on the training scenes of ``single_scenes_dir`` (module docstring),
    and with ``pair_mix.clutter`` > 0 on the shoes of the BOP scenes of ``clutter_scenes_dir``.

    Writes ``out_dir/checkpoint.pt`` every ``checkpoint_every`` iterations and at the end, and
    ``out_dir/model.pt``. A ``checkpoint.pt`` already in ``out_dir`` is resumed; its config must
    agree with ``cfg`` except for :data:`RESUME_FREE_KEYS` (DataFileError naming the others).
    ``run`` (a :class:`~shoepose.tracking.StageRun`) gets the loss terms, ``hard_negative_fraction``
    and ``lr`` every ``log_every`` iterations. Under ``torchrun`` (WORLD_SIZE > 1) it trains with
    DistributedDataParallel, each rank taking ``batch_size / world`` pairs of every iteration (the
    values logged are means over ranks); only rank 0 writes files and logs.

    Returns the mean of each loss term (``coordinate_loss`` too with ``object_coordinates``) and
    ``hard_negative_fraction`` over the last (up to) 20
    iterations of this call, ``iterations`` (the final count), ``seconds`` (wall time of this
    call's iterations), ``pairs_per_second`` (over all ranks) and ``matches_per_pair`` (the mean
    number of matches of this call's within-scene and synthetic pairs; 0 without any).
    """
    single_scenes_dir, out_dir = Path(single_scenes_dir), Path(out_dir)
    if cfg.pair_mix.clutter and clutter_scenes_dir is None:
        raise ConfigError(f"descriptors.pair_mix.clutter = {cfg.pair_mix.clutter!r}: expected 0 without clutter scenes")
    rank, world, local_rank, started = start_distributed()
    try:
        if cfg.batch_size % world:
            raise ConfigError(f"descriptors.batch_size = {cfg.batch_size}: expected a multiple of the {world} ranks")
        device = torch_device(cfg.device, "descriptors.device", local_rank)
        return _train(
            cfg, single_scenes_dir, clutter_scenes_dir, out_dir, run if rank == 0 else None, rank, world, device
        )
    finally:
        if started:
            dist.destroy_process_group()


def _pair_loss(
    descriptors_a: torch.Tensor,
    descriptors_b: torch.Tensor,
    pair: TrainingPair,
    cfg: DescriptorsConfig,
    device: torch.device,
) -> dict[str, torch.Tensor]:
    """The loss terms of one pair (module docstring), its arrays moved to ``device``: those of
    :func:`pixelwise_contrastive_loss` on the first ``descriptor_dim`` channels, and with
    ``object_coordinates`` the coordinate term on the others (its weighted value in ``loss``)."""

    def tensor(index: np.ndarray) -> torch.Tensor:
        return torch.from_numpy(index).to(device)

    matches = (tensor(pair.matches[0]), tensor(pair.matches[1]))
    non_matches = {kind: (tensor(a), tensor(b)) for kind, (a, b) in pair.non_matches.items()}
    dim = cfg.descriptor_dim
    terms = pixelwise_contrastive_loss(
        descriptors_a[:dim], descriptors_b[:dim], matches, non_matches, cfg.non_match_margin
    )
    if cfg.object_coordinates:
        coordinate = torch.stack([
            object_coordinate_loss(descriptors[dim:], tensor(coords), cfg.coordinate_unit_m)
            for descriptors, coords in ((descriptors_a, pair.coords_a), (descriptors_b, pair.coords_b))
        ]).mean()  # fmt: skip
        terms[COORDINATE_LOSS] = coordinate
        terms["loss"] = terms["loss"] + cfg.coordinate_loss_weight * coordinate
    return terms


def _mean_over_ranks(values: dict[str, float], world: int, device: torch.device) -> dict[str, float]:
    if world == 1:
        return values
    stacked = torch.tensor(list(values.values()), dtype=torch.float64, device=device)
    dist.all_reduce(stacked)
    return dict(zip(values, (stacked / world).tolist()))


def _train(
    cfg: DescriptorsConfig,
    single_scenes_dir: Path,
    clutter_scenes_dir: Path | None,
    out_dir: Path,
    run: Any,
    rank: int,
    world: int,
    device: torch.device,
) -> dict[str, float]:
    train_dirs, held_out_dirs = split_scenes(single_scenes_dir, cfg.val_scenes)
    clutter_dirs = scene_dirs(clutter_scenes_dir) if cfg.pair_mix.clutter else []
    scenes = TrainingScenes(train_dirs, cfg.object_coordinates, clutter_dirs)
    check_pairs_possible(scenes, cfg, [object_id_of(d) for d in held_out_dirs])
    logged = LOGGED + ((COORDINATE_LOSS,) if cfg.object_coordinates else ())
    torch.manual_seed(cfg.seed)  # the same initial weights on every rank
    model = build_descriptor_net(cfg).to(device)
    imagenet = imagenet_record(model.body)
    if run is not None and imagenet is not None:
        run.log_params({"imagenet_weights": imagenet})
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.base_lr, weight_decay=cfg.weight_decay)
    scheduler = torch.optim.lr_scheduler.StepLR(optimizer, step_size=cfg.lr_decay_every, gamma=cfg.lr_decay)
    start = 0
    checkpoint_path = out_dir / CHECKPOINT_NAME
    if checkpoint_path.exists():
        start = resume_checkpoint(
            checkpoint_path,
            dataclasses.asdict(cfg),
            RESUME_FREE_KEYS,
            model,
            optimizer,
            scheduler,
            "descriptor training",
        )
        log.info("%s: resuming at iteration %d of %d", checkpoint_path, start, cfg.iterations)
    trained: nn.Module = model
    if world > 1:
        if device.type == "cuda":
            model = nn.SyncBatchNorm.convert_sync_batchnorm(model)
        device_ids = [device.index] if device.type == "cuda" else None
        trained = nn.parallel.DistributedDataParallel(model, device_ids=device_ids)
    loader = torch.utils.data.DataLoader(  # its own generator: starting it leaves the torch RNG alone
        _IterationPairs(scenes, cfg, start, rank, world),
        batch_size=None,
        shuffle=False,
        num_workers=cfg.num_workers,
        collate_fn=_as_list,
        generator=torch.Generator().manual_seed(cfg.seed),
    )
    recent: list[dict[str, float]] = []
    match_counts = torch.zeros(2, dtype=torch.float64)  # matches, pairs that have matches
    model.train()
    began = time.perf_counter()
    bar = tqdm(loader, desc="train_descriptors", initial=start, total=cfg.iterations, disable=rank != 0, unit="it")
    for it, pairs in enumerate(bar, start=start):
        images = torch.from_numpy(np.stack([rgb for pair in pairs for rgb in (pair.rgb_a, pair.rgb_b)])).to(device)
        descriptors = trained(images.permute(0, 3, 1, 2).float().div_(255))
        losses = [
            _pair_loss(descriptors[2 * k], descriptors[2 * k + 1], pair, cfg, device) for k, pair in enumerate(pairs)
        ]
        loss = torch.stack([terms["loss"] for terms in losses]).mean()
        if not torch.isfinite(loss):
            kinds = [pair.kind for pair in pairs]
            raise FloatingPointError(f"iteration {it}: non-finite loss {loss.item()} (pair kinds {kinds})")
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        lr = optimizer.param_groups[0]["lr"]
        optimizer.step()
        scheduler.step()
        values = {name: torch.stack([terms[name].detach() for terms in losses]).mean().item() for name in logged}
        values = _mean_over_ranks(values, world, device)
        for pair, terms in zip(pairs, losses):
            if pair.kind in MATCHED_KINDS:
                match_counts += torch.tensor([float(terms["matches"]), 1.0], dtype=torch.float64)
        recent = (recent + [values])[-RECENT_ITERATIONS:]
        bar.set_postfix(loss=f"{values['loss']:.3f}", lr=f"{lr:.2g}")
        done = it + 1
        if run is not None and done % cfg.log_every == 0:
            run.log_metrics(values | {"lr": lr}, step=done)
        if rank == 0 and (done % cfg.checkpoint_every == 0 or done == cfg.iterations):
            save_checkpoint(checkpoint_path, dataclasses.asdict(cfg), model, optimizer, scheduler, done)
    seconds = time.perf_counter() - began
    bar.close()
    if world > 1:
        match_counts = match_counts.to(device)
        dist.all_reduce(match_counts)
    if rank == 0:
        save_descriptor_net(out_dir / MODEL_NAME, model, cfg)
    if world > 1:
        dist.barrier()
    metrics = {name: float(np.mean([r[name] for r in recent])) for name in logged} if recent else {}
    matches, with_matches = match_counts.tolist()
    return metrics | {
        "iterations": float(cfg.iterations),
        "seconds": seconds,
        "pairs_per_second": (cfg.iterations - start) * cfg.batch_size / seconds if seconds > 0 else 0.0,
        "matches_per_pair": matches / with_matches if with_matches else 0.0,
    }
