"""The ``eval_descriptors`` stage: best-match errors of the descriptor network against ground truth.

Conventions, stated once:

- A ground-truth match is a pixel ``uv_a`` of image A and the pixel ``uv_b`` of image B that shows
  the same surface point. Within a scene (two views of one shoe) it comes from the noise-free
  rendered depth, the exact masks and the two camera poses (:func:`find_matches`, occluded points
  rejected), as DON's evaluation does with its reconstructions. Across instances (views of two
  different shoes) ``uv_b`` is the pixel of B whose object-frame coordinate (written by the
  renderer; all shoes share the object frame) is nearest to that of ``uv_a``, kept when nearer than
  ``max_cross_instance_distance_m``. DON could only hand-label these.
- The best match of ``uv_a`` is the pixel of B, over the whole image, whose descriptor is nearest
  (L2) to A's descriptor at ``uv_a``. A crop network (``crop_size`` > 0) describes each view in
  the crop box of its exact mask, so there the search, and the false-positive fraction, cover
  B's box, the region estimate_poses matches in. Per match we report, as DON does:
  pixel error ``|best - uv_b|`` (pixels); 3-D error, the distance between the camera-frame points of
  ``best`` and ``uv_b`` back-projected with B's rendered depth (cm; undefined and excluded where
  B has no depth at ``best``); and the fraction of B's pixels whose descriptor is closer to A's
  than the true match's ("fraction false positives").
- Only held-out scenes (the last ``descriptors.val_scenes``) are used as image A; image B across
  instances may be any scene with another shoe.

Writes ``eval.json`` (counts, medians and 90th percentiles), ``eval_cdf.png`` (the cumulative
distributions, DON's plots) and ``descriptor_images.png`` (descriptor images as RGB, the report's
Figure 4). With ``baseline_model``, that network is scored on the very same pairs and matches (the
draws do not depend on the descriptors), its summary under ``baseline`` in ``eval.json`` and its
CDFs dashed beside.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402
from scipy.spatial import cKDTree  # noqa: E402
from tqdm import tqdm  # noqa: E402

from shoepose.config import DescriptorsConfig, EvalDescriptorsConfig  # noqa: E402
from shoepose.descriptors.correspondences import find_matches, pick_frame_pair  # noqa: E402
from shoepose.descriptors.network import compute_descriptors, load_descriptor_net  # noqa: E402
from shoepose.descriptors.scenes import object_id_of, split_scenes  # noqa: E402
from shoepose.errors import ConfigError  # noqa: E402
from shoepose.geometry.camera import backproject  # noqa: E402
from shoepose.io.don import GROUND_TRUTH_DIR, DonScene, object_coords_name, read_don_scene  # noqa: E402
from shoepose.io.images import read_mask, read_object_coords, write_json  # noqa: E402
from shoepose.visualization import descriptors_to_colour, save_figure  # noqa: E402

log = logging.getLogger(__name__)

KINDS = ("within_scene", "across_instances")


@dataclass
class MatchErrors:
    """Per-match errors of one kind: ``pixel`` (N,) px, ``cm_3d`` (N,) cm (NaN where undefined),
    ``fraction_closer`` (N,) in [0, 1]."""

    pixel: np.ndarray
    cm_3d: np.ndarray
    fraction_closer: np.ndarray


class _Views:
    """Descriptor images, rendered depth, exact masks and object coordinates of scene frames, cached."""

    def __init__(self, model) -> None:
        self.model = model
        self._scenes: dict[Path, DonScene] = {}
        self._descriptors: dict[tuple[Path, int], np.ndarray] = {}

    def scene(self, scene_dir: Path) -> DonScene:
        if scene_dir not in self._scenes:
            self._scenes[scene_dir] = read_don_scene(scene_dir)
        return self._scenes[scene_dir]

    def descriptors(self, scene_dir: Path, index: int) -> np.ndarray:
        key = (scene_dir, index)
        if key not in self._descriptors:
            self._descriptors[key] = compute_descriptors(
                self.model, self.scene(scene_dir).rgb(index), self.exact_mask(scene_dir, index)
            )
        return self._descriptors[key]

    def exact_mask(self, scene_dir: Path, index: int) -> np.ndarray:
        return read_mask(scene_dir / GROUND_TRUTH_DIR / f"{index:06d}_exact_mask.png")

    def object_coords_m(self, scene_dir: Path, index: int) -> np.ndarray:
        return read_object_coords(scene_dir / GROUND_TRUTH_DIR / object_coords_name(index))


def best_match_errors(
    descriptors_a: np.ndarray,
    descriptors_b: np.ndarray,
    uv_a: np.ndarray,
    uv_b: np.ndarray,
    camera_b,
    depth_b_m: np.ndarray,
) -> MatchErrors:
    """The errors of the best matches in B of the descriptors of A at ``uv_a`` (M, 2) int.

    ``descriptors_a``, ``descriptors_b``: (H, W, D) descriptor images; ``uv_b`` (M, 2) int the true
    matches; ``depth_b_m`` (H, W) B's depth for the 3-D error.
    """
    height, width, dim = descriptors_b.shape
    if descriptors_a.shape[-1] != dim or uv_a.shape != uv_b.shape or uv_a.ndim != 2 or uv_a.shape[1] != 2:
        raise ValueError(
            f"expected (H, W, D) descriptor images and two (M, 2) pixel arrays, got {descriptors_a.shape}, "
            f"{descriptors_b.shape}, {uv_a.shape}, {uv_b.shape}"
        )
    flat_b = torch.from_numpy(descriptors_b.reshape(-1, dim))
    queries = torch.from_numpy(np.ascontiguousarray(descriptors_a[uv_a[:, 1], uv_a[:, 0]]))
    distances = torch.cdist(queries, flat_b).nan_to_num_(
        nan=torch.inf
    )  # (M, H * W); B's undescribed pixels never match
    best = distances.argmin(dim=1).numpy()
    best_uv = np.stack([best % width, best // width], axis=1)
    true_distance = distances[torch.arange(len(uv_b)), torch.from_numpy(uv_b[:, 1] * width + uv_b[:, 0])]
    described = torch.isfinite(flat_b).all(dim=1)
    fraction_closer = (distances[:, described] < true_distance[:, None]).float().mean(dim=1).numpy()

    depth_best = depth_b_m[best_uv[:, 1], best_uv[:, 0]].astype(np.float64)
    depth_true = depth_b_m[uv_b[:, 1], uv_b[:, 0]].astype(np.float64)
    defined = (depth_best > 0) & np.isfinite(depth_best) & (depth_true > 0)
    cm_3d = np.full(len(uv_a), np.nan)
    if defined.any():
        p_best = backproject(camera_b, best_uv[defined], depth_best[defined])
        p_true = backproject(camera_b, uv_b[defined], depth_true[defined])
        cm_3d[defined] = 100 * np.linalg.norm(p_best - p_true, axis=1)
    pixel = np.linalg.norm((best_uv - uv_b).astype(np.float64), axis=1)
    return MatchErrors(pixel, cm_3d, fraction_closer)


def cross_instance_matches(
    coords_a_m: np.ndarray,
    mask_a: np.ndarray,
    coords_b_m: np.ndarray,
    mask_b: np.ndarray,
    num_samples: int,
    max_distance_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Ground-truth matches between views of two different shoes: (uv_a, uv_b), each (N, 2) int.

    ``num_samples`` pixels drawn from A's mask where A has an object coordinate; each matched to the
    pixel of B's mask with the nearest object coordinate, kept when that is within
    ``max_distance_m``. ``coords_*_m``: (H, W, 3) object-frame metres, NaN off the object.
    """
    valid_a = mask_a & np.isfinite(coords_a_m).all(axis=-1)
    valid_b = mask_b & np.isfinite(coords_b_m).all(axis=-1)
    if not valid_a.any() or not valid_b.any():
        return np.zeros((0, 2), np.int64), np.zeros((0, 2), np.int64)
    va, ua = np.nonzero(valid_a)
    pick = rng.choice(len(ua), size=min(num_samples, len(ua)), replace=False)
    uv_a = np.stack([ua[pick], va[pick]], axis=1)
    vb, ub = np.nonzero(valid_b)
    distance, nearest = cKDTree(coords_b_m[vb, ub]).query(coords_a_m[uv_a[:, 1], uv_a[:, 0]])
    keep = distance <= max_distance_m
    return uv_a[keep], np.stack([ub[nearest[keep]], vb[nearest[keep]]], axis=1)


