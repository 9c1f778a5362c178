"""``shoepose predict``: the pose of every shoe in the user's own RGB-D frames, with the trained
artifacts of a results folder (its Mask R-CNN, SLIC k*, Dense Object Net and class template).

Conventions, stated once:

- The OpenCV camera frame and metres; depth is z-depth, 0 or NaN where the sensor gave none; a pose
  is ``T_camera_model`` of the class's object frame, as in ``estimate_poses``' CSVs.
- Frames of another size than training: Mask R-CNN and SLIC (and a whole-image DON) see the RGB
  image resized so that its width is the training width (``render.camera.width`` of the results'
  config), aspect kept, because a CNN is not scale-invariant and the shoes then look as large as in
  training when the field of view is similar. Masks come back to the frame's size by nearest
  neighbour, the descriptor image by bilinear interpolation; depth and intrinsics are used at the
  frame's own size. A crop DON (``descriptors.crop_size`` > 0) describes each instance from its
  mask's crop of the full-size frame, which shows the shoe at the crop's size whatever the frame's.
- Mask sources (``MASK_SOURCES``): ``maskrcnn_slic`` (the default, the report's pipeline),
  ``maskrcnn``, and ``none`` (the whole depth image as one observation). A caller with masks of its
  own passes them to :meth:`Predictor.predict_frame` instead.
- Each descriptor source is registered with its own settings of the results' config,
  ``registration.<source>`` (:func:`~shoepose.pose.pipeline.registration_for_source`); the keys
  below are of those.
- Every mask is observed in the frame's depth without its support plane, the table or floor
  (``observation.support_plane_*``; 0 keeps it, for frames without one), and with DON's
  descriptors without the pixels the network calls background (``observation.foreground_distance_m``,
  :func:`~shoepose.pose.pipeline.observed_pixels`).
- A detection whose mask spans more than ``detection.max_extent_ratio`` times the class template's
  length in that depth is no shoe (:mod:`shoepose.pose.size_check`): it is not registered, and the
  frame's record lists it among its ``rejected`` detections with its extent. Masks the caller gives,
  and the ``none`` source's whole image, are not checked.
- Each detection's mask is registered, then the rest of it that the pose leaves unexplained when
  that is large enough (:mod:`shoepose.pose.mask_rest`): a mask over two touching shoes gives two
  instances, the second with ``rest_round`` 1 and the rest as its mask. An instance registered
  within ``duplicate_distance_m`` of a better-scoring one's origin is a second estimate
  of that shoe: its status is ``"duplicate"`` (it keeps its pose; :mod:`shoepose.pose.duplicates`).
- A frame without shoes is not an error: no detection gives an empty list of instances. An instance
  whose registration fails (too few points with depth, no correspondences) is kept with its status
  and a NaN pose; only instances with status ``"ok"`` are written to the BOP CSV and drawn.

Outputs (:func:`predict_frame_files`, :func:`predict_scene`): per frame ``<name>.json`` (timings,
every instance: status, detection score, fitness, score, box, mask as COCO RLE, ``T_camera_model``, the
template's fitted scale and which template it is, rest round; and the rejected detections: score,
box, extent) and ``<name>_overlay.png`` (masks tinted, the template drawn at each pose and size with
its axes, a rejected detection's box in grey); per call ``poses.csv`` in the BOP
results format. Everything is written into ``<out>.partial`` and renamed to ``<out>`` when
complete; an existing ``<out>`` is never replaced.
"""

from __future__ import annotations

import itertools
import multiprocessing
import time
from concurrent.futures import ProcessPoolExecutor
from dataclasses import dataclass, replace
from pathlib import Path

import cv2
import numpy as np
from tqdm import tqdm

