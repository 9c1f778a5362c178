"""The ``estimate_poses`` stage: every shoe of every clutter image, for each combination of mask
source, descriptor source and registration method, as BOP results CSVs.

Conventions, stated once:

- The template is registered as ``T_camera_template``; the CSVs hold ``T_camera_model`` of the
  class's object frame, ``T_camera_template @ T_template_model``. ``T_template_model`` places the
  template's shoe's object frame in the template frame; it is read once from the template scene's
  ground truth (for a user's own template this is the one-off choice of the class frame).
- Each descriptor source is registered with its own settings, ``registration.<source>``
  (:func:`registration_for_source`); the keys below are of those.
- Every mask is observed in the image's depth without its support plane, the table
  (:func:`~shoepose.pose.observation.without_support_plane`, ``observation.support_plane_*``),
  and with DON's descriptors without the pixels the network calls background
  (:func:`observed_pixels`, ``observation.foreground_distance_m``).
- Mask sources: ``none`` (every pixel with depth, one observation per image: the report's failing
  case, here every shoe of the image at once, the table taken out), ``maskrcnn`` (detections at
  ``detection.score_threshold``), ``maskrcnn_slic`` (each detection refined by Algorithm 1 with k*
  of ``optimize_slic``), ``gt`` (the true visible masks).
- Descriptor sources: ``don`` (the trained network) and ``oracle`` (the renderer's object-frame
  coordinates in units of ``ORACLE_UNIT_M``, an upper bound on what descriptors can give; the
  template's are its points' coordinates in the template shoe's object frame; background pixels
  get ``ORACLE_BACKGROUND``, far from every shoe).
- A Mask R-CNN mask (with or without SLIC) spanning more than ``detection.max_extent_ratio`` times
  the class template's length in that depth is no shoe (:mod:`shoepose.pose.size_check`): it is
  not registered, and the summary counts it among the ``rejected`` detections.
- Each mask is registered, then the rest of it that the pose leaves unexplained, when that is large
  enough (:mod:`shoepose.pose.mask_rest`, ``mask_rest.*``): one mask can give more than one
  estimate. Of an image's estimates of one shoe only the best-scoring is written
  (:mod:`shoepose.pose.duplicates`, ``duplicate_distance_m``).
- Score (the CSV's ``score``, what BOP ranks an image's estimates by): the registration's fitness
  less ``score.free_space_weight`` x the free-space fraction of the posed template in
  the frame's depth (:func:`~shoepose.pose.turn_check.estimate_score`).
- Time per image (the CSV's ``time``): what producing that combination's estimates cost: the masks
  (Mask R-CNN, SLIC), the descriptors (network inference), the support plane and, per instance,
  the observation and the registration.
"""

from __future__ import annotations

import contextlib
import itertools
import logging
import multiprocessing
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shoepose.config import (
    DESCRIPTOR_SOURCES,
    DescriptorsConfig,
    DetectionConfig,
    EstimatePosesConfig,
    MaskRCNNConfig,
    RegistrationConfig,
    RegistrationSourcesConfig,
    SlicConfig,
)
from shoepose.descriptors.network import (
    DenseDescriptorNet,
    compute_descriptors,
    foreground_pixels,
    load_descriptor_net,
)
from shoepose.errors import DataFileError
from shoepose.fusion.fuse_template import FusedTemplate, read_templates
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import invert_transform, rotate_vectors, transform_points
from shoepose.io.bop import BopScene, read_bop_scene
from shoepose.io.bop_results import PoseEstimate, write_bop_results
from shoepose.io.don import GROUND_TRUTH_DIR
from shoepose.io.images import read_json, read_yaml, write_json
from shoepose.pose.combinations import combinations
from shoepose.pose.duplicates import duplicate_poses
from shoepose.pose.mask_rest import register_mask
from shoepose.pose.observation import Observation, observe, without_support_plane
from shoepose.pose.registration import Template, subsample_template
from shoepose.pose.size_check import check_sizes, class_length_m
from shoepose.pose.turn_check import DepthView
from shoepose.segmentation.maskrcnn import drop_duplicates, load_maskrcnn, predict
from shoepose.segmentation.slic import refine_detection

log = logging.getLogger(__name__)

# oracle descriptors: object coordinates in units of 0.3 m, about a shoe length (the scale that
# registration.oracle.multilink.sigma_descriptor was tuned at)
ORACLE_UNIT_M = 0.3
ORACLE_BACKGROUND = 10.0  # the oracle descriptor of every background pixel (3 m from any shoe)
CLASS_OBJ_ID = 1  # the obj_id written to the CSVs: every shoe is the one class