def _far_pair(scene: DonScene, min_motion_m: float, rng: np.random.Generator) -> tuple[int, int]:
    """Two frame indices of ``scene`` whose cameras are at least ``min_motion_m`` apart."""
    indices = sorted(scene.frames)
    try:
        i, j = pick_frame_pair(np.stack([scene.frames[k].T_world_camera for k in indices]), min_motion_m, rng)
    except ValueError as error:
        raise ConfigError(f"descriptors.min_camera_motion_m = {min_motion_m}: {scene.scene_dir}: {error}") from None
    return indices[i], indices[j]


def _within_scene(
    views: _Views, val: list[Path], cfg: EvalDescriptorsConfig, descriptors: DescriptorsConfig, rng
) -> MatchErrors:
    errors = []
    for p in tqdm(range(cfg.pairs), desc="eval_descriptors within scene", unit="pair"):
        scene_dir = val[p % len(val)]
        scene = views.scene(scene_dir)
        a, b = _far_pair(scene, descriptors.min_camera_motion_m, rng)
        depth_a, depth_b = scene.depth_m(a), scene.depth_m(b)
        uv_a, uv_b = find_matches(
            scene.camera,
            depth_a,
            scene.frames[a].T_world_camera,
            views.exact_mask(scene_dir, a),
            scene.camera,
            depth_b,
            scene.frames[b].T_world_camera,
            cfg.matches_per_pair,
            descriptors.occlusion_margin_m,
            rng,
        )
        if len(uv_a):
            errors.append(
                best_match_errors(
                    views.descriptors(scene_dir, a), views.descriptors(scene_dir, b), uv_a, uv_b, scene.camera, depth_b
                )
            )
    return _concatenate(errors)