from shoepose.config import Config, RegistrationConfig, read_config
from shoepose.descriptors.network import DenseDescriptorNet, compute_descriptors, load_descriptor_net
from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera, project
from shoepose.geometry.transforms import invert_transform, transform_points
from shoepose.io.bop_results import PoseEstimate, write_bop_results
from shoepose.io.coco import mask_to_rle
from shoepose.io.don import read_camera_info, read_don_scene
from shoepose.io.images import PartialFolder, read_depth_m, read_rgb, resize_to_width, width_size, write_json, write_rgb
from shoepose.io.redwood import read_open3d_intrinsics
from shoepose.paths import ResultPaths
from shoepose.pose.duplicates import duplicate_poses
from shoepose.pose.mask_rest import register_mask
from shoepose.pose.observation import without_support_plane
from shoepose.pose.pipeline import (
    CLASS_OBJ_ID,
    ClassTemplates,
    class_templates,
    observer,
    registration_for_source,
    slic_with_k_star,
)
from shoepose.pose.registration import METHODS
from shoepose.pose.size_check import check_sizes, class_length_m
from shoepose.pose.turn_check import DepthView
from shoepose.segmentation.maskrcnn import drop_duplicates, load_maskrcnn, predict
from shoepose.segmentation.slic import refine_detection

MASK_SOURCES = ("maskrcnn_slic", "maskrcnn", "none")
POSED_STATUSES = ("ok", "duplicate")  # the instance statuses that carry a pose
AXIS_LENGTH_M = 0.05  # the object-frame axes drawn in the overlay
MIN_AXIS_DEPTH_M = 0.01  # axes with an end closer to the camera plane are not drawn (they project far off)


@dataclass(frozen=True)
class InstancePose:
    """One instance of one frame.

    detection_score: Mask R-CNN's score in [0, 1] (1.0 for a given mask or the ``none`` source).
    box_xyxy: (4,) float pixels of the frame. mask: (H, W) bool at the frame's size.
    status: the registration's status ("ok", "too_few_points", "no_correspondences"), or "duplicate":
    registered, but a second estimate of a shoe that a better-scoring instance holds
    (:mod:`shoepose.pose.duplicates`, the descriptor source's ``duplicate_distance_m``).
    fitness: the registration fitness in [0, 1] (0 unless the status is "ok" or "duplicate").
    score: what the instances are ranked by (the BOP score): the fitness less
    the descriptor source's ``score.free_space_weight`` x the posed template's free-space fraction in the
    frame's depth (:func:`~shoepose.pose.turn_check.estimate_score`).
    T_camera_model: (4, 4) float64 pose of the object frame in the camera frame, metres; NaN unless
    the status is "ok" or "duplicate".
    template: the index of the template registered (0: the class template, k: its k-th extra
    template, :func:`~shoepose.pose.registration.register_templates`).
    scale: the template's fitted size, relative to its own, about the object frame's origin (within
    the descriptor source's ``multilink.scale_min`` to ``scale_max``; 1 when held rigid; NaN as the pose).
    observed_points: points of the observation after down-sampling. rest_round: 0 for a detection's
    mask, k for the k-th rest of it (:mod:`shoepose.pose.mask_rest`; its own mask and box).
    seconds: observation + registration (+ the instance's descriptors, for a crop network).
    """

    detection_score: float
    box_xyxy: np.ndarray
    mask: np.ndarray
    status: str
    fitness: float
    score: float
    T_camera_model: np.ndarray
    scale: float
    template: int
    observed_points: int
    rest_round: int
    seconds: float


@dataclass(frozen=True)
class RejectedDetection:
    """A detection that is not the class's size (:mod:`shoepose.pose.size_check`): Mask R-CNN's
    ``detection_score``, ``box_xyxy`` (4,) float pixels of the frame, ``extent_m`` its mask's extent
    in the frame's depth (metres)."""

    detection_score: float
    box_xyxy: np.ndarray
    extent_m: float


@dataclass(frozen=True)
class FramePrediction:
    """Every instance of one frame (best score first), the detections rejected by their size, and the
    seconds each step took (``masks``, ``descriptors``, ``registration``, ``total``; a crop network's
    descriptors are made per instance and counted in ``registration``, the size check too)."""

    instances: list[InstancePose]
    seconds: dict[str, float]
    network_size: tuple[int, int]
    rejected: list[RejectedDetection]

    @property
    def poses(self) -> list[InstancePose]:
        """The instances whose registration succeeded."""
        return [i for i in self.instances if i.status == "ok"]


def read_camera(path: str | Path) -> PinholeCamera:
    """Intrinsics from a DON ``camera_info.yaml`` (.yaml, .yml) or an Open3D intrinsics JSON (.json)."""
    path = Path(path)
    if path.suffix.lower() in (".yaml", ".yml"):
        return read_camera_info(path)
    if path.suffix.lower() == ".json":
        return read_open3d_intrinsics(path)
    raise DataFileError(path, "expected intrinsics as a DON camera_info.yaml (.yaml) or an Open3D JSON (.json)")


