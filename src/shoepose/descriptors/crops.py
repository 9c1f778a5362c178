"""Object crops for the descriptor network: a square box around a mask, resampled to a fixed size.

Conventions, stated once:

- Pixel centres are at integer (u, v); a box is ``(u0, v0, side)`` in image pixels, float: its
  top-left corner is the pixel-centre coordinate ``(u0, v0)`` and it spans ``side`` pixels each way.
- A crop of ``size`` pixels maps image pixel (u, v) to crop pixel ``((u - u0) * k, (v - v0) * k)``
  with ``k = size / side`` (:func:`image_to_crop`); the crop is sampled bilinearly, pixels outside
  the image taking the nearest image pixel's colour (``BORDER_REPLICATE``), in training and at
  inference alike.
- The box of a mask (:func:`mask_box`) is the square around the mask's bounding box, centred on it,
  whose side is the bounding box's longer side times ``1 + 2 * margin``. So an object fills about
  the same share of every crop whatever its distance from the camera: the network sees a shoe 45
  pixels long (0.9 m away) at the size of one 120 pixels long.
"""

from __future__ import annotations

from collections.abc import Sequence

import cv2
import numpy as np

# the share of the mask's longer side added on each side of the box
CROP_MARGIN = 0.15


def mask_box(mask: np.ndarray, margin: float = CROP_MARGIN) -> tuple[float, float, float]:
    """The square box ``(u0, v0, side)`` around the non-empty (H, W) bool ``mask`` (module docstring)."""
    if mask.ndim != 2 or mask.dtype != bool:
        raise ValueError(f"mask: expected an (H, W) bool array, got shape {mask.shape}, dtype {mask.dtype}")
    v, u = np.nonzero(mask)
    if len(u) == 0:
        raise ValueError("mask: expected at least one pixel to put a crop box around, got an empty mask")
    centre_u, centre_v = (u.min() + u.max()) / 2, (v.min() + v.max()) / 2
    side = (max(u.max() - u.min(), v.max() - v.min()) + 1) * (1 + 2 * margin)
    return centre_u - (side - 1) / 2, centre_v - (side - 1) / 2, float(side)


def jittered_box(
    box: tuple[float, float, float],
    scale_range: Sequence[float],
    shift_jitter: float,
    rng: np.random.Generator,
) -> tuple[float, float, float]:
    """``box`` with its side times U(low, high) of ``scale_range`` and its centre moved by up to ``shift_jitter``
    of the new side in u and v (training augmentation)."""
    u0, v0, side = box
    centre = np.array([u0, v0]) + (side - 1) / 2
    side = side * rng.uniform(*scale_range)
    centre = centre + rng.uniform(-shift_jitter, shift_jitter, 2) * side
    return float(centre[0] - (side - 1) / 2), float(centre[1] - (side - 1) / 2), float(side)


def _image_to_crop_affine(box: tuple[float, float, float], size: int) -> np.ndarray:
    u0, v0, side = box
    k = size / side
    return np.array([[k, 0.0, -k * u0], [0.0, k, -k * v0]])


def image_to_crop(uv: np.ndarray, box: tuple[float, float, float], size: int) -> np.ndarray:
    """(N, 2) float crop pixel coordinates of the (N, 2) image pixels ``uv``."""
    affine = _image_to_crop_affine(box, size)
    return uv.astype(np.float64) @ affine[:, :2].T + affine[:, 2]


def crop_image(rgb: np.ndarray, box: tuple[float, float, float], size: int) -> np.ndarray:
    """The (size, size, 3) uint8 crop of the (H, W, 3) uint8 ``rgb`` in ``box``."""
    return cv2.warpAffine(
        rgb, _image_to_crop_affine(box, size), (size, size), flags=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE
    )


def crop_coordinates(values: np.ndarray, box: tuple[float, float, float], size: int) -> np.ndarray:
    """The (size, size, C) float32 crop of the (H, W, C) float32 ``values`` in ``box``, each crop pixel
    the value of its nearest image pixel (never a blend across a silhouette), NaN outside the image."""
    return cv2.warpAffine(
        values,
        _image_to_crop_affine(box, size),
        (size, size),
        flags=cv2.INTER_NEAREST,
        borderMode=cv2.BORDER_CONSTANT,
        borderValue=(np.nan,) * 4,
    )


def crop_to_image(crop_values: np.ndarray, box: tuple[float, float, float], image_shape: tuple[int, int]) -> np.ndarray:
    """(H, W, D) float32: the (size, size, D) ``crop_values`` sampled back at every image pixel of ``box``
    (bilinearly), NaN at the pixels outside it."""
    size, dim = crop_values.shape[0], crop_values.shape[2]
    height, width = image_shape
    out = np.full((height, width, dim), np.nan, dtype=np.float32)
    u0, v0, side = box
    u_lo, v_lo = max(int(np.ceil(u0)), 0), max(int(np.ceil(v0)), 0)
    u_hi, v_hi = min(int(np.floor(u0 + side - 1)), width - 1), min(int(np.floor(v0 + side - 1)), height - 1)
    if u_hi < u_lo or v_hi < v_lo:
        return out
    u, v = np.meshgrid(np.arange(u_lo, u_hi + 1), np.arange(v_lo, v_hi + 1))
    crop_uv = image_to_crop(np.stack([u.ravel(), v.ravel()], axis=1), box, size).astype(np.float32)
    map_u = crop_uv[:, 0].reshape(u.shape)
    map_v = crop_uv[:, 1].reshape(u.shape)
    sampled = np.stack(
        [
            cv2.remap(
                np.ascontiguousarray(crop_values[..., d]),
                map_u,
                map_v,
                cv2.INTER_LINEAR,
                borderMode=cv2.BORDER_REPLICATE,
            )
            for d in range(dim)
        ],
        axis=-1,
    )
    out[v_lo : v_hi + 1, u_lo : u_hi + 1] = sampled
    return out