def _across_instances(
    views: _Views, scenes: list[Path], val: list[Path], cfg: EvalDescriptorsConfig, rng
) -> MatchErrors:
    errors = []
    for p in tqdm(range(cfg.pairs), desc="eval_descriptors across instances", unit="pair"):
        scene_a = val[p % len(val)]
        others = [s for s in scenes if object_id_of(s) != object_id_of(scene_a)]
        if not others:
            raise ConfigError(
                f"eval_descriptors: no scene shows another object than {scene_a.name}; render more objects"
            )
        scene_b = others[rng.integers(len(others))]
        a = int(rng.choice(sorted(views.scene(scene_a).frames)))
        b = int(rng.choice(sorted(views.scene(scene_b).frames)))
        uv_a, uv_b = cross_instance_matches(
            views.object_coords_m(scene_a, a),
            views.exact_mask(scene_a, a),
            views.object_coords_m(scene_b, b),
            views.exact_mask(scene_b, b),
            cfg.matches_per_pair,
            cfg.max_cross_instance_distance_m,
            rng,
        )
        if len(uv_a):
            target = views.scene(scene_b)
            errors.append(
                best_match_errors(
                    views.descriptors(scene_a, a),
                    views.descriptors(scene_b, b),
                    uv_a,
                    uv_b,
                    target.camera,
                    target.depth_m(b),
                )
            )
    return _concatenate(errors)


def _concatenate(errors: list[MatchErrors]) -> MatchErrors:
    if not errors:
        return MatchErrors(np.zeros(0), np.zeros(0), np.zeros(0))
    return MatchErrors(
        *(np.concatenate([getattr(e, name) for e in errors]) for name in ("pixel", "cm_3d", "fraction_closer"))
    )


def summarise(errors: MatchErrors) -> dict[str, float]:
    """Counts, medians and 90th percentiles of one kind's errors (NaN where there are no matches)."""
    defined = errors.cm_3d[np.isfinite(errors.cm_3d)]

    def stat(values: np.ndarray, q: float) -> float:
        return float(np.percentile(values, q)) if len(values) else float("nan")

    return {
        "matches": float(len(errors.pixel)),
        "pixel_error_median": stat(errors.pixel, 50),
        "pixel_error_p90": stat(errors.pixel, 90),
        "error_3d_cm_median": stat(defined, 50),
        "error_3d_cm_p90": stat(defined, 90),
        "fraction_false_positives_median": stat(errors.fraction_closer, 50),
        "fraction_false_positives_mean": float(np.mean(errors.fraction_closer)) if len(errors.pixel) else float("nan"),
        "fraction_3d_undefined": float(1 - len(defined) / len(errors.pixel)) if len(errors.pixel) else float("nan"),
    }


