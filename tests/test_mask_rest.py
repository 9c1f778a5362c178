"""The rest of a mask: which pixels a pose leaves unexplained, two shoes in one mask, and each
registration's score."""

import dataclasses

import numpy as np
import pytest

from shoepose.evaluation.pose_errors import rotation_error_deg, translation_error_cm
from shoepose.geometry.camera import PinholeCamera, depth_to_points
from shoepose.io.bop import read_bop_scene
from shoepose.pose.mask_rest import register_mask, unexplained_mask
from shoepose.pose.pipeline import observer, oracle_descriptors, registration_for_source
from shoepose.pose.turn_check import DepthView, free_space_fraction
from shoepose.predict import Predictor

CAMERA = PinholeCamera(64, 48, 60.0, 60.0, 31.5, 23.5)


def test_unexplained_mask_keeps_the_mask_pixels_far_from_the_template():
    """A plane 0.5 m away; the template covers the left half: the rest is the mask's right half,
    without the pixels that have no depth."""
    depth_m = np.full((48, 64), 0.5, np.float32)
    depth_m[10, 50] = np.nan
    depth_m[12, 52] = 0.0
    left = np.zeros((48, 64), bool)
    left[:, :32] = True
    template_points_camera_m, _ = depth_to_points(CAMERA, depth_m, left)
    mask = np.zeros((48, 64), bool)
    mask[5:40, 10:60] = True
    rest = unexplained_mask(CAMERA, depth_m, mask, template_points_camera_m, 0.01)
    expected = mask & ~left & np.isfinite(depth_m) & (depth_m > 0)
    expected[:, 32] = False  # a pixel is 8.3 mm at 0.5 m: the column next to the template is within 1 cm
    np.testing.assert_array_equal(rest, expected)
    assert not unexplained_mask(CAMERA, depth_m, mask, template_points_camera_m, 1.0).any()
    with pytest.raises(ValueError, match=r"template_points_camera_m: expected shape \(M, 3\)"):
        unexplained_mask(CAMERA, depth_m, mask, template_points_camera_m[:, :2], 0.01)
    with pytest.raises(ValueError, match="distance_m"):
        unexplained_mask(CAMERA, depth_m, mask, template_points_camera_m, 0.0)


def _two_shoes(scene):
    """(im_id, (g, h)): the first image with two well-visible shoes, and its two most visible."""
    for im_id, image in scene.images.items():
        well = [g for g, info in enumerate(image.gt_info) if info["visib_fract"] >= 0.5]
        if len(well) >= 2:
            g, h = sorted(well, key=lambda k: -image.gt_info[k]["px_count_visib"])[:2]
            return im_id, (g, h)
    raise AssertionError(f"no image with two well-visible shoes in {scene.scene_dir}")


def _hits(registrations, truths, T_template_model) -> list[int]:
    """The index of the truth each registration's pose is within 10 deg, 2 cm of (-1: none)."""
    out = []
    for done in registrations:
        T = done.result.T_camera_template @ T_template_model
        near = [
            k for k, T_gt in enumerate(truths) if rotation_error_deg(T, T_gt) < 10 and translation_error_cm(T, T_gt) < 2
        ]
        out.append(near[0] if near else -1)
    return out


def test_a_mask_over_two_shoes_gives_both_poses(pipeline):
    """Two shoes of a ci clutter image under one mask (as Mask R-CNN gives touching shoes), oracle
    descriptors: the first registration takes one shoe, the rest of the mask the other. A shoe's own mask has no rest
    worth registering, and with no rest rounds a mask gives one registration."""
    results = pipeline / "results" / "ci"
    predictor = Predictor(results, mask_source="none")
    scene = read_bop_scene(results / "scenes" / "clutter" / "000000")
    im_id, pair = _two_shoes(scene)
    image = scene.images[im_id]
    camera, depth_m = image.camera, scene.depth_m(im_id)
    truths = [image.gts[g].T_camera_model for g in pair]
    cfg = registration_for_source(predictor.config.registration, "oracle")
    observe_mask = observer(camera, depth_m, scene.rgb(im_id), oracle_descriptors(scene, im_id), predictor.network, cfg)

    templates = predictor.templates.registration["oracle"]

    def registrations(mask, cfg, view=None):
        rng = np.random.default_rng(0)
        return register_mask(
            "multilink",
            templates,
            predictor.templates.points_m,
            mask,
            observe_mask(mask),
            observe_mask,
            camera,
            depth_m,
            cfg,
            rng,
            view,
        )

    both = scene.mask_visib(im_id, pair[0]) | scene.mask_visib(im_id, pair[1])
    merged = registrations(both, cfg)
    assert [d.round for d in merged] == [0, 1]
    assert sorted(_hits(merged, truths, predictor.templates.T_template_model)) == [0, 1]
    assert not (merged[1].mask & ~both).any() and merged[1].mask.sum() < both.sum()

    own = registrations(scene.mask_visib(im_id, pair[0]), cfg)
    assert len(own) == 1 and _hits(own, truths, predictor.templates.T_template_model) == [0]
    no_rest = dataclasses.replace(cfg, mask_rest=dataclasses.replace(cfg.mask_rest, rounds=0))
    assert len(registrations(both, no_rest)) == 1

    # without the frame's depth the score is the fitness; with it, less the weighted free space
    assert [d.score for d in merged] == [d.result.fitness for d in merged]
    view = DepthView(camera, depth_m)
    seen = registrations(both, cfg, view)
    assert [d.round for d in seen] == [0, 1]
    for done in seen:
        posed = done.result.posed_points_camera_m(templates[done.template].points_m, templates[done.template].centre_m)
        free = free_space_fraction(posed, view, cfg.score.free_space_margin_m)
        assert done.score == pytest.approx(done.result.fitness - cfg.score.free_space_weight * free)