def _box_of(mask: np.ndarray) -> np.ndarray:
    rows, cols = np.nonzero(mask)
    return np.array([cols.min(), rows.min(), cols.max() + 1, rows.max() + 1], dtype=np.float64)


def _check_frame(rgb: np.ndarray, depth_m: np.ndarray, camera: PinholeCamera) -> None:
    if not isinstance(rgb, np.ndarray) or rgb.dtype != np.uint8 or rgb.ndim != 3 or rgb.shape[2] != 3:
        got = f"{rgb.dtype} {rgb.shape}" if isinstance(rgb, np.ndarray) else type(rgb).__name__
        raise ValueError(f"rgb: expected an (H, W, 3) uint8 image, got {got}")
    if (
        not isinstance(depth_m, np.ndarray)
        or depth_m.shape != rgb.shape[:2]
        or not np.issubdtype(depth_m.dtype, np.floating)
    ):
        got = f"{depth_m.dtype} {depth_m.shape}" if isinstance(depth_m, np.ndarray) else type(depth_m).__name__
        raise ValueError(f"depth_m: expected a float array of shape {rgb.shape[:2]} (the RGB image's), got {got}")
    if (camera.width, camera.height) != (rgb.shape[1], rgb.shape[0]):
        raise ValueError(
            f"camera: expected intrinsics for {rgb.shape[1]}x{rgb.shape[0]}, got {camera.width}x{camera.height}"
        )


