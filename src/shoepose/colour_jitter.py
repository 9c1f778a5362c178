"""Colour jitter for training images, shared by Mask R-CNN and DON. Images are (H, W, 3) uint8 RGB.

Our shoes differ mostly in colour; turning each training image's hue makes a network learn their
shape and pattern layout rather than the training shoes' colours.
"""

from __future__ import annotations

import cv2
import numpy as np

# saturation x U(0.5, 1.5), brightness x U(0.7, 1.3); the hue turns uniformly
SATURATION_JITTER = 0.5
VALUE_JITTER = 0.3


def jitter_colours(rgb: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """``rgb`` (H, W, 3) uint8 with its hue turned by a uniform random angle, its saturation scaled
    by U(1 - SATURATION_JITTER, 1 + SATURATION_JITTER) and its brightness by U(1 - VALUE_JITTER, 1 + VALUE_JITTER)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV_FULL).astype(np.float64)  # every channel in [0, 255]
    hsv[..., 0] = (hsv[..., 0] + rng.uniform(0, 256)) % 256
    hsv[..., 1] *= rng.uniform(1 - SATURATION_JITTER, 1 + SATURATION_JITTER)
    hsv[..., 2] *= rng.uniform(1 - VALUE_JITTER, 1 + VALUE_JITTER)
    return cv2.cvtColor(np.clip(hsv, 0, 255).astype(np.uint8), cv2.COLOR_HSV2RGB_FULL)
