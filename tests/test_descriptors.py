"""DON training: correspondences against the renderer's ground truth, the contrastive loss on known
numbers, and the training loop (loss falls, resume repeats an uninterrupted run, bad input is named).

Scenes are rendered for real into tmp_path with the ci profile and the sensor noise off: three
single-shoe scenes of four views at 160x120 for the correspondences, and three of two views at
80x60 for training (the smallest images the stride-8 network handles, to keep the steps cheap).
"""

from __future__ import annotations

import dataclasses
import itertools
import shutil
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
import torch
import torchvision
from recording_run import RecordingRun
from scipy.spatial import cKDTree

from shoepose.config import compose
from shoepose.descriptors.coordinate_loss import (
    BACKGROUND_COORDINATES_M,
    BACKGROUND_WEIGHT,
    SMOOTH_L1_BETA_M,
    object_coordinate_loss,
)
from shoepose.descriptors.correspondences import (
    NON_MATCH_EXCLUSION_RADIUS_PX,
    camera_motion_m,
    find_matches,
    flat_index,
    pick_frame_pair,
    sample_cross_object_pairs,
    sample_non_matches,
)
from shoepose.descriptors.loss import pixelwise_contrastive_loss
from shoepose.descriptors.network import (
    build_descriptor_net,
    compute_descriptors,
    descriptor_channels,
    foreground_pixels,
    load_descriptor_net,
    save_descriptor_net,
)
from shoepose.descriptors.scenes import split_scenes
from shoepose.descriptors.training import (
    CLUTTER_MIN_VISIBLE_FRACTION,
    PAIR_KINDS,
    TrainingScenes,
    check_pairs_possible,
    paste_object,
    random_offset,
    replace_background,
    sample_pair,
    train_descriptors,
)
from shoepose.errors import ConfigError, DataFileError
from shoepose.evaluation.table3 import box_pixels, network_descriptor_images
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import make_transform
from shoepose.imagenet_backbone import VARIANTS, imagenet_checkpoint
from shoepose.io.don import GROUND_TRUTH_DIR, read_don_scene
from shoepose.io.images import read_object_coords
from shoepose.pose.pipeline import observed_pixels, observer
from shoepose.synth.objects import make_objects
from shoepose.synth.scenes import render_clutter_scenes, render_single_scenes

# at 160x120 a pixel is 3-7 mm on the shoe; matches snap to the nearest pixel centre in B, so their
# true points differ by up to about half a pixel diagonal there (measured: at most 6.9 mm)
MATCH_TOLERANCE_M = 0.01
SMALL_CAMERA = [
    "render.camera.width=80",
    "render.camera.height=60",
    "render.camera.fx=65.625",
    "render.camera.fy=65.625",
    "render.camera.cx=39.5",
    "render.camera.cy=29.5",
]


def _render(root: Path, *overrides: str) -> Path:
    cfg = compose(["profile=ci", "render.sensor.enabled=false", "render_single.num_scenes=3", *overrides])
    make_objects(cfg.objects, root / "models", root / "models_info.json")
    render_single_scenes(cfg.render, cfg.render_single, root / "models", root / "single")
    return root / "single"