class Predictor:
    """The trained pipeline of one results folder, ready to run on frames.

    ``results_dir`` needs ``config.yaml``, the Mask R-CNN (unless ``mask_source`` is ``none``), the
    SLIC search (for ``maskrcnn_slic``), the descriptor model, the template and the template scene's
    ``object.yaml``: what ``make demo`` leaves in ``results/<profile>/``. ``template_dir``: another
    class template to register (the four files of ``fuse_template``, of one of the results folder's
    single-shoe scenes, whose ``object.yaml`` gives its object frame) instead of the folder's own.
    """

    def __init__(
        self,
        results_dir: str | Path,
        mask_source: str = "maskrcnn_slic",
        method: str = "multilink",
        template_dir: str | Path | None = None,
        workers: int = 1,
    ) -> None:
        if workers < 1:
            raise ValueError(f"workers: expected at least 1, got {workers}")
        if mask_source not in MASK_SOURCES:
            raise ValueError(f"mask_source: expected one of {', '.join(MASK_SOURCES)}, got {mask_source!r}")
        if method not in METHODS:
            raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
        paths = ResultPaths(Path(results_dir))
        self.config: Config = read_config(paths.config_yaml)
        self.mask_source, self.method = mask_source, method
        cfg = self.config
        self.maskrcnn = (
            load_maskrcnn(paths.maskrcnn_model, expected_cfg=cfg.maskrcnn)[0] if mask_source != "none" else None
        )
        self.slic = slic_with_k_star(cfg.slic, paths.slic_search) if mask_source == "maskrcnn_slic" else cfg.slic
        self.network = load_descriptor_net(paths.descriptors_model, expected_cfg=cfg.descriptors)
        self.templates = class_templates(
            paths.templates_dir if template_dir is None else Path(template_dir),
            paths.single_scenes_dir,
            cfg.registration,
        )
        self.class_length_m = class_length_m(self.templates.points_m)  # what the size check compares with
        self.workers, self._executor = workers, None

    def network_size(self, width: int, height: int) -> tuple[int, int]:
        """(width, height) the networks see a ``width`` x ``height`` frame at (the training width, aspect kept)."""
        return width_size(width, height, self.config.render.camera.width)

    def predict_frame(
        self,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        camera: PinholeCamera,
        masks: list[np.ndarray] | None = None,
        descriptor_image: np.ndarray | None = None,
        descriptor_source: str = "don",
        seed: int = 0,
    ) -> FramePrediction:
        """The instances of one frame: ``rgb`` (H, W, 3) uint8, ``depth_m`` (H, W) float metres, ``camera``
        for H x W.

        ``masks``: instance masks (H, W) bool of the caller's own, instead of ``mask_source``; an
        empty mask gives no instance (as a detection that vanished would).
        ``descriptor_image`` (H, W, D): descriptors of the caller's own instead of the network's, matched
        against the template's ``descriptor_source`` descriptors (``"don"`` or ``"oracle"``, the object
        coordinates that the synthetic scenes carry); a ``"don"`` image is read as the network's
        output, its last three channels the object coordinates the foreground gate reads.
        ``seed`` draws the registration's hypotheses.
        """
        _check_frame(rgb, depth_m, camera)
        if descriptor_source not in self.templates.registration:
            sources = ", ".join(self.templates.registration)
            raise ValueError(f"descriptor_source: expected one of {sources}, got {descriptor_source!r}")
        start = time.perf_counter()
        height, width = rgb.shape[:2]
        net_size = self.network_size(width, height)
        rgb_net = resize_to_width(rgb, net_size[0])

        if masks is not None:
            for k, mask in enumerate(masks):
                if np.shape(mask) != (height, width):
                    raise ValueError(f"masks[{k}]: expected shape {(height, width)}, got {np.shape(mask)}")
            detections = [(1.0, _box_of(m), np.asarray(m, bool)) for m in masks if np.any(m)]
        else:
            detections = self._detect(rgb_net, depth_m)
        checked = masks is None and self.mask_source != "none"  # the caller's masks and the whole image are not
        mask_seconds = time.perf_counter() - start

        if descriptor_image is None and not self.network.crop_size:  # a crop network describes each detection below
            descriptor_image = compute_descriptors(self.network, rgb_net)
            if net_size != (width, height):
                descriptor_image = cv2.resize(descriptor_image, (width, height), interpolation=cv2.INTER_LINEAR)
                if descriptor_image.ndim == 2:  # cv2 drops a single channel
                    descriptor_image = descriptor_image[..., None]
        elif descriptor_image is not None and np.shape(descriptor_image)[:2] != (height, width):
            raise ValueError(
                f"descriptor_image: expected shape ({height}, {width}, D), got {np.shape(descriptor_image)}"
            )
        descriptor_seconds = time.perf_counter() - start - mask_seconds

        registration = registration_for_source(self.config.registration, descriptor_source)
        observed_depth_m = without_support_plane(camera, depth_m, registration)  # what every mask is observed in
        rejected = []
        if checked:
            detected = [mask for _, _, mask in detections]
            max_extent_m = self.config.detection.max_extent_ratio * self.class_length_m  # 0: no check
            keep, extents = check_sizes(camera, observed_depth_m, detected, max_extent_m)
            rejected = [RejectedDetection(d[0], d[1], float(e)) for d, e, k in zip(detections, extents, keep) if not k]
            detections = [d for d, k in zip(detections, keep) if k]
        frame = _Frame(rgb, depth_m, observed_depth_m, camera, descriptor_image, descriptor_source, seed)
        if self.workers > 1 and len(detections) > 1:
            per_detection = self._pool().map(
                _register_in_worker, itertools.repeat(registration), itertools.repeat(frame), range(len(detections)),
                detections,
            )  # fmt: skip
        else:
            registrar = self._registrar()
            per_detection = (registrar(registration, frame, k, d) for k, d in enumerate(detections))
        instances = [instance for registered in per_detection for instance in registered]
        instances.sort(key=lambda i: -i.score)
        instances = _mark_duplicates(instances, registration.duplicate_distance_m)
        total = time.perf_counter() - start
        seconds = {
            "masks": mask_seconds,
            "descriptors": descriptor_seconds,
            "registration": total - mask_seconds - descriptor_seconds,
            "total": total,
        }
        return FramePrediction(instances, seconds, net_size, rejected)

    def _detect(self, rgb_net: np.ndarray, depth_m: np.ndarray) -> list[tuple[float, np.ndarray, np.ndarray]]:
        """(score, box at frame size, mask at frame size) of each detection, best first."""
        height, width = depth_m.shape
        if self.mask_source == "none":
            valid = np.isfinite(depth_m) & (depth_m > 0)
            return [(1.0, _box_of(valid), valid)] if valid.any() else []
        cfg = self.config.detection
        sx, sy = width / rgb_net.shape[1], height / rgb_net.shape[0]
        out = []
        detections = predict(self.maskrcnn, rgb_net, cfg.score_threshold, cfg.mask_threshold)
        for d in drop_duplicates(detections, cfg.duplicate_mask_iou):
            mask = (
                d.mask if self.mask_source == "maskrcnn" else refine_detection(rgb_net, d.box_xyxy, d.mask, self.slic)
            )
            if mask.shape != (height, width):
                # INTER_NEAREST_EXACT samples at pixel centres (INTER_NEAREST shifts by up to half a pixel)
                mask = cv2.resize(mask.astype(np.uint8), (width, height), interpolation=cv2.INTER_NEAREST_EXACT).astype(
                    bool
                )
            if mask.any():  # a sliver that vanishes at frame size is no detection
                out.append(
                    (d.score, d.box_xyxy * np.array([sx, sy, sx, sy]), mask)
                )  # box edges scale by the size ratio
        return out

    def _registrar(self) -> _Registrar:
        return _Registrar(self.method, self.templates, self.network)

    def _pool(self) -> ProcessPoolExecutor:
        """The worker processes, started at the first frame that needs them, each with one torch
        thread and its own copy of the templates and the descriptor network (the registration
        settings go with each frame)."""
        if self._executor is None:
            self._executor = ProcessPoolExecutor(
                max_workers=self.workers,
                mp_context=multiprocessing.get_context("spawn"),
                initializer=_start_worker,
                initargs=(self._registrar(),),
            )
        return self._executor

    def close(self) -> None:
        """Stop the worker processes, if any were started (a later frame starts them again)."""
        if self._executor is not None:
            self._executor.shutdown()
            self._executor = None

    def __enter__(self) -> Predictor:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()


