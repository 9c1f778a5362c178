"""SLIC superpixel mask refinement (the report's Algorithm 1) and the mask loss it is tuned on.

Conventions, stated once:

- Images are (h, w, 3) uint8 RGB, masks (h, w) bool, boxes ``[x0, y0, x1, y1]`` float pixels (the
  detector's; :func:`~shoepose.segmentation.slic_crops.pixel_box` turns one into pixels).
- ``k`` (``n_segments``) is SLIC's resolution: the number of superpixels scikit-image aims for in
  the image it is given (it may make somewhat fewer or more). ``k = 0`` means *no refinement*: the
  mask comes back unchanged and SLIC is not run.
- Refinement only ever adds pixels: every superpixel holding at least one mask pixel joins the mask
  whole, so the result contains the input and is the union of the superpixels it touches.
- Loss of a mask against the ground truth: ``L(m, e, n) = (w m + e) / n`` with ``m`` missing pixels
  (in the ground truth, not in the mask), ``e`` extra pixels (in the mask, not in the ground truth),
  ``n`` ground-truth pixels and ``w`` the weight of a missing pixel (25 in the report). It is
  undefined for an empty ground truth (``n = 0``), and :func:`mask_loss` raises then.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from skimage.segmentation import slic

from shoepose.config import SlicConfig
from shoepose.segmentation.slic_crops import paste_crop, pixel_box, resize_mask, resize_rgb

COLOUR_SPACES = ("lab", "rgb")
MODES = ("resize100", "native")


def slic_kwargs(cfg: SlicConfig) -> dict[str, Any]:
    """The keyword arguments of :func:`superpixels` and :func:`refine_mask` besides k."""
    return {
        "compactness": cfg.compactness,
        "sigma": cfg.sigma,
        "colour_space": cfg.colour_space,
        "max_num_iter": cfg.max_num_iter,
    }


def _check_rgb_mask(rgb: np.ndarray, mask: np.ndarray) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        got = f"shape {rgb.shape}, dtype {rgb.dtype}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ValueError(f"rgb: expected an (h, w, 3) uint8 image, got {got}")
    if not isinstance(mask, np.ndarray) or mask.dtype != bool or mask.shape != rgb.shape[:2]:
        got = f"shape {mask.shape}, dtype {mask.dtype}" if isinstance(mask, np.ndarray) else type(mask).__name__
        raise ValueError(f"mask: expected an {rgb.shape[:2]} bool mask to match rgb, got {got}")


def superpixels(
    rgb: np.ndarray,
    n_segments: int,
    compactness: float,
    sigma: float,
    colour_space: str = "lab",
    max_num_iter: int = 10,
) -> np.ndarray:
    """SLIC labels (h, w) int of an (h, w, 3) uint8 image, counting from 0, aiming at ``n_segments >= 1``
    superpixels (each connected)."""
    if n_segments < 1:
        raise ValueError(f"n_segments: SLIC needs at least 1 superpixel, got {n_segments}")
    if colour_space not in COLOUR_SPACES:
        raise ValueError(f"colour_space: expected one of {COLOUR_SPACES}, got {colour_space!r}")
    return slic(
        rgb,
        n_segments=n_segments,
        compactness=compactness,
        sigma=sigma,
        max_num_iter=max_num_iter,
        convert2lab=colour_space == "lab",
        start_label=0,
        channel_axis=-1,
    )


def refine_mask(
    rgb: np.ndarray,
    mask: np.ndarray,
    n_segments: int,
    compactness: float,
    sigma: float,
    colour_space: str = "lab",
    max_num_iter: int = 10,
) -> np.ndarray:
    """Algorithm 1: ``mask`` (h, w) bool grown by every SLIC superpixel of ``rgb`` (h, w, 3) uint8
    that holds at least one of its pixels; a new (h, w) bool array.

    ``n_segments = 0`` (no refinement) and an empty mask return a copy of ``mask`` without running
    SLIC. Other arguments as :func:`superpixels`.
    """
    _check_rgb_mask(rgb, mask)
    if n_segments < 0:
        raise ValueError(f"n_segments: expected k >= 0 (0 = no refinement), got {n_segments}")
    if n_segments == 0 or not mask.any():
        return mask.copy()
    labels = superpixels(rgb, n_segments, compactness, sigma, colour_space, max_num_iter)
    touched = np.bincount(labels[mask], minlength=int(labels.max()) + 1) > 0
    return touched[labels]


def refine_detection(
    rgb_full: np.ndarray, box_xyxy: np.ndarray, mask_full: np.ndarray, settings: SlicConfig
) -> np.ndarray:
    """One detection's mask (H, W) bool refined inside its box with k = ``settings.n_segments``.

    ``settings.mode == "resize100"`` is the report's way: the box's RGB and mask are resized to
    ``settings.crop_size`` squared, refined there, and the result resized back (nearest) into the
    box. ``"native"`` refines at the box's own size. Either way the refined box is OR-ed into
    ``mask_full`` (resampling never removes a pixel), so the result contains the input; pixels
    outside the box stay as they were.
    """
    if settings.mode not in MODES:
        raise ValueError(f"settings.mode: expected one of {MODES}, got {settings.mode!r}")
    _check_rgb_mask(rgb_full, mask_full)
    box = pixel_box(box_xyxy, rgb_full.shape[:2])
    x0, y0, x1, y1 = box
    crop_rgb, crop_mask = rgb_full[y0:y1, x0:x1], mask_full[y0:y1, x0:x1]
    if settings.mode == "resize100":
        side = (settings.crop_size, settings.crop_size)
        crop_rgb, crop_mask = resize_rgb(crop_rgb, side), resize_mask(crop_mask, side)
    refined = refine_mask(crop_rgb, crop_mask, settings.n_segments, **slic_kwargs(settings))
    return mask_full | paste_crop(refined, box, mask_full.shape)


# --------------------------------------------------------------------------- the loss


@dataclass(frozen=True)
class MaskStats:
    """A mask against its ground truth: pixel counts ``missing`` (m), ``extra`` (e), ``n_gt`` (n),
    and ``iou`` (1.0 when both are empty)."""

    missing: int
    extra: int
    n_gt: int
    iou: float

    def loss(self, weight_missing: float = 25.0) -> float:
        """``L(m, e, n) = (w m + e) / n``; ValueError when the ground truth is empty."""
        if self.n_gt == 0:
            raise ValueError("mask loss: undefined for an empty ground-truth mask (n = 0)")
        return (weight_missing * self.missing + self.extra) / self.n_gt


def mask_stats(mask: np.ndarray, gt: np.ndarray) -> MaskStats:
    """:class:`MaskStats` of the (h, w) bool ``mask`` against the (h, w) bool ground truth ``gt``."""
    for name, array in (("mask", mask), ("gt", gt)):
        if not isinstance(array, np.ndarray) or array.dtype != bool or array.ndim != 2:
            got = f"shape {array.shape}, dtype {array.dtype}" if isinstance(array, np.ndarray) else type(array).__name__
            raise ValueError(f"{name}: expected an (h, w) bool mask, got {got}")
    if mask.shape != gt.shape:
        raise ValueError(f"mask {mask.shape} and gt {gt.shape} differ in shape")
    intersection = int(np.count_nonzero(mask & gt))
    n_mask, n_gt = int(np.count_nonzero(mask)), int(np.count_nonzero(gt))
    union = n_mask + n_gt - intersection
    return MaskStats(n_gt - intersection, n_mask - intersection, n_gt, intersection / union if union else 1.0)


def mask_loss(refined: np.ndarray, gt: np.ndarray, weight_missing: float = 25.0) -> float:
    """``L(m, e, n)`` (module docstring) of the (h, w) bool ``refined`` against ``gt``; ValueError if
    ``gt`` is empty."""
    return mask_stats(refined, gt).loss(weight_missing)
