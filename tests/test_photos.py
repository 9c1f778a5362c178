"""The bundled photos that Mask R-CNN's training images take as backgrounds and negatives."""

import numpy as np

from shoepose.segmentation.photos import MATPLOTLIB_PHOTOS, SKIMAGE_PHOTOS, bundled_photos, photo_crop


def test_every_bundled_photo_loads_as_rgb():
    photos = bundled_photos()
    assert len(photos) == len(SKIMAGE_PHOTOS) + len(MATPLOTLIB_PHOTOS)
    assert all(p.ndim == 3 and p.shape[2] == 3 and p.dtype == np.uint8 and min(p.shape[:2]) >= 150 for p in photos)
    assert len({p.tobytes()[:4096] for p in photos}) == len(photos)


def test_photo_crops_have_the_size_asked_vary_and_repeat_for_a_seed():
    photos = bundled_photos()
    crops = [photo_crop(photos, 80, 60, np.random.default_rng(seed)) for seed in range(8)]
    assert all(c.shape == (60, 80, 3) and c.dtype == np.uint8 for c in crops)
    assert len({c.tobytes() for c in crops}) == 8
    np.testing.assert_array_equal(photo_crop(photos, 80, 60, np.random.default_rng(3)), crops[3])
    assert all(c.std() > 1 for c in crops)  # a view of a photo, not a flat fill