def cdf_figure(errors: dict[str, MatchErrors], path: Path, baseline: dict[str, MatchErrors] | None = None) -> None:
    """DON's plots: the cumulative distribution of each error, one line per kind of pair; the
    ``baseline`` network's errors, when given, dashed in the same colour."""
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.6))
    panels = (
        ("pixel", "pixel error (px)"),
        ("cm_3d", "3-D error (cm)"),
        ("fraction_closer", "fraction false positives"),
    )
    curves = [(kind, kind_errors, "-", "") for kind, kind_errors in errors.items()]
    curves += [(kind, kind_errors, "--", "baseline ") for kind, kind_errors in (baseline or {}).items()]
    for ax, (name, label) in zip(axes, panels):
        for kind, kind_errors, style, prefix in curves:
            values = np.sort(getattr(kind_errors, name)[np.isfinite(getattr(kind_errors, name))])
            if len(values):
                ax.plot(
                    values,
                    np.arange(1, len(values) + 1) / len(values),
                    style,
                    color=f"C{KINDS.index(kind)}",
                    label=f"{prefix}{kind} ({len(values)})",
                )
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of matches")
        ax.set_ylim(0, 1)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    axes[0].set_xlim(0, 100)
    axes[2].set_xscale("symlog", linthresh=1e-3)
    save_figure(fig, path)


def descriptor_images_figure(views: _Views, val: list[Path], count: int, path: Path) -> None:
    """RGB above descriptor image for ``count`` views of the held-out scenes (one shared colour scale),
    each shown over the pixels its descriptors cover (a crop network's box, else the whole image)."""
    picks = []
    for k in range(count):
        scene_dir = val[k % len(val)]
        indices = sorted(views.scene(scene_dir).frames)
        picks.append((scene_dir, indices[k * len(indices) // count]))
    descriptor_images = [views.descriptors(s, i) for s, i in picks]
    colours = descriptors_to_colour(np.stack(descriptor_images))
    fig, axes = plt.subplots(2, count, figsize=(3.2 * count, 5.2), squeeze=False)
    for column, ((scene_dir, index), colour, descriptors) in enumerate(zip(picks, colours, descriptor_images)):
        rgb = views.scene(scene_dir).rgb(index)
        rows, cols = np.nonzero(np.isfinite(descriptors).all(axis=2))  # a crop network's box; else the image
        window = np.s_[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
        rgb, colour = rgb[window], colour[window]
        axes[0, column].imshow(rgb)
        axes[0, column].set_title(f"{scene_dir.name} #{index}", fontsize=7)
        axes[1, column].imshow(colour)
        for row in (0, 1):
            axes[row, column].axis("off")
    save_figure(fig, path)


def _match_errors(
    model, scenes: list[Path], val: list[Path], cfg: EvalDescriptorsConfig, descriptors: DescriptorsConfig
) -> tuple[_Views, dict[str, MatchErrors]]:
    """``model``'s views and its errors of each kind, on the pairs and matches that ``cfg.seed`` draws."""
    views = _Views(model)
    rng = np.random.default_rng(cfg.seed)
    errors = {
        "within_scene": _within_scene(views, val, cfg, descriptors, rng),
        "across_instances": _across_instances(views, scenes, val, cfg, rng),
    }
    return views, errors


def evaluate_descriptors(
    cfg: EvalDescriptorsConfig, descriptors: DescriptorsConfig, model_path: Path, single_scenes_dir: Path, out_dir: Path
) -> dict[str, float]:
    """Score the network in ``model_path`` (and ``cfg.baseline_model``'s) on the held-out scenes; write
    the files; flat metrics (the baseline's prefixed ``baseline_``)."""
    model = load_descriptor_net(Path(model_path), expected_cfg=descriptors)
    scenes, val = split_scenes(Path(single_scenes_dir), descriptors.val_scenes)
    scenes = scenes + val
    views, errors = _match_errors(model, scenes, val, cfg, descriptors)
    summary = {kind: summarise(kind_errors) for kind, kind_errors in errors.items()}
    baseline_errors = None
    record = summary | {"val_scenes": [s.name for s in val]}
    if cfg.baseline_model is not None:
        baseline_errors = _match_errors(load_descriptor_net(Path(cfg.baseline_model)), scenes, val, cfg, descriptors)[1]
        baseline = {kind: summarise(kind_errors) for kind, kind_errors in baseline_errors.items()}
        record["baseline"] = {"model": str(cfg.baseline_model), **baseline}
        summary |= {f"baseline_{kind}": stats for kind, stats in baseline.items()}
    out_dir = Path(out_dir)
    write_json(out_dir / "eval.json", record)
    cdf_figure(errors, out_dir / "eval_cdf.png", baseline_errors)
    descriptor_images_figure(views, val, cfg.figure_views, out_dir / "descriptor_images.png")
    return {f"{kind}_{name}": value for kind, stats in summary.items() for name, value in stats.items()}
