"""Object crops for the descriptor network: the box, the image-to-crop map that training's indices
follow, the way back to image pixels, colour jitter, and a crop network's descriptor images."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shoepose.colour_jitter import jitter_colours
from shoepose.config import compose
from shoepose.descriptors.crops import (
    CROP_MARGIN,
    crop_coordinates,
    crop_image,
    crop_to_image,
    image_to_crop,
    jittered_box,
    mask_box,
)
from shoepose.descriptors.network import (
    build_descriptor_net,
    compute_descriptors,
    descriptor_channels,
    load_descriptor_net,
    save_descriptor_net,
)
from shoepose.descriptors.training import TrainingPair, _augmented
from shoepose.errors import DataFileError


def _coordinate_image(height: int, width: int) -> np.ndarray:
    """(H, W, 3) uint8 whose red is u and green is v (so bilinear sampling returns the coordinates)."""
    v, u = np.mgrid[:height, :width]
    return np.stack([u, v, np.zeros_like(u)], axis=-1).astype(np.uint8)


def _mask(height: int, width: int, u0: int, v0: int, u1: int, v1: int) -> np.ndarray:
    mask = np.zeros((height, width), bool)
    mask[v0:v1, u0:u1] = True
    return mask


def _descriptors_cfg(*overrides: str):
    return compose(["profile=ci", "descriptors.device=cpu", *overrides]).descriptors


def test_box_is_the_square_around_the_mask_with_its_margin():
    u0, v0, side = mask_box(_mask(120, 160, 40, 50, 100, 70))  # 60 x 20 pixels
    assert side == pytest.approx(60 * (1 + 2 * CROP_MARGIN))
    assert (u0 + (side - 1) / 2, v0 + (side - 1) / 2) == pytest.approx((69.5, 59.5))  # the mask's centre
    with pytest.raises(ValueError, match="empty mask"):
        mask_box(np.zeros((4, 4), bool))
    with pytest.raises(ValueError, match="bool"):
        mask_box(np.zeros((4, 4), np.uint8))


def test_jittered_boxes_span_the_scale_range_about_a_shifted_centre():
    box = mask_box(_mask(120, 160, 40, 50, 100, 70))
    rng = np.random.default_rng(0)
    boxes = np.array([jittered_box(box, (0.8, 1.8), 0.1, rng) for _ in range(500)])
    factors = boxes[:, 2] / box[2]
    assert factors.min() >= 0.8 and factors.max() <= 1.8
    assert factors.min() < 0.85 and factors.max() > 1.75  # drawn across the whole range
    centres = boxes[:, :2] + (boxes[:, 2:] - 1) / 2
    shift = np.abs(centres - (np.array(box[:2]) + (box[2] - 1) / 2)) / boxes[:, 2:]
    assert shift.max() <= 0.1 and shift.max() > 0.09
    fixed = jittered_box(box, (1.0, 1.0), 0.0, rng)
    assert fixed == pytest.approx(box)


def test_crop_pixels_show_the_image_pixels_the_map_sends_there():
    rgb = _coordinate_image(120, 160)
    box = mask_box(_mask(120, 160, 40, 50, 100, 70))
    crop = crop_image(rgb, box, 64)
    uv = np.array([[40, 50], [99, 69], [70, 60], [55, 66]])
    crop_uv = np.rint(image_to_crop(uv, box, 64)).astype(int)
    # a crop pixel is within half a crop pixel (side / 64 / 2 image pixels, under 1) of the image pixel
    sampled = crop[crop_uv[:, 1], crop_uv[:, 0], :2].astype(float)
    assert np.abs(sampled - uv).max() <= 1.0
    # and back: image pixels inside the box get the crop's values, the others NaN
    back = crop_to_image(crop.astype(np.float32), box, (120, 160))
    inside = np.isfinite(back[..., 0])
    assert inside[50:70, 40:100].all() and not inside[:, :20].any() and not inside[:20].any()
    v, u = np.nonzero(inside)
    np.testing.assert_allclose(back[v, u, 0], u, atol=0.6)
    np.testing.assert_allclose(back[v, u, 1], v, atol=0.6)


def test_cropped_coordinates_are_image_pixels_never_blends():
    pixel_uv = np.stack(np.meshgrid(np.arange(160), np.arange(120)), axis=-1).astype(np.float32)
    values = np.concatenate([pixel_uv, np.zeros((120, 160, 1), np.float32)], axis=2)  # (u, v, 0) per pixel
    values[:, :50] = np.nan  # off the object
    box = mask_box(_mask(120, 160, 30, 5, 100, 25))  # its square reaches above the image's top row
    crop = crop_coordinates(values, box, 64)
    assert crop.shape == (64, 64, 3) and crop.dtype == np.float32
    finite = np.isfinite(crop).all(axis=2)
    assert finite.any() and (~finite).any()
    np.testing.assert_array_equal(crop[finite], np.rint(crop[finite]))  # whole pixels: nearest, not bilinear
    assert (crop[finite][:, 0] >= 50).all()
    # each crop pixel takes the image pixel the map sends it to
    crop_uv = np.rint(image_to_crop(np.array([[60, 15], [99, 24]]), box, 64)).astype(int)
    assert np.abs(crop[crop_uv[:, 1], crop_uv[:, 0], :2] - [[60, 15], [99, 24]]).max() <= 1.0
    assert np.isnan(crop[0]).all()  # above the image


@pytest.mark.parametrize("rotate", [0.0, 1.0])
def test_cropped_pair_indices_follow_their_pixels(rotate):
    """Matches of each pixel with itself, cropped around two different masks: in both crops the kept
    indices show the same image pixel (to the rounding of a crop pixel)."""
    height, width, size = 120, 160, 48
    rgb = _coordinate_image(height, width)
    mask_a, mask_b = _mask(height, width, 30, 40, 90, 70), _mask(height, width, 70, 20, 130, 100)
    rng = np.random.default_rng(0)
    index = rng.integers(0, width, 400) + width * rng.integers(0, height, 400)
    pair = TrainingPair("within_scene", rgb, rgb, (index, index), {"object": (index, index)})
    cfg = _descriptors_cfg(
        f"descriptors.crop_size={size}",
        "descriptors.background_replace_prob=0",
        "descriptors.colour_jitter_prob=0",
        f"descriptors.rotate_180_prob={rotate}",
    )
    cropped = _augmented(pair, mask_a, mask_b, cfg, np.random.default_rng(1))
    assert cropped.rgb_a.shape == cropped.rgb_b.shape == (size, size, 3)
    index_a, index_b = cropped.matches
    assert 20 < len(index_a) < len(index)  # pixels outside either crop are dropped
    np.testing.assert_array_equal(cropped.non_matches["object"][0], index_a)
    shown_a = cropped.rgb_a.reshape(-1, 3)[index_a, :2].astype(float)  # the image (u, v) each index shows
    shown_b = cropped.rgb_b.reshape(-1, 3)[index_b, :2].astype(float)
    # half a crop pixel's diagonal, in image pixels of the larger (jittered) box, and the uint8 rounding
    largest_side = cfg.crop_scale_range[1] * max(mask_box(mask_a)[2], mask_box(mask_b)[2])
    tolerance = 2 * (0.71 * largest_side / size + 0.5)
    assert np.abs(shown_a - shown_b).max() <= tolerance


def test_colour_jitter_turns_hues_and_keeps_greys_grey():
    rng = np.random.default_rng(0)
    rgb = np.zeros((8, 8, 3), np.uint8)
    rgb[:4] = (200, 30, 30)  # red
    rgb[4:] = (120, 120, 120)  # grey
    jittered = [jitter_colours(rgb, rng) for _ in range(20)]
    assert all(j.shape == rgb.shape and j.dtype == np.uint8 for j in jittered)
    hues = [cv2.cvtColor(j[:1, :1], cv2.COLOR_RGB2HSV_FULL)[0, 0, 0] for j in jittered]
    assert np.ptp(hues) > 100  # red becomes other colours
    for j in jittered:
        grey = j[4:].astype(int)
        assert np.abs(grey - grey[..., :1]).max() <= 1  # no hue where there was none


def test_crop_network_describes_the_mask_box_only(tmp_path):
    cfg = _descriptors_cfg("descriptors.crop_size=32")
    model = build_descriptor_net(cfg)
    rgb = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    mask = _mask(60, 80, 20, 10, 40, 30)
    descriptors = compute_descriptors(model, rgb, mask)
    described = np.isfinite(descriptors).all(axis=2)
    assert descriptors.shape == (60, 80, descriptor_channels(cfg.descriptor_dim, cfg.object_coordinates))
    assert described[mask].all() and not described[:, 60:].any()
    assert np.isnan(compute_descriptors(model, rgb, np.zeros((60, 80), bool))).all()
    with pytest.raises(ValueError, match="needs the object's mask"):
        compute_descriptors(model, rgb)
    # the crop size travels with the model file, and a file of another crop size is refused
    save_descriptor_net(tmp_path / "model.pt", model, cfg)
    np.testing.assert_allclose(
        compute_descriptors(load_descriptor_net(tmp_path / "model.pt", cfg), rgb, mask), descriptors
    )
    with pytest.raises(DataFileError, match=r"crop_size \(file 32, config 0\)"):
        load_descriptor_net(tmp_path / "model.pt", _descriptors_cfg("descriptors.crop_size=0"))