@dataclass(frozen=True)
class _Frame:
    """What registering a detection needs of its frame (sent to a worker with each detection):
    ``depth_m`` as the sensor gave it (the turn check's view), ``observed_depth_m`` without the
    support plane (what masks are observed in), the descriptor image (None: a crop network describes
    each mask) and its source, and the frame's seed."""

    rgb: np.ndarray
    depth_m: np.ndarray
    observed_depth_m: np.ndarray
    camera: PinholeCamera
    descriptor_image: np.ndarray | None
    descriptor_source: str
    seed: int


@dataclass(frozen=True)
class _Registrar:
    """What registering a detection needs besides its frame and settings: the registration method,
    the class templates and the descriptor network (a worker process holds a copy)."""

    method: str
    templates: ClassTemplates
    network: DenseDescriptorNet

    def __call__(
        self, registration: RegistrationConfig, frame: _Frame, k: int, detection: tuple[float, np.ndarray, np.ndarray]
    ) -> list[InstancePose]:
        """The instances of detection ``k`` of ``frame`` (score, box, mask), with the settings of its
        descriptor source: its mask's and its rests', drawn from the generator of ``(the settings'
        seed, the frame's seed, k)``."""
        score, box, mask = detection
        observe_mask = observer(
            frame.camera, frame.observed_depth_m, frame.rgb, frame.descriptor_image, self.network, registration
        )
        start = time.perf_counter()
        observation = observe_mask(mask)
        observation_seconds = time.perf_counter() - start
        registered = register_mask(
            self.method, self.templates.registration[frame.descriptor_source], self.templates.points_m, mask,
            observation, observe_mask, frame.camera, frame.observed_depth_m, registration,
            np.random.default_rng([registration.seed, frame.seed, k]), DepthView(frame.camera, frame.depth_m),
        )  # fmt: skip
        return [
            InstancePose(
                detection_score=score,
                box_xyxy=box if done.round == 0 else _box_of(done.mask),
                mask=done.mask,
                status=done.result.status,
                fitness=done.result.fitness,
                score=done.score,
                T_camera_model=done.result.T_camera_template @ self.templates.T_template_model,
                scale=done.result.scale,
                template=done.template,
                observed_points=done.observed_points,
                rest_round=done.round,
                seconds=done.seconds + (observation_seconds if done.round == 0 else 0.0),
            )
            for done in registered
        ]


_worker_registrar: _Registrar | None = None  # this worker process's, set by _start_worker


def _start_worker(registrar: _Registrar) -> None:
    """A worker process's set-up: one torch thread (the workers share the cores) and its registrar."""
    import torch

    global _worker_registrar
    torch.set_num_threads(1)
    _worker_registrar = registrar