def template_to_model(template: FusedTemplate, single_scenes_dir: Path) -> np.ndarray:
    """``T_template_model`` (4, 4) from the template scene's ground truth ``object.yaml``."""
    path = Path(single_scenes_dir) / str(template.metadata.get("scene")) / GROUND_TRUTH_DIR / "object.yaml"
    truth = read_yaml(path)
    if not isinstance(truth, dict) or "T_world_object" not in truth:
        raise DataFileError(path, "expected {obj_id, T_world_object} (the template's object frame)")
    T_world_object = np.asarray(truth["T_world_object"], dtype=np.float64)
    if T_world_object.shape != (4, 4):
        raise DataFileError(path, f"T_world_object: expected a 4x4 matrix, got shape {T_world_object.shape}")
    return invert_transform(template.T_world_template) @ T_world_object


def registration_templates(
    template: FusedTemplate, T_template_model: np.ndarray, cfg: RegistrationSourcesConfig
) -> dict[str, Template]:
    """The template with each descriptor source's descriptors, subsampled to that source's
    ``template_points``, its scale (when registration fits one) about the class frame's origin."""
    oracle = transform_points(invert_transform(T_template_model), template.points_m) / ORACLE_UNIT_M
    origin = T_template_model[:3, 3]
    full = {
        "don": Template(template.points_m, template.normals, template.descriptors.astype(np.float64), origin),
        "oracle": Template(template.points_m, template.normals, oracle, origin),
    }
    return {name: subsample_template(t, registration_for_source(cfg, name).template_points) for name, t in full.items()}


@dataclass(frozen=True)
class ClassTemplates:
    """The templates of a template folder (:func:`~shoepose.fusion.fuse_template.read_templates`: the
    first, then the extra ones), each moved into the first one's template frame by its scene's ground
    truth, so that one pose ``T_camera_template`` places any of them.

    T_template_model: (4, 4), the class's object frame in that frame. points_m: each template's
    points (M_k, 3), metres, in that frame. registration: per descriptor source, each template as
    :func:`registration_templates` gives it, in the same order.
    """

    T_template_model: np.ndarray
    points_m: list[np.ndarray]
    registration: dict[str, list[Template]]


def class_templates(template_dir: Path, single_scenes_dir: Path, cfg: RegistrationSourcesConfig) -> ClassTemplates:
    """The :class:`ClassTemplates` of ``template_dir``; each template's object frame from its scene's
    ``object.yaml`` in ``single_scenes_dir`` (:func:`template_to_model`)."""
    fused = read_templates(Path(template_dir))
    T_templates_model = [template_to_model(template, Path(single_scenes_dir)) for template in fused]
    T_template_model = T_templates_model[0]
    points_m, registration = [], {}
    for template, T_this_model in zip(fused, T_templates_model):
        T_first_this = T_template_model @ invert_transform(T_this_model)
        moved = replace(
            template,
            points_m=transform_points(T_first_this, template.points_m),
            normals=rotate_vectors(T_first_this, template.normals),
        )
        points_m.append(moved.points_m)
        for source, registered in registration_templates(moved, T_template_model, cfg).items():
            registration.setdefault(source, []).append(registered)
    return ClassTemplates(T_template_model, points_m, registration)


def registration_for_source(cfg: RegistrationSourcesConfig, descriptor_source: str) -> RegistrationConfig:
    """The registration settings of ``descriptor_source`` (one of ``DESCRIPTOR_SOURCES``)."""
    if descriptor_source not in DESCRIPTOR_SOURCES:
        expected = ", ".join(DESCRIPTOR_SOURCES)
        raise ValueError(f"descriptor_source: expected one of {expected}, got {descriptor_source!r}")
    return getattr(cfg, descriptor_source)


def oracle_descriptors(scene: BopScene, im_id: int) -> np.ndarray:
    """(H, W, 3) oracle descriptor image: object coordinates / ORACLE_UNIT_M, background ORACLE_BACKGROUND."""
    coords = scene.object_coords_m(im_id) / ORACLE_UNIT_M
    coords[~np.isfinite(coords).all(axis=-1)] = ORACLE_BACKGROUND
    return coords


