"""Real photographs for Mask R-CNN's training images: the backgrounds and shoe-free negatives that
teach it that a real room's chairs, cups and people are not shoes.

The photos are those that installed dependencies ship (nothing is downloaded): scikit-image's
bundled sample images and matplotlib's portrait of Grace Hopper. Greyscale ones are repeated to
three channels. :func:`photo_crop` draws a random view of one: a square-ish window of 30-100 % of
the photo's short side, resized to the requested size, mirrored half the time, its brightness,
contrast and saturation jittered. Images are (H, W, 3) uint8 RGB.
"""

from __future__ import annotations

import functools

import cv2
import matplotlib.cbook
import numpy as np
import skimage.data

from shoepose.io.images import read_rgb

# scikit-image's bundled photographs and textures (skimage.data.<name>), none of a shoe
SKIMAGE_PHOTOS = (
    "astronaut",
    "brick",
    "camera",
    "cat",
    "clock",
    "coffee",
    "coins",
    "grass",
    "gravel",
    "moon",
    "page",
    "rocket",
    "text",
)
MATPLOTLIB_PHOTOS = ("grace_hopper.jpg",)


@functools.cache
def bundled_photos() -> tuple[np.ndarray, ...]:
    """Every photo of :data:`SKIMAGE_PHOTOS` and :data:`MATPLOTLIB_PHOTOS` as (H, W, 3) uint8 RGB."""
    photos = [getattr(skimage.data, name)() for name in SKIMAGE_PHOTOS]
    photos += [read_rgb(matplotlib.cbook.get_sample_data(name, asfileobj=False)) for name in MATPLOTLIB_PHOTOS]
    rgb = []
    for photo in photos:
        photo = np.asarray(photo)
        if photo.ndim == 2:
            photo = np.repeat(photo[:, :, None], 3, axis=2)
        rgb.append(np.ascontiguousarray(photo[:, :, :3].astype(np.uint8)))
    return tuple(rgb)


def photo_crop(photos: tuple[np.ndarray, ...], width: int, height: int, rng: np.random.Generator) -> np.ndarray:
    """A random (height, width, 3) uint8 view of one of ``photos`` (module docstring)."""
    photo = photos[int(rng.integers(len(photos)))]
    rows, cols = photo.shape[:2]
    side = rng.uniform(0.3, 1.0) * min(rows, cols)
    aspect = width / height * rng.uniform(0.8, 1.25)
    crop_w, crop_h = min(cols, max(8, round(side * np.sqrt(aspect)))), min(rows, max(8, round(side / np.sqrt(aspect))))
    top, left = int(rng.integers(rows - crop_h + 1)), int(rng.integers(cols - crop_w + 1))
    view = cv2.resize(photo[top : top + crop_h, left : left + crop_w], (width, height), interpolation=cv2.INTER_AREA)
    if rng.random() < 0.5:
        view = view[:, ::-1]
    image = view.astype(np.float32)
    grey = image.mean(axis=2, keepdims=True)
    image = grey + rng.uniform(0.5, 1.5) * (image - grey)  # saturation
    image = image.mean() + rng.uniform(0.7, 1.3) * (image - image.mean())  # contrast
    image = image * rng.uniform(0.6, 1.4)  # brightness
    return np.clip(image, 0, 255).astype(np.uint8)