def _register_in_worker(
    registration: RegistrationConfig, frame: _Frame, k: int, detection: tuple
) -> list[InstancePose]:
    return _worker_registrar(registration, frame, k, detection)


def _mark_duplicates(instances: list[InstancePose], min_distance_m: float) -> list[InstancePose]:
    """``instances`` with status "duplicate" for each "ok" one that :func:`duplicate_poses` finds a
    second estimate of a shoe that a better-scoring instance holds."""
    ok = [k for k, i in enumerate(instances) if i.status == "ok"]
    poses = np.array([instances[k].T_camera_model for k in ok]).reshape(-1, 4, 4)
    duplicate = duplicate_poses(np.array([instances[k].score for k in ok]), poses, min_distance_m)
    out = list(instances)
    for k in np.asarray(ok)[duplicate]:
        out[k] = replace(out[k], status="duplicate")
    return out


def prediction_record(prediction: FramePrediction, camera: PinholeCamera) -> dict:
    """The JSON record of one frame's prediction (see the module docstring)."""
    return {
        "image_size": [camera.width, camera.height],
        "network_size": list(prediction.network_size),
        "seconds": prediction.seconds,
        "instances": [
            {
                "status": i.status,
                "detection_score": i.detection_score,
                "fitness": i.fitness,
                "score": i.score,
                "box_xyxy": [float(v) for v in i.box_xyxy],
                "mask_area_px": int(i.mask.sum()),
                "mask_rle": mask_to_rle(i.mask),
                "observed_points": i.observed_points,
                "rest_round": i.rest_round,
                "T_camera_model": i.T_camera_model.tolist() if i.status in POSED_STATUSES else None,
                "scale": i.scale if i.status in POSED_STATUSES else None,
                "template": i.template,
            }
            for i in prediction.instances
        ],
        "rejected": [
            {"detection_score": r.detection_score, "box_xyxy": [float(v) for v in r.box_xyxy], "extent_m": r.extent_m}
            for r in prediction.rejected
        ],
    }


def overlay_image(
    rgb: np.ndarray, camera: PinholeCamera, prediction: FramePrediction, predictor: Predictor
) -> np.ndarray:
    """(H, W, 3) uint8: each instance's mask tinted; for each pose the template's points and the object
    frame's axes (x red, y green, z blue, 5 cm) projected, with the score written beside it; each
    rejected detection's box in grey with its extent."""
    image = rgb.astype(np.float32)
    palette = [
        (31, 119, 180),
        (255, 127, 14),
        (44, 160, 44),
        (214, 39, 40),
        (148, 103, 189),
        (140, 86, 75),
        (227, 119, 194),
    ]
    for k, instance in enumerate(prediction.instances):
        colour = np.array(palette[k % len(palette)] if instance.status == "ok" else (128, 128, 128), np.float32)
        image[instance.mask] = 0.6 * image[instance.mask] + 0.4 * colour
    out = np.ascontiguousarray(image.round().clip(0, 255).astype(np.uint8))
    for r in prediction.rejected:
        x0, y0, x1, y1 = (int(round(v)) for v in r.box_xyxy)
        cv2.rectangle(out, (x0, y0), (x1, y1), (160, 160, 160), 1)
        cv2.putText(out, f"{r.extent_m:.2f} m", (x0 + 2, y0 + 12), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (160, 160, 160), 1)
    T_model_template = invert_transform(predictor.templates.T_template_model)
    for k, instance in enumerate(prediction.instances):
        if instance.status != "ok":
            continue
        colour = palette[k % len(palette)]
        points_m = predictor.templates.points_m[instance.template]
        points_model_m = instance.scale * transform_points(T_model_template, points_m)
        uv, z = project(camera, transform_points(instance.T_camera_model, points_model_m))
        for u, v in uv[z > 0].round().astype(int):
            if 0 <= u < camera.width and 0 <= v < camera.height:
                cv2.circle(out, (int(u), int(v)), 1, colour, -1)
        axes = transform_points(instance.T_camera_model, np.vstack([np.zeros(3), AXIS_LENGTH_M * np.eye(3)]))
        uv_axes, z_axes = project(camera, axes)
        if (z_axes > MIN_AXIS_DEPTH_M).all():
            origin = tuple(int(c) for c in uv_axes[0].round())
            for end, axis_colour in zip(uv_axes[1:], ((255, 0, 0), (0, 255, 0), (0, 0, 255))):
                cv2.line(out, origin, tuple(int(c) for c in end.round()), axis_colour, 2)
            cv2.putText(out, f"{instance.score:.2f}", origin, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1)
    return out