def observed_pixels(
    mask: np.ndarray, descriptor_image: np.ndarray, network: DenseDescriptorNet | None, cfg: RegistrationConfig
) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` (H, W) bool that are observed, all of them unless
    ``cfg.observation.foreground_distance_m`` > 0 leaves out those of ``descriptor_image`` (H, W, D),
    ``network``'s output, that the network calls background (:func:`foreground_pixels`)."""
    min_distance_m = cfg.observation.foreground_distance_m
    if not min_distance_m:
        return mask
    if network is None:
        raise ValueError(f"network: observation.foreground_distance_m = {min_distance_m} needs the descriptor network")
    if np.shape(mask) != np.shape(descriptor_image)[:2]:
        raise ValueError(
            f"mask: expected shape {np.shape(descriptor_image)[:2]} to match descriptor_image, got {np.shape(mask)}"
        )
    return mask & foreground_pixels(network, descriptor_image, min_distance_m)


def observer(
    camera: PinholeCamera,
    depth_m: np.ndarray,
    rgb: np.ndarray,
    descriptor_image: np.ndarray | None,
    network: DenseDescriptorNet,
    cfg: RegistrationConfig,
) -> Callable[[np.ndarray], Observation]:
    """``observe_mask(mask)``: the :class:`Observation` of ``mask``'s observed pixels
    (:func:`observed_pixels`) in this frame, their descriptors from ``descriptor_image`` (H, W, D),
    or with None from ``network`` on the mask's crop."""

    def observe_mask(mask: np.ndarray) -> Observation:
        image = compute_descriptors(network, rgb, mask) if descriptor_image is None else descriptor_image
        return observe(camera, depth_m, observed_pixels(mask, image, network, cfg), image, cfg)

    return observe_mask


class _Segmenter:
    """Masks of one image from each source, with the seconds each took."""

    def __init__(
        self, maskrcnn_model_path: Path | None, maskrcnn: MaskRCNNConfig, detection: DetectionConfig, slic: SlicConfig
    ) -> None:
        self.model = load_maskrcnn(maskrcnn_model_path, expected_cfg=maskrcnn)[0] if maskrcnn_model_path else None
        self.detection, self.slic = detection, slic

    def masks(self, sources: list[str], scene: BopScene, im_id: int, rgb: np.ndarray, depth_m: np.ndarray):
        out: dict[str, tuple[list[np.ndarray], float]] = {}
        if "none" in sources:
            out["none"] = ([np.isfinite(depth_m) & (depth_m > 0)], 0.0)
        if "gt" in sources:
            masks = [scene.mask_visib(im_id, g) for g in range(len(scene.images[im_id].gts))]
            out["gt"] = ([m for m in masks if m.any()], 0.0)
        if "maskrcnn" in sources or "maskrcnn_slic" in sources:
            start = time.perf_counter()
            detections = predict(self.model, rgb, self.detection.score_threshold, self.detection.mask_threshold)
            detections = drop_duplicates([d for d in detections if d.mask.any()], self.detection.duplicate_mask_iou)
            seconds = time.perf_counter() - start
            out["maskrcnn"] = ([d.mask for d in detections], seconds)
            if "maskrcnn_slic" in sources:
                start = time.perf_counter()
                refined = [refine_detection(rgb, d.box_xyxy, d.mask, self.slic) for d in detections]
                out["maskrcnn_slic"] = (refined, seconds + time.perf_counter() - start)
        return out


class _ImageEstimator:
    """Everything that registering one clutter image needs, loaded once per process: the models, the
    template and the settings. Calling it with ``(scene_dir, im_id)`` gives, per combination name,
    the image's estimates (duplicates dropped) and its counts (the keys of ``_STATS``)."""

    def __init__(
        self,
        cfg: EstimatePosesConfig,
        registration: RegistrationSourcesConfig,
        maskrcnn: MaskRCNNConfig,
        detection: DetectionConfig,
        slic: SlicConfig,
        descriptors: DescriptorsConfig,
        single_scenes_dir: Path,
        maskrcnn_model_path: Path,
        descriptor_model_path: Path,
        template_dir: Path,
    ) -> None:
        self.cfg, self.registration = cfg, registration
        self.combos = combinations(cfg)
        self.sources = sorted({c.masks for c in self.combos})
        uses_maskrcnn = bool({"maskrcnn", "maskrcnn_slic"} & set(self.sources))
        self.segmenter = _Segmenter(Path(maskrcnn_model_path) if uses_maskrcnn else None, maskrcnn, detection, slic)
        self.network = load_descriptor_net(Path(descriptor_model_path), expected_cfg=descriptors)
        self.templates = class_templates(Path(template_dir), Path(single_scenes_dir), registration)
        # a Mask R-CNN mask spanning more than this in depth is no shoe (0: no check)
        self.max_extent_m = detection.max_extent_ratio * class_length_m(self.templates.points_m)
        self.scenes: dict[Path, BopScene] = {}

    def __call__(self, scene_dir: Path, im_id: int) -> dict[str, tuple[list[PoseEstimate], dict[str, float]]]:
        cfg, registration = self.cfg, self.registration
        if scene_dir not in self.scenes:
            self.scenes[scene_dir] = read_bop_scene(scene_dir)
        scene = self.scenes[scene_dir]
        camera = scene.images[im_id].camera
        rgb, depth_m = scene.rgb(im_id), scene.depth_m(im_id)
        masks = self.segmenter.masks(self.sources, scene, im_id, rgb, depth_m)
        view = DepthView(camera, depth_m)  # the whole frame, for the turn check
        observed_depth, plane_seconds = {}, {}  # per descriptor source: what every mask is observed in
        for source in cfg.descriptor_sources:
            start = time.perf_counter()
            settings = registration_for_source(registration, source)
            observed_depth[source] = without_support_plane(camera, depth_m, settings)
            plane_seconds[source] = time.perf_counter() - start
        # one descriptor image per image and source; a crop network's (None here) is made per mask
        descriptor_images, descriptor_seconds = {"don": None}, {"oracle": 0.0, "don": 0.0}
        if "don" in cfg.descriptor_sources and not self.network.crop_size:
            start = time.perf_counter()
            descriptor_images["don"] = compute_descriptors(self.network, rgb)
            descriptor_seconds["don"] = time.perf_counter() - start
        if "oracle" in cfg.descriptor_sources:
            descriptor_images["oracle"] = oracle_descriptors(scene, im_id)
        out = {}
        for (mask_source, descriptor_source), group in itertools.groupby(
            self.combos, key=lambda c: (c.masks, c.descriptors)
        ):
            mask_list, mask_seconds = masks[mask_source]
            source_registration = registration_for_source(registration, descriptor_source)
            source_depth_m = observed_depth[descriptor_source]
            rejected = 0
            if mask_source in ("maskrcnn", "maskrcnn_slic"):
                start = time.perf_counter()
                keep, _ = check_sizes(camera, source_depth_m, mask_list, self.max_extent_m)
                mask_list, rejected = [m for m, k in zip(mask_list, keep) if k], int((~keep).sum())
                mask_seconds += time.perf_counter() - start
            observe_mask = observer(
                camera, source_depth_m, rgb, descriptor_images[descriptor_source], self.network, source_registration
            )
            observations = []
            for mask in mask_list:
                start = time.perf_counter()
                observations.append((mask, observe_mask(mask), time.perf_counter() - start))
            for combo in group:
                stats = dict.fromkeys(_STATS, 0)
                stats["rejected"] = rejected
                image_estimates = []
                seconds = plane_seconds[descriptor_source] + mask_seconds + descriptor_seconds[descriptor_source]
                rng = np.random.default_rng([source_registration.seed, int(scene_dir.name), im_id])
                for mask, observation, observation_seconds in observations:
                    seconds += observation_seconds
                    for done in register_mask(
                        combo.method, self.templates.registration[descriptor_source], self.templates.points_m, mask,
                        observation, observe_mask, camera, source_depth_m, source_registration, rng, view,
                    ):  # fmt: skip
                        seconds += done.seconds
                        stats["registrations"] += 1
                        stats["rest_registrations"] += done.round > 0
                        stats["registration_seconds"] += done.result.seconds
                        if done.result.status == "ok":
                            stats["ok"] += 1
                            T_camera_model = done.result.T_camera_template @ self.templates.T_template_model
                            image_estimates.append((done.score, T_camera_model, done.result.scale))
                stats["image_seconds"] = seconds
                scores = np.array([score for score, _, _ in image_estimates])
                poses = np.array([T for _, T, _ in image_estimates]).reshape(-1, 4, 4)
                duplicate = duplicate_poses(scores, poses, source_registration.duplicate_distance_m)
                stats["duplicates"] = int(duplicate.sum())
                out[combo.name] = (
                    [
                        PoseEstimate(int(scene_dir.name), im_id, CLASS_OBJ_ID, score, T, seconds, scale)
                        for (score, T, scale), dropped in zip(image_estimates, duplicate)
                        if not dropped
                    ],
                    stats,
                )
        return out


# an image's counts, summed over the images per combination
_STATS = (
    "rejected",
    "registrations",
    "rest_registrations",
    "ok",
    "duplicates",
    "registration_seconds",
    "image_seconds",
)

_worker_estimator: _ImageEstimator | None = None  # this worker process's, set by _start_worker


def _start_worker(estimator_args: tuple) -> None:
    """A worker process's set-up: one torch thread (the workers share the cores), its own models."""
    import torch

    global _worker_estimator
    torch.set_num_threads(1)
    _worker_estimator = _ImageEstimator(*estimator_args)


def _estimate_in_worker(image: tuple[Path, int]) -> dict[str, tuple[list[PoseEstimate], dict[str, float]]]:
    return _worker_estimator(*image)


def estimate_poses(
    cfg: EstimatePosesConfig,
    registration: RegistrationSourcesConfig,
    maskrcnn: MaskRCNNConfig,
    detection: DetectionConfig,
    slic: SlicConfig,
    descriptors: DescriptorsConfig,
    clutter_dir: Path,
    single_scenes_dir: Path,
    maskrcnn_model_path: Path,
    slic_search_path: Path,
    descriptor_model_path: Path,
    template_dir: Path,
    out_dir: Path,
    workers: int = 1,
) -> dict[str, float]:
    """Write ``out_dir/<method>-<masks>-<descriptors>.csv`` for every combination and
    ``out_dir/summary.json`` (per combination: the detections rejected by their size, registrations,
    of them those of a mask's rest, those that succeeded, estimates, mean seconds per image and ms
    per registration); returns those as flat metrics.

    ``workers`` > 1 registers that many images at once, each in its own process (started with
    ``spawn``, so a script that calls this must keep its work under ``if __name__ == "__main__"``)
    with its own copy of the models and one torch thread. Every image draws from its own seeded
    generator, so the estimates do not depend on ``workers``; the times do, as the processes share
    the machine.
    """
    if workers < 1:
        raise ValueError(f"workers: expected at least 1, got {workers}")
    combos = combinations(cfg)
    if "maskrcnn_slic" in {c.masks for c in combos}:
        slic = slic_with_k_star(slic, Path(slic_search_path))
    estimator_args = (
        cfg,
        registration,
        maskrcnn,
        detection,
        slic,
        descriptors,
        Path(single_scenes_dir),
        Path(maskrcnn_model_path),
        Path(descriptor_model_path),
        Path(template_dir),
    )
    scene_dirs = sorted(p for p in Path(clutter_dir).iterdir() if p.is_dir())
    images = [(d, im_id) for d in scene_dirs for im_id in read_bop_scene(d).images]
    if cfg.max_images:
        images = images[: cfg.max_images]

    estimates: dict[str, list[PoseEstimate]] = {c.name: [] for c in combos}
    stats = {c.name: dict.fromkeys(_STATS, 0) for c in combos}
    with contextlib.ExitStack() as stack:
        if workers == 1:
            estimator = _ImageEstimator(*estimator_args)
            per_image = (estimator(*image) for image in images)
        else:
            pool = stack.enter_context(ProcessPoolExecutor(
                max_workers=max(1, min(workers, len(images))), mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker, initargs=(estimator_args,),
            ))  # fmt: skip
            per_image = pool.map(_estimate_in_worker, images)
        for image_results in tqdm(per_image, total=len(images), desc="estimate_poses", unit="image"):
            for name, (image_estimates, image_stats) in image_results.items():
                estimates[name] += image_estimates
                for key, value in image_stats.items():
                    stats[name][key] += value

    out_dir = Path(out_dir)
    summary = {}
    for combo in combos:
        write_bop_results(out_dir / f"{combo.name}.csv", estimates[combo.name])
        s = stats[combo.name]
        summary[combo.name] = {
            "images": len(images),
            "rejected_detections": s["rejected"],
            "registrations": s["registrations"],
            "rest_registrations": s["rest_registrations"],
            "registered": s["ok"],
            "duplicates": s["duplicates"],
            "estimates": len(estimates[combo.name]),
            "seconds_per_image": s["image_seconds"] / max(1, len(images)),
            "ms_per_registration": 1000 * s["registration_seconds"] / max(1, s["registrations"]),
        }
    write_json(out_dir / "summary.json", {"k_star": slic.n_segments, "combinations": summary})
    return {f"{name}.{key}": float(value) for name, values in summary.items() for key, value in values.items()}


def slic_with_k_star(slic: SlicConfig, search_path: Path) -> SlicConfig:
    """``slic`` with ``n_segments`` set to the k* that optimize_slic found (its search.json); the
    configured ``slic.n_segments`` when the search had no crops to measure (its k_star is null)."""
    search = read_json(search_path)
    if not isinstance(search, dict) or "k_star" not in search or not isinstance(search["k_star"], (int, type(None))):
        raise DataFileError(search_path, "expected optimize_slic's search.json with k_star (an integer or null)")
    if search["k_star"] is None:
        log.warning(
            "%s: the SLIC search had no crops; refining with slic.n_segments = %d", search_path, slic.n_segments
        )
        return slic
    return replace(slic, n_segments=search["k_star"])