@pytest.fixture(scope="module", autouse=True)
def one_torch_thread():
    """One intra-op thread: on a shared 2-core machine a second one makes each step 4x slower."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


@pytest.fixture(scope="module")
def ci_scenes(tmp_path_factory) -> Path:
    """Three scenes (three shoes) of four views at 160x120."""
    return _render(tmp_path_factory.mktemp("ci_scenes"))


@pytest.fixture(scope="module")
def small_scenes(tmp_path_factory) -> Path:
    """Three scenes (three shoes) of two views at 80x60."""
    return _render(tmp_path_factory.mktemp("small_scenes"), "render_single.views_per_scene=2", *SMALL_CAMERA)


@pytest.fixture(scope="module")
def ci_clutter(ci_scenes) -> Path:
    """Two clutter scenes of the two training shoes of ``ci_scenes`` (render_clutter_train's, at 160x120)."""
    cfg = compose(["profile=ci", "render.sensor.enabled=false"])
    out_dir = ci_scenes.parent / "clutter"
    render_clutter_scenes(cfg.render, cfg.render_clutter_train, ci_scenes.parent / "models", out_dir, obj_ids=[1, 2])
    return out_dir


CLUTTER_ALONE = (
    "descriptors.pair_mix.within_scene=0",
    "descriptors.pair_mix.different_object=0",
    "descriptors.pair_mix.synthetic_multi_object=0",
    "descriptors.pair_mix.clutter=1",
)
# a network without the coordinate channels, and so without the pose stage's foreground gate
WITHOUT_COORDINATES = ("descriptors.object_coordinates=false", "registration.don.observation.foreground_distance_m=0")


def _descriptors(*overrides: str):
    return compose(
        [
            "profile=ci",
            "descriptors.device=cpu",
            "descriptors.val_scenes=1",
            "descriptors.matches_per_pair=200",
            "descriptors.non_matches_per_match=20",
            "descriptors.log_every=1",
            *overrides,
        ]
    ).descriptors


def _matches(scene, a: int, b: int, num_samples: int, seed: int, depth_b_m=None):
    depth_b_m = scene.depth_m(b) if depth_b_m is None else depth_b_m
    return find_matches(
        scene.camera,
        scene.depth_m(a),
        scene.frames[a].T_world_camera,
        scene.mask(a),
        scene.camera,
        depth_b_m,
        scene.frames[b].T_world_camera,
        num_samples,
        0.005,
        np.random.default_rng(seed),
    )


# --------------------------------------------------------------------------- correspondences


def test_matches_show_the_same_object_point(ci_scenes):
    errors, on_object = [], []
    for scene_dir in sorted(ci_scenes.iterdir())[:2]:
        scene = read_don_scene(scene_dir)
        truth = scene_dir / GROUND_TRUTH_DIR
        coords = {i: read_object_coords(truth / f"{i:06d}_object_coords.png") for i in scene.frames}
        for a, b in itertools.permutations(scene.frames, 2):
            uv_a, uv_b = _matches(scene, a, b, 2000, seed=a * 10 + b)
            assert uv_a.dtype == uv_b.dtype == np.int64 and uv_a.shape == uv_b.shape
            difference = coords[a][uv_a[:, 1], uv_a[:, 0]] - coords[b][uv_b[:, 1], uv_b[:, 0]]
            on_object.append(~np.isnan(difference[:, 0]))
            errors.append(np.linalg.norm(difference[on_object[-1]], axis=1))
    errors, on_object = np.concatenate(errors), np.concatenate(on_object)
    assert len(on_object) > 5000
    # the rest land on the table right beside the sole, within the occlusion margin of the point
    assert on_object.mean() > 0.995
    assert errors.max() < MATCH_TOLERANCE_M and np.median(errors) < 0.004


def test_points_hidden_in_b_find_no_match(ci_scenes):
    hidden_pixels, matched_hidden = 0, 0
    for scene_dir in sorted(ci_scenes.iterdir())[:2]:
        scene = read_don_scene(scene_dir)
        truth = scene_dir / GROUND_TRUTH_DIR
        coords = {i: read_object_coords(truth / f"{i:06d}_object_coords.png") for i in scene.frames}
        for a, b in itertools.permutations(scene.frames, 2):
            # a point of A is hidden in B (behind the shoe itself, or out of view) when no pixel of B
            # shows the shoe within 1.5 cm of it (visible points have one within half a pixel, < 7 mm)
            visible_b = coords[b][~np.isnan(coords[b][..., 0])]
            v, u = np.nonzero(scene.mask(a))
            distance, _ = cKDTree(visible_b).query(coords[a][v, u])
            hidden = np.zeros(scene.mask(a).shape, bool)
            hidden[v[distance > 0.015], u[distance > 0.015]] = True
            uv_a, _ = _matches(scene, a, b, scene.mask(a).sum(), seed=0)  # every pixel of A's mask
            hidden_pixels += hidden.sum()
            matched_hidden += hidden[uv_a[:, 1], uv_a[:, 0]].sum()
    assert hidden_pixels > 5000 and matched_hidden == 0


@pytest.mark.parametrize("box_depth_m", [0.05, 5.0], ids=["occluder_in_front", "shoe_missing"])
def test_matches_are_rejected_where_b_sees_another_surface(ci_scenes, box_depth_m):
    scene = read_don_scene(sorted(ci_scenes.iterdir())[0])
    a, b = max(itertools.permutations(scene.frames, 2), key=lambda pair: len(_matches(scene, *pair, 1000, seed=0)[0]))
    uv_a, uv_b = _matches(scene, a, b, 1000, seed=0)
    centre = np.median(uv_b, axis=0).astype(int)
    in_box = (np.abs(uv_b - centre) <= 8).all(axis=1)
    assert in_box.sum() >= 50
    depth_b = scene.depth_m(b)
    box = (slice(centre[1] - 8, centre[1] + 9), slice(centre[0] - 8, centre[0] + 9))
    depth_b[box] = box_depth_m  # something 5 cm from the camera, or a wall far behind where the shoe was
    kept_a, kept_b = _matches(scene, a, b, 1000, seed=0, depth_b_m=depth_b)
    # the same pixels of A are drawn (same seed); exactly those that land in the box are gone
    np.testing.assert_array_equal(kept_a, uv_a[~in_box])
    np.testing.assert_array_equal(kept_b, uv_b[~in_box])


def test_matches_need_depth_in_both_views(ci_scenes):
    scene = read_don_scene(sorted(ci_scenes.iterdir())[0])
    no_depth = np.zeros((scene.camera.height, scene.camera.width), np.float32)
    assert len(_matches(scene, 0, 1, 500, seed=0, depth_b_m=no_depth)[0]) == 0
    with pytest.raises(ValueError, match=r"depth_b_m: expected shape \(120, 160\).*\(60, 80\)"):
        _matches(scene, 0, 1, 500, seed=0, depth_b_m=no_depth[::2, ::2])


def test_non_matches_lie_on_the_regions_asked_for():
    rng = np.random.default_rng(0)
    mask_b = np.zeros((30, 40), bool)
    mask_b[5:20, 10:30] = True
    uv_b = np.stack([rng.integers(10, 30, 50), rng.integers(5, 20, 50)], axis=1)
    sampled = sample_non_matches(uv_b, mask_b, non_matches_per_match=10, background_fraction=0.3, rng=rng)
    for kind, per_match, region in (("object", 7, mask_b), ("background", 3, ~mask_b)):
        rows, flat_b = sampled[kind]
        assert rows.dtype == flat_b.dtype == np.int64 and np.all(np.diff(rows) >= 0)
        assert np.bincount(rows, minlength=50).max() <= per_match
        assert len(rows) > 0.9 * 50 * per_match
        assert region.reshape(-1)[flat_b].all()
        v, u = np.divmod(flat_b, 40)
        assert (np.hypot(u - uv_b[rows, 0], v - uv_b[rows, 1]) > NON_MATCH_EXCLUSION_RADIUS_PX).all()
    # an object filling the image leaves no background to sample
    full = sample_non_matches(uv_b, np.ones((30, 40), bool), 10, 0.3, rng)
    assert len(full["background"][0]) == 0 and len(full["object"][0]) > 0


def test_cross_object_pairs_pair_the_two_masks():
    rng = np.random.default_rng(0)
    mask_a, mask_b = np.zeros((6, 8), bool), np.zeros((6, 8), bool)
    mask_a[1:3, 1:3], mask_b[4:, 5:] = True, True
    flat_a, flat_b = sample_cross_object_pairs(mask_a, mask_b, 100, rng)
    assert len(flat_a) == len(flat_b) == 100
    assert mask_a.reshape(-1)[flat_a].all() and mask_b.reshape(-1)[flat_b].all()
    assert len(sample_cross_object_pairs(mask_a, np.zeros_like(mask_b), 100, rng)[0]) == 0


def test_frame_pairs_are_far_enough_apart():
    poses = np.stack([make_transform(np.eye(3), [x, 0, 0]) for x in (0.0, 0.1, 0.5)])
    assert camera_motion_m(poses[0], poses[2]) == pytest.approx(0.5)
    rng = np.random.default_rng(0)
    picks = {pick_frame_pair(poses, 0.3, rng) for _ in range(50)}
    assert picks == {(0, 2), (2, 0), (1, 2), (2, 1)}
    with pytest.raises(ValueError, match=r"no two of the 3 cameras are 1.0 m or more apart \(largest motion 0.500 m\)"):
        pick_frame_pair(poses, 1.0, rng)


# --------------------------------------------------------------------------- loss


def _pixel_descriptors(height: int, width: int) -> torch.Tensor:
    """(2, H, W): each pixel's own (u, v), so distinct pixels are at least 1 apart."""
    v, u = torch.meshgrid(torch.arange(height), torch.arange(width), indexing="ij")
    return torch.stack([u, v]).float()


def _index(values) -> torch.Tensor:
    return torch.tensor(values, dtype=torch.int64)


def test_loss_is_zero_for_a_perfect_descriptor_map():
    rng = np.random.default_rng(0)
    descriptors = _pixel_descriptors(30, 40)
    mask = np.zeros((30, 40), bool)
    mask[5:25, 5:35] = True
    uv = np.stack([rng.integers(5, 35, 100), rng.integers(5, 25, 100)], axis=1)
    flat = torch.from_numpy(flat_index(uv, 40))
    sampled = sample_non_matches(uv, mask, 20, 0.5, rng)
    non_matches = {kind: (flat[torch.from_numpy(rows)], torch.from_numpy(b)) for kind, (rows, b) in sampled.items()}
    terms = pixelwise_contrastive_loss(descriptors, descriptors.clone(), (flat, flat), non_matches, margin=0.5)
    assert float(terms["loss"]) == 0 and float(terms["hard_negative_fraction"]) == 0
    assert float(terms["non_matches"]) > 1500


def test_collapsed_descriptors_are_penalised_by_every_non_match():
    descriptors = torch.zeros(3, 4, 5)
    non_matches = {"object": (_index([0, 1, 2]), _index([3, 4, 5])), "background": (_index([0]), _index([19]))}
    matches = (_index([0, 7]), _index([0, 7]))
    terms = pixelwise_contrastive_loss(descriptors, descriptors, matches, non_matches, margin=0.5)
    assert float(terms["match_loss"]) == 0
    # each hinge is (0.5 - 1e-6)^2: distances are floored at 1e-6 (loss.non_match_hinge)
    assert float(terms["non_match_loss"]) == pytest.approx(0.25, abs=1e-5)
    assert float(terms["loss"]) == pytest.approx(0.25, abs=1e-5)
    assert float(terms["hard_negative_fraction"]) == 1


def test_non_match_loss_is_scaled_by_the_hard_negatives():
    descriptors_a = torch.zeros(1, 1, 4)
    descriptors_b = torch.tensor([0.1, 0.3, 0.6, 1.0]).view(1, 1, 4)
    non_matches = {
        "object": (_index([0, 0]), _index([1, 2])),  # distances 0.3 and 0.6: hinges 0.04 and 0
        "background": (_index([0, 0]), _index([0, 3])),  # 0.1 and 1.0: 0.16 and 0
        "cross_object": (_index([1]), _index([1])),  # 0.3: 0.04
    }
    matches = (_index([0]), _index([0]))  # distance 0.1
    terms = pixelwise_contrastive_loss(descriptors_a, descriptors_b, matches, non_matches, margin=0.5)
    expected = {
        "match_loss": 0.01,
        "object_non_match_loss": 0.04,
        "background_non_match_loss": 0.16,
        "cross_object_non_match_loss": 0.04,
        "non_match_loss": 0.24 / 3,
        "loss": 0.01 + 0.24 / 3,
        "hard_negative_fraction": 3 / 5,
        "hard_negatives": 3,
        "non_matches": 5,
        "matches": 1,
    }
    for name, value in expected.items():
        assert float(terms[name]) == pytest.approx(value, abs=1e-6), name


def test_loss_without_pixels_is_zero_and_keeps_the_graph():
    descriptors = torch.randn(3, 4, 5, requires_grad=True)
    empty = _index([])
    terms = pixelwise_contrastive_loss(descriptors, descriptors, (empty, empty), {}, margin=0.5)
    terms["loss"].backward()
    assert terms["loss"].item() == 0 and torch.equal(descriptors.grad, torch.zeros_like(descriptors))


def test_loss_rejects_flat_descriptors_and_bad_indices():
    flat_shape = r"descriptors_a: expected a \(D, H, W\) descriptor image, got shape \(20, 3\)"
    with pytest.raises(ValueError, match=flat_shape):
        pixelwise_contrastive_loss(torch.zeros(20, 3), torch.zeros(3, 4, 5), (_index([0]), _index([0])), {}, 0.5)
    with pytest.raises(ValueError, match="outside the images"):
        pixelwise_contrastive_loss(torch.zeros(3, 4, 5), torch.zeros(3, 4, 5), (_index([0]), _index([20])), {}, 0.5)


def test_object_coordinate_loss_on_a_hand_computed_case():
    unit_m = 0.5
    target_m = torch.full((1, 2, 3), float("nan"))
    target_m[0, 0] = torch.tensor([0.1, 0.0, 0.02])  # pixel (0, 0) on a shoe, pixel (0, 1) background
    exact = torch.stack([target_m[0, 0], torch.tensor(BACKGROUND_COORDINATES_M)]).T.reshape(3, 1, 2) / unit_m
    assert object_coordinate_loss(exact, target_m, unit_m).item() == pytest.approx(0.0, abs=1e-9)
    off = exact.clone()
    off[0, 0, 0] += 0.01 / unit_m  # 1 cm in x on the shoe: linear part, 0.01 - beta / 2
    off[2, 0, 1] += 0.001 / unit_m  # 1 mm in z on the background: quadratic part, 0.5 * 0.001^2 / beta
    expected = (0.01 - SMOOTH_L1_BETA_M / 2) + BACKGROUND_WEIGHT * 0.5 * 0.001**2 / SMOOTH_L1_BETA_M
    assert object_coordinate_loss(off, target_m, unit_m).item() == pytest.approx(expected, rel=1e-4)
    all_background = torch.full((1, 2, 3), float("nan"))
    assert object_coordinate_loss(exact, all_background, unit_m).item() > 0  # no object pixels: the background term
    with pytest.raises(ValueError, match=r"\(3, H, W\) tensor, got shape \(4, 1, 2\)"):
        object_coordinate_loss(torch.zeros(4, 1, 2), target_m, unit_m)
    with pytest.raises(ValueError, match=r"target_m: expected shape \(1, 2, 3\)"):
        object_coordinate_loss(exact, target_m[..., :2], unit_m)


# --------------------------------------------------------------------------- the network


@pytest.mark.parametrize("decoder", ["dilated", "fpn"])
def test_network_gives_a_descriptor_per_pixel_and_takes_a_local_backbone(decoder, tmp_path):
    resnet = torchvision.models.resnet18(weights=None)
    torch.save(resnet.state_dict(), tmp_path / "resnet18.pt")
    cfg = _descriptors(
        "descriptors.backbone=resnet18",
        f"descriptors.decoder={decoder}",
        f"descriptors.weights={tmp_path / 'resnet18.pt'}",
    )
    model = build_descriptor_net(cfg).eval()
    assert torch.equal(model.body[0].weight, resnet.conv1.weight)  # the local backbone, not a random one
    with torch.no_grad():
        descriptors = model(torch.rand(2, 3, 61, 83))  # not a multiple of any stride
    channels = descriptor_channels(cfg.descriptor_dim, cfg.object_coordinates)
    assert descriptors.shape == (2, channels, 61, 83) and torch.isfinite(descriptors).all()


LITE0_IMAGENET = ("descriptors.backbone=efficientnet_lite0", "descriptors.weights=imagenet")


def test_an_imagenet_lite_network_starts_from_the_checkpoint_and_its_file_rebuilds_it(tmp_path):
    cfg = _descriptors(*LITE0_IMAGENET, "descriptors.trainable_layers=2")
    state = torch.load(imagenet_checkpoint("efficientnet_lite0").path, weights_only=True)
    model = build_descriptor_net(cfg)
    body = model.body.state_dict()
    torch.testing.assert_close(body["blocks.3._expand_conv.weight"], state["_blocks.3._expand_conv.weight"])
    torch.testing.assert_close(body["blocks.3._bn0.running_var"], state["_blocks.3._bn0.running_var"])
    trained = {name for name, p in model.body.named_parameters() if p.requires_grad}
    assert trained and all(not name.startswith("stem") for name in trained)  # only the stride-16 and -32 groups
    assert all(p.requires_grad for p in model.lateral.parameters())
    save_descriptor_net(tmp_path / "model.pt", model, cfg)
    stored = torch.load(tmp_path / "model.pt", weights_only=True)
    assert stored["imagenet_weights"]["sha256"] == VARIANTS["efficientnet_lite0"].sha256
    loaded = load_descriptor_net(tmp_path / "model.pt", expected_cfg=cfg)
    rgb = torch.rand(1, 3, 64, 80)
    with torch.no_grad():
        expected = model.eval()(rgb)
        assert expected.shape == (1, descriptor_channels(cfg.descriptor_dim, cfg.object_coordinates), 64, 80)
        torch.testing.assert_close(loaded(rgb), expected)
    scratch = build_descriptor_net(dataclasses.replace(cfg, weights=None))
    assert not torch.allclose(scratch.body.state_dict()["stem.0.weight"], state["_conv_stem.weight"])


def test_imagenet_descriptor_settings_that_cannot_be_built_are_named():
    with pytest.raises(ValueError, match="descriptors.weights = imagenet.*resnet18"):
        build_descriptor_net(_descriptors("descriptors.backbone=resnet18", "descriptors.weights=imagenet"))
    with pytest.raises(ValueError, match="decoder: efficientnet_lite0 has no dilated form"):
        build_descriptor_net(_descriptors(*LITE0_IMAGENET, "descriptors.decoder=dilated"))
    with pytest.raises(ValueError, match="descriptors.weights: efficientnet_lite0 starts from imagenet or null"):
        build_descriptor_net(
            _descriptors("descriptors.backbone=efficientnet_lite0", "descriptors.weights=/some/resnet.pt")
        )


def test_a_model_file_from_before_object_coordinates_is_a_network_without_them(tmp_path):
    cfg = _descriptors(*WITHOUT_COORDINATES)
    save_descriptor_net(tmp_path / "model.pt", build_descriptor_net(cfg), cfg)
    stored = torch.load(tmp_path / "model.pt", weights_only=True)
    for key in ("object_coordinates", "trainable_layers", "coordinate_unit_m"):
        del stored["config"][key]
    torch.save(stored, tmp_path / "old.pt")
    old = load_descriptor_net(tmp_path / "old.pt", expected_cfg=cfg)
    assert old.head.out_channels == cfg.descriptor_dim and not old.object_coordinates and old.coordinate_unit_m == 1.0
    with pytest.raises(DataFileError, match=r"object_coordinates \(file False, config True\)"):
        load_descriptor_net(tmp_path / "old.pt", expected_cfg=_descriptors())


def test_a_model_of_the_other_decoder_is_refused(tmp_path):
    dilated = _descriptors("descriptors.backbone=resnet18", "descriptors.weights=null", "descriptors.decoder=dilated")
    save_descriptor_net(tmp_path / "model.pt", build_descriptor_net(dilated), dilated)
    with pytest.raises(DataFileError, match=r"decoder \(file 'dilated', config 'fpn'\)"):
        load_descriptor_net(
            tmp_path / "model.pt", expected_cfg=_descriptors("descriptors.backbone=resnet18", "descriptors.decoder=fpn")
        )


@pytest.fixture(scope="module")
def coordinate_net():
    """(settings, network) of a small untrained network with the coordinate channels."""
    cfg = _descriptors("descriptors.backbone=resnet18", "descriptors.weights=null")
    return cfg, build_descriptor_net(cfg)


def _without_gate(registration):
    """``registration`` with observation.foreground_distance_m 0."""
    return dataclasses.replace(
        registration, observation=dataclasses.replace(registration.observation, foreground_distance_m=0.0)
    )


def test_foreground_is_where_the_coordinates_leave_the_background_target(coordinate_net):
    cfg, model = coordinate_net
    unit = cfg.coordinate_unit_m
    image = np.zeros((4, 6, descriptor_channels(cfg.descriptor_dim, True)), np.float32)
    image[..., -3:] = np.asarray(BACKGROUND_COORDINATES_M) / unit  # every pixel on the background target
    image[1, :, -3:] = (0.1, 0.0, 0.4) / np.float32(unit)  # 0.224 m from it
    image[2, :, -3:] = 0.0  # the class origin: 0.6 m from it
    image[3, :3] = np.nan  # outside a crop network's box
    foreground = foreground_pixels(model, image, 0.25)
    assert foreground.shape == (4, 6) and foreground.dtype == bool
    assert foreground[2].all() and not foreground[[0, 1, 3]].any()
    assert foreground_pixels(model, image, 0.2)[1].all()
    with pytest.raises(ValueError, match=r"expected an \(H, W, 6\) image of this network, got shape \(4, 6, 3\)"):
        foreground_pixels(model, image[..., :3], 0.25)
    without = build_descriptor_net(dataclasses.replace(cfg, object_coordinates=False))
    with pytest.raises(ValueError, match="foreground_distance_m to 0"):
        foreground_pixels(without, image[..., :3], 0.25)


def test_the_observed_pixels_are_the_masks_foreground_where_the_settings_ask(coordinate_net):
    cfg, model = coordinate_net
    registration = compose(["profile=ci"]).registration.don  # foreground_distance_m 0.25
    image = np.zeros((3, 5, descriptor_channels(cfg.descriptor_dim, True)), np.float32)
    image[:, :2, -3:] = np.asarray(BACKGROUND_COORDINATES_M) / cfg.coordinate_unit_m
    mask = np.zeros((3, 5), bool)
    mask[1:, 1:4] = True
    observed = observed_pixels(mask, image, model, registration)
    assert observed.dtype == bool and (np.argwhere(observed) == [[1, 2], [1, 3], [2, 2], [2, 3]]).all()
    assert (observed_pixels(mask, image, None, _without_gate(registration)) == mask).all()
    with pytest.raises(ValueError, match="foreground_distance_m = 0.25 needs the descriptor network"):
        observed_pixels(mask, image, None, registration)
    with pytest.raises(ValueError, match=r"mask: expected shape \(3, 5\) to match descriptor_image, got \(3, 4\)"):
        observed_pixels(mask[:, :4], image, model, registration)


def test_table3_describes_the_shoe_from_its_visible_box_and_the_rest_of_the_region_from_the_regions(coordinate_net):
    """As the pipeline describes a detection from the crop of its mask's box."""
    _, model = coordinate_net
    rgb = np.random.default_rng(0).integers(0, 256, (60, 80, 3), dtype=np.uint8)
    scene = SimpleNamespace(scene_dir=Path("scene"), rgb=lambda im_id: rgb)
    region, shoe_box = box_pixels(60, 80, (5, 5, 75, 55)), box_pixels(60, 80, (30, 20, 50, 40))
    described = network_descriptor_images(model)(scene, 0, region, shoe_box)
    from_shoe, from_region = compute_descriptors(model, rgb, shoe_box), compute_descriptors(model, rgb, region)
    in_shoe_crop = ~np.isnan(from_shoe[..., 0])
    rest = region & ~in_shoe_crop
    assert rest.any() and not np.allclose(from_shoe[in_shoe_crop], from_region[in_shoe_crop])
    np.testing.assert_array_equal(described[in_shoe_crop], from_shoe[in_shoe_crop])
    np.testing.assert_array_equal(described[rest], from_region[rest])
    assert np.isnan(described[~region & ~in_shoe_crop]).all()


def test_the_observer_leaves_the_networks_background_out(coordinate_net):
    cfg, model = coordinate_net
    registration = compose(["profile=ci"]).registration.don
    camera = PinholeCamera(40, 30, 50.0, 50.0, 19.5, 14.5)
    depth_m = np.full((30, 40), 0.5, np.float32)
    image = np.zeros((30, 40, descriptor_channels(cfg.descriptor_dim, True)), np.float32)
    image[:, :20, -3:] = np.asarray(BACKGROUND_COORDINATES_M) / cfg.coordinate_unit_m  # the left half: background
    rgb, mask = np.zeros((30, 40, 3), np.uint8), np.ones((30, 40), bool)
    gated = observer(camera, depth_m, rgb, image, model, registration)(mask)
    assert gated.status == "ok" and (gated.points_camera_m[:, 0] > 0).all()  # only the right half's points
    whole = observer(camera, depth_m, rgb, image, model, _without_gate(registration))(mask)
    assert (whole.points_camera_m[:, 0] < 0).any() and len(whole.points_camera_m) > len(gated.points_camera_m)


# --------------------------------------------------------------------------- training pairs


def test_pairs_of_every_kind_index_their_images(ci_scenes, ci_clutter):
    whole = ("descriptors.crop_size=0", "descriptors.colour_jitter_prob=0", "descriptors.background_replace_prob=0")
    cfg = _descriptors(*whole, "descriptors.rotate_180_prob=0", "descriptors.pair_mix.clutter=1")
    rotated_cfg = _descriptors(*whole, "descriptors.rotate_180_prob=1", "descriptors.pair_mix.clutter=1")
    scenes = TrainingScenes(split_scenes(ci_scenes, cfg.val_scenes)[0], clutter_dirs=sorted(ci_clutter.iterdir()))
    pixels = scenes.width * scenes.height
    seen = set()
    for iteration in range(16):
        pair, rotated = sample_pair(scenes, cfg, iteration, 0), sample_pair(scenes, rotated_cfg, iteration, 0)
        seen.add(pair.kind)
        assert pair.rgb_a.shape == pair.rgb_b.shape == (scenes.height, scenes.width, 3)
        assert (len(pair.matches[0]) > 0) == (pair.kind in ("within_scene", "synthetic_multi_object"))
        kinds = {"different_object": {"cross_object"}, "within_scene": {"object", "background"}, "clutter": set()}
        assert set(pair.non_matches) == kinds.get(pair.kind, {"object", "background", "cross_object"})
        for index_a, index_b in [pair.matches, *pair.non_matches.values()]:
            assert index_a.dtype == index_b.dtype == np.int64 and len(index_a) == len(index_b)
            assert ((0 <= index_a) & (index_a < pixels) & (0 <= index_b) & (index_b < pixels)).all()
        # rotating both images by 180 degrees moves every index i to H*W - 1 - i
        np.testing.assert_array_equal(rotated.rgb_a, pair.rgb_a[::-1, ::-1])
        np.testing.assert_array_equal(rotated.rgb_b, pair.rgb_b[::-1, ::-1])
        for (index_a, index_b), (rotated_a, rotated_b) in zip(
            [pair.matches, *pair.non_matches.values()], [rotated.matches, *rotated.non_matches.values()]
        ):
            np.testing.assert_array_equal(rotated_a, pixels - 1 - index_a)
            np.testing.assert_array_equal(rotated_b, pixels - 1 - index_b)
    assert seen == set(PAIR_KINDS)


def test_object_coordinates_follow_their_pixels_through_every_augmentation(ci_scenes):
    # crops, 180-degree turns, pasted shoes and replaced backgrounds all on: a match must still pair
    # two images' coordinates of one surface point, and a cross-object pair two object pixels
    cfg = _descriptors("descriptors.rotate_180_prob=0.5", "descriptors.background_replace_prob=0.5")
    scenes = TrainingScenes(split_scenes(ci_scenes, cfg.val_scenes)[0], object_coordinates=True)
    seen, match_differences, cross_coords = set(), [], []
    for iteration in range(12):
        pair = sample_pair(scenes, cfg, iteration, 0)
        seen.add(pair.kind)
        assert pair.coords_a.shape == pair.coords_b.shape == (cfg.crop_size, cfg.crop_size, 3)
        coords_a, coords_b = pair.coords_a.reshape(-1, 3), pair.coords_b.reshape(-1, 3)
        match_differences.append(coords_a[pair.matches[0]] - coords_b[pair.matches[1]])
        if "cross_object" in pair.non_matches:
            cross_a, cross_b = pair.non_matches["cross_object"]
            cross_coords += [coords_a[cross_a], coords_b[cross_b]]
    assert seen == set(PAIR_KINDS) - {"clutter"}  # the ci profile's mix: clutter pairs have tests of their own
    # A shrunk crop's pixel takes one of the image pixels it covers, and a pixel index the nearest crop
    # pixel: on a silhouette the two may differ, a neighbour on the background or on the far side of the
    # shoe (measured: 5 % of matches; the median match 3-7 mm apart, as without crops).
    differences = np.concatenate(match_differences)
    on_object = np.isfinite(differences).all(axis=1)
    errors_m = np.linalg.norm(differences[on_object], axis=1)
    assert len(differences) > 200 and on_object.mean() > 0.9
    assert np.median(errors_m) < MATCH_TOLERANCE_M and np.mean(errors_m < 2 * MATCH_TOLERANCE_M) > 0.9
    assert np.isfinite(np.concatenate(cross_coords)).all(axis=1).mean() > 0.95


def test_clutter_pairs_crop_an_occluded_shoe_in_its_own_surroundings(ci_scenes, ci_clutter):
    # a crop around one shoe's visible mask with what lies around it left in: its other shoes keep their
    # own coordinates, and a replaced background would leave nothing of the scene to learn from
    cfg = _descriptors(*CLUTTER_ALONE)
    scenes = TrainingScenes(split_scenes(ci_scenes, cfg.val_scenes)[0], True, sorted(ci_clutter.iterdir()))
    assert scenes.clutter_shoes and scenes.clutter_obj_ids == [1, 2]
    for s, im_id, g in scenes.clutter_shoes:
        assert scenes.clutter_scenes[s].images[im_id].gt_info[g]["visib_fract"] >= CLUTTER_MIN_VISIBLE_FRACTION
    replacing = dataclasses.replace(cfg, background_replace_prob=1.0)
    shoe_shares = []
    for iteration in range(6):
        pair = sample_pair(scenes, cfg, iteration, 0)
        assert pair.kind == "clutter" and len(pair.matches[0]) == 0 and pair.non_matches == {}
        np.testing.assert_array_equal(sample_pair(scenes, replacing, iteration, 0).rgb_a, pair.rgb_a)
        for coords in (pair.coords_a, pair.coords_b):
            assert coords.shape == (cfg.crop_size, cfg.crop_size, 3)
            shoe_shares.append(np.isfinite(coords).all(axis=2).mean())
    # the crop box is the visible mask's, grown by 30 % and jittered: shoe pixels fill a good part of it
    assert min(shoe_shares) > 0.05 and np.median(shoe_shares) > 0.2


def test_clutter_pairs_refuse_held_out_shoes_and_a_missing_folder(ci_scenes, ci_clutter, tmp_path):
    cfg = _descriptors("descriptors.pair_mix.clutter=1")
    scenes = TrainingScenes(split_scenes(ci_scenes, cfg.val_scenes)[0], True, sorted(ci_clutter.iterdir()))
    with pytest.raises(ConfigError, match=r"descriptors.pair_mix.clutter = 1.0: .*held-out shoes \['000002'\]"):
        check_pairs_possible(scenes, cfg, ["000002"])
    with pytest.raises(ConfigError, match=r"descriptors.pair_mix.clutter = 1.0: expected 0 without clutter scenes"):
        train_descriptors(cfg, ci_scenes, tmp_path)
    with pytest.raises(ConfigError, match=r"pair_mix.clutter = 1.0: expected 0 while object_coordinates is false"):
        _descriptors("descriptors.pair_mix.clutter=1", *WITHOUT_COORDINATES)
    with pytest.raises(ConfigError, match=r"descriptors.pair_mix.clutter = 1.0: expected 0 while render_clutter_train"):
        _descriptors("descriptors.pair_mix.clutter=1", "render_clutter_train.num_scenes=0")


def test_clutter_pairs_train_the_coordinate_channels_alone(ci_scenes, ci_clutter, tmp_path):
    cfg = _descriptors("descriptors.iterations=2", *CLUTTER_ALONE)
    run = RecordingRun()
    metrics = train_descriptors(cfg, ci_scenes, tmp_path, run=run, clutter_scenes_dir=ci_clutter)
    for _, values in run.metrics:
        assert values["coordinate_loss"] > 0 and values["match_loss"] == values["non_match_loss"] == 0
        assert values["loss"] == pytest.approx(cfg.coordinate_loss_weight * values["coordinate_loss"], rel=1e-6)
    assert metrics["matches_per_pair"] == 0 and (tmp_path / "model.pt").is_file()


def test_scenes_without_object_coordinates_name_the_setting(small_scenes, tmp_path):
    don_scenes = tmp_path / "don_scenes"
    shutil.copytree(small_scenes, don_scenes, ignore=shutil.ignore_patterns(GROUND_TRUTH_DIR.name))
    scenes = TrainingScenes(sorted(don_scenes.iterdir()), object_coordinates=True)
    with pytest.raises(DataFileError, match="descriptors.object_coordinates = true") as error:
        scenes.frame(0, 0)
    assert error.value.path.name == "000000_object_coords.png"


def test_background_replacement_keeps_the_object():
    rng = np.random.default_rng(0)
    rgb = np.full((30, 40, 3), 77, np.uint8)
    mask = np.zeros((30, 40), bool)
    mask[10:20, 10:30] = True
    changed = [(replace_background(rgb, mask, rng) != rgb).any(axis=2) for _ in range(10)]
    assert all(not c[mask].any() for c in changed)
    assert np.mean([c[~mask].mean() for c in changed]) > 0.9


def test_pasted_object_is_shifted_whole_into_the_image():
    rng = np.random.default_rng(0)
    top = np.random.default_rng(1).integers(0, 255, (30, 40, 3), dtype=np.uint8)
    mask = np.zeros((30, 40), bool)
    mask[20:28, 2:12] = True
    for _ in range(20):
        offset = random_offset(mask, rng)
        composite, pasted = paste_object(np.zeros_like(top), top, mask, offset)
        assert pasted.sum() == mask.sum()
        v, u = np.nonzero(mask)
        np.testing.assert_array_equal(composite[v + offset[1], u + offset[0]], top[v, u])
        assert not composite[~pasted].any()


# --------------------------------------------------------------------------- training


def test_training_lowers_the_loss_and_logs_every_step(small_scenes, tmp_path):
    # one training scene of two views, within-scene pairs only, no augmentation: every step sees the
    # same view pair (either way round). From scratch Adam's first steps at DON's 1e-4 overshoot
    # (the match loss jumps 40x before it settles), so this uses 1e-5.
    cfg = _descriptors(
        "descriptors.val_scenes=2",
        "descriptors.iterations=12",
        "descriptors.base_lr=1e-5",
        "descriptors.pair_mix.different_object=0",
        "descriptors.pair_mix.synthetic_multi_object=0",
        "descriptors.background_replace_prob=0",
        "descriptors.rotate_180_prob=0",
        "descriptors.colour_jitter_prob=0",
        "descriptors.crop_size=0",  # whole images: a jittered crop would differ at every step
        *WITHOUT_COORDINATES,
    )
    # the DON layout alone trains: the renderer's ground truth is left behind
    don_scenes = tmp_path / "don_scenes"
    shutil.copytree(small_scenes, don_scenes, ignore=shutil.ignore_patterns(GROUND_TRUTH_DIR.name))
    run = RecordingRun()
    metrics = train_descriptors(cfg, don_scenes, tmp_path / "out", run=run)
    assert [step for step, _ in run.metrics] == list(range(1, 13))
    losses = np.array([values["loss"] for _, values in run.metrics])
    assert np.mean(losses[-4:]) < 0.5 * np.mean(losses[:4]), losses
    assert {
        "loss",
        "match_loss",
        "non_match_loss",
        "object_non_match_loss",
        "background_non_match_loss",
        "hard_negative_fraction",
        "lr",
    } <= set(run.metrics[0][1])
    assert metrics["loss"] == pytest.approx(np.mean(losses))
    assert metrics["iterations"] == 12 and metrics["pairs_per_second"] > 0 and metrics["matches_per_pair"] > 20
    assert "coordinate_loss" not in run.metrics[0][1]


def test_object_coordinate_channels_train_beside_the_descriptors(small_scenes, tmp_path):
    cfg = _descriptors("descriptors.iterations=2")
    assert cfg.object_coordinates  # the default
    run = RecordingRun()
    metrics = train_descriptors(cfg, small_scenes, tmp_path, run=run)
    for _, values in run.metrics:
        assert np.isfinite(values["coordinate_loss"]) and values["coordinate_loss"] > 0
        contrastive = values["match_loss"] + values["non_match_loss"]
        assert values["loss"] == pytest.approx(
            contrastive + cfg.coordinate_loss_weight * values["coordinate_loss"], rel=1e-5
        )
    model = load_descriptor_net(tmp_path / "model.pt", expected_cfg=cfg)
    with torch.no_grad():
        out = model(torch.rand(1, 3, cfg.crop_size, cfg.crop_size))
    assert out.shape[1] == cfg.descriptor_dim + 3 and metrics["coordinate_loss"] > 0
    with pytest.raises(DataFileError, match=r"object_coordinates \(file True, config False\)"):
        load_descriptor_net(tmp_path / "model.pt", expected_cfg=_descriptors(*WITHOUT_COORDINATES))


@pytest.fixture(scope="module")
def straight_run(small_scenes, tmp_path_factory):
    """Four iterations of every pair kind, with augmentation, uninterrupted: (config, out_dir)."""
    cfg = _descriptors("descriptors.iterations=4", "descriptors.checkpoint_every=2", "descriptors.lr_decay_every=2")
    out_dir = tmp_path_factory.mktemp("straight")
    train_descriptors(cfg, small_scenes, out_dir)
    return cfg, out_dir


def test_resumed_run_ends_where_an_uninterrupted_one_does(straight_run, small_scenes, tmp_path):
    cfg, straight_dir = straight_run
    with pytest.raises(KeyboardInterrupt):  # stops after step 3, the checkpoint is at 2
        train_descriptors(cfg, small_scenes, tmp_path, run=RecordingRun(stop_after=3))
    assert torch.load(tmp_path / "checkpoint.pt", weights_only=True)["iteration"] == 2
    resumed_run = RecordingRun()
    # the settings a resume may change, changed: a worker process draws the pairs now
    free = dataclasses.replace(cfg, checkpoint_every=3, num_workers=1)
    metrics = train_descriptors(free, small_scenes, tmp_path, run=resumed_run)
    assert [step for step, _ in resumed_run.metrics] == [3, 4] and metrics["iterations"] == 4
    assert resumed_run.metrics[-1][1]["lr"] == pytest.approx(cfg.base_lr * cfg.lr_decay)

    straight = torch.load(straight_dir / "checkpoint.pt", weights_only=True)
    resumed = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert straight["iteration"] == resumed["iteration"] == 4
    for name, value in straight["model"].items():
        assert torch.equal(resumed["model"][name], value), name
    model = load_descriptor_net(tmp_path / "model.pt", expected_cfg=cfg)
    for name, value in model.state_dict().items():
        assert torch.equal(value, straight["model"][name]), name


def test_resume_refuses_a_checkpoint_of_other_settings(straight_run, small_scenes, tmp_path):
    cfg, out_dir = straight_run
    (tmp_path / "checkpoint.pt").write_bytes((out_dir / "checkpoint.pt").read_bytes())
    other = _descriptors(
        "descriptors.iterations=4",
        "descriptors.checkpoint_every=2",
        "descriptors.lr_decay_every=2",
        "descriptors.base_lr=0.001",
        "descriptors.pair_mix.within_scene=2",
    )
    with pytest.raises(DataFileError, match="base_lr") as error:
        train_descriptors(other, small_scenes, tmp_path)
    assert "pair_mix.within_scene (file 1.0, config 2.0)" in str(error.value)
    assert "checkpoint_every" not in str(error.value) and error.value.path == tmp_path / "checkpoint.pt"


def test_non_finite_loss_names_the_iteration(small_scenes, tmp_path):
    resnet = torchvision.models.resnet18(weights=None)
    with torch.no_grad():
        resnet.conv1.weight.fill_(float("nan"))
    torch.save(resnet.state_dict(), tmp_path / "nan_resnet18.pt")
    cfg = _descriptors(
        "descriptors.backbone=resnet18",
        "descriptors.iterations=2",
        f"descriptors.weights={tmp_path / 'nan_resnet18.pt'}",
    )
    with pytest.raises(FloatingPointError, match="iteration 0: non-finite loss"):
        train_descriptors(cfg, small_scenes, tmp_path / "out")


def test_impossible_pairs_name_the_setting(ci_scenes, small_scenes, tmp_path):
    with pytest.raises(ConfigError, match=r"min_camera_motion_m = 5.0: .*scene_0000_obj_000001.*largest motion"):
        train_descriptors(_descriptors("descriptors.min_camera_motion_m=5.0"), ci_scenes, tmp_path)
    # two held out of three: the one training shoe has no other to pair with
    with pytest.raises(ConfigError, match=r"descriptors.pair_mix.different_object = 1.0: expected 0"):
        train_descriptors(_descriptors("descriptors.val_scenes=2"), small_scenes, tmp_path)
    with pytest.raises(ConfigError, match=r"descriptors.val_scenes = 3"):
        train_descriptors(_descriptors("descriptors.val_scenes=3"), small_scenes, tmp_path)
    assert not (tmp_path / "checkpoint.pt").exists()