def _write_frame(
    out_dir: Path,
    name: str,
    rgb: np.ndarray,
    camera: PinholeCamera,
    prediction: FramePrediction,
    predictor: Predictor,
    sources: dict[str, str],
) -> None:
    record = {
        "frame": name,
        **sources,
        "mask_source": predictor.mask_source,
        "method": predictor.method,
        **prediction_record(prediction, camera),
    }
    write_json(out_dir / f"{name}.json", record)
    write_rgb(out_dir / f"{name}_overlay.png", overlay_image(rgb, camera, prediction, predictor))


def _estimates(prediction: FramePrediction, im_id: int) -> list[PoseEstimate]:
    return [
        PoseEstimate(0, im_id, CLASS_OBJ_ID, i.score, i.T_camera_model, prediction.seconds["total"], i.scale)
        for i in prediction.poses
    ]


def predict_frame_files(
    predictor: Predictor, rgb_path: Path, depth_path: Path, camera_path: Path, out_dir: Path
) -> FramePrediction:
    """Predict one frame from its files (RGB PNG/JPEG; depth a uint16 millimetre PNG registered to it;
    intrinsics as :func:`read_camera`); writes ``out_dir/{frame.json, frame_overlay.png, poses.csv}``."""
    rgb, depth_m, camera = read_rgb(rgb_path), read_depth_m(depth_path), read_camera(camera_path)
    if depth_m.shape != rgb.shape[:2]:
        raise DataFileError(
            depth_path,
            f"expected depth of the RGB image's size {rgb.shape[1]}x{rgb.shape[0]}, got {depth_m.shape[1]}x{depth_m.shape[0]}",
        )
    if (camera.width, camera.height) != (rgb.shape[1], rgb.shape[0]):
        raise DataFileError(
            camera_path,
            f"intrinsics for {camera.width}x{camera.height}, but {rgb_path} is {rgb.shape[1]}x{rgb.shape[0]}",
        )
    prediction = predictor.predict_frame(rgb, depth_m, camera)
    with PartialFolder(out_dir) as tmp:
        _write_frame(tmp, "frame", rgb, camera, prediction, predictor, {"rgb": str(rgb_path), "depth": str(depth_path)})
        write_bop_results(tmp / "poses.csv", _estimates(prediction, 0))
    return prediction


def predict_scene(predictor: Predictor, scene_dir: Path, out_dir: Path) -> dict[int, FramePrediction]:
    """Predict every frame of a DON-layout scene (sensor depth, its ``camera_info.yaml``); writes
    ``out_dir/{NNNNNN.json, NNNNNN_overlay.png}`` per frame and ``poses.csv`` (scene_id 0, im_id = the
    frame index)."""
    scene = read_don_scene(scene_dir)
    predictions, estimates = {}, []
    with PartialFolder(out_dir) as tmp:
        for index in tqdm(scene.frames, desc="predict", unit="frame"):
            frame = scene.frames[index]
            rgb, depth_m = scene.rgb(index), scene.depth_m(index, prefer_rendered=False)
            if depth_m.shape != rgb.shape[:2] or depth_m.shape != (scene.camera.height, scene.camera.width):
                raise DataFileError(
                    frame.depth_path,
                    f"expected {scene.camera.width}x{scene.camera.height} (camera_info.yaml) like its RGB image, got {depth_m.shape[1]}x{depth_m.shape[0]}",
                )
            prediction = predictor.predict_frame(rgb, depth_m, scene.camera, seed=index)
            _write_frame(
                tmp,
                f"{index:06d}",
                rgb,
                scene.camera,
                prediction,
                predictor,
                {"rgb": str(frame.rgb_path), "depth": str(frame.depth_path)},
            )
            predictions[index] = prediction
            estimates += _estimates(prediction, index)
        write_bop_results(tmp / "poses.csv", estimates)
    return predictions
