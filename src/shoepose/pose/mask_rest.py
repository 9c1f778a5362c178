"""The rest of a mask: the pixels a registered pose leaves unexplained, registered again.

A mask may hold more than one shoe. The demo's Mask R-CNN often gives touching shoes one mask: of
its 257 detections on the validation clutter scenes, 74 cover more than half of two shoes. One
registration places the template on one of them and the other shoe is lost. So, after each
registration, the mask's pixels whose points lie farther than ``cfg.mask_rest.distance_m`` from
the template at the registered pose are the mask's rest; when the rest's observation keeps at least
``cfg.mask_rest.min_fraction`` of the first observation's points it is registered too, and its rest
after it, for at most ``cfg.mask_rest.rounds`` rounds (0: one registration per mask, as before).

Conventions: the OpenCV camera frame and metres (:mod:`shoepose.geometry.camera`); depth is z-depth
in metres, 0 or NaN where the sensor gave none; masks are (H, W) bool.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from shoepose.config import RegistrationConfig
from shoepose.geometry.camera import PinholeCamera, depth_to_points
from shoepose.pose.observation import Observation
from shoepose.pose.registration import RegistrationResult, Template, register_templates, subsample_template
from shoepose.pose.turn_check import DepthView, estimate_score


@dataclass(frozen=True)
class MaskRegistration:
    """One registration of a mask or of its rest.

    mask: (H, W) bool, the pixels observed. result: the registration (pose ``T_camera_template``).
    score: what the estimate is ranked by (:func:`~shoepose.pose.turn_check.estimate_score`; the
    result's fitness when it is not "ok"). observed_points: points of the observation. seconds: the
    observation (for the rest) and the registration. round: 0 for the mask itself, k for its k-th
    rest. template: the index of the template the pose is of
    (:func:`~shoepose.pose.registration.register_templates`).
    """

    mask: np.ndarray
    result: RegistrationResult
    score: float
    observed_points: int
    seconds: float
    round: int
    template: int


def unexplained_mask(
    camera: PinholeCamera,
    depth_m: np.ndarray,
    mask: np.ndarray,
    template_points_camera_m: np.ndarray,
    distance_m: float,
) -> np.ndarray:
    """(H, W) bool: the pixels of ``mask`` with valid ``depth_m`` (H, W) whose camera-frame point is
    farther than ``distance_m`` from every one of ``template_points_camera_m`` (M, 3), the template
    posed in the camera frame."""
    if np.ndim(template_points_camera_m) != 2 or np.shape(template_points_camera_m)[1] != 3:
        raise ValueError(f"template_points_camera_m: expected shape (M, 3), got {np.shape(template_points_camera_m)}")
    if distance_m <= 0:
        raise ValueError(f"distance_m: expected a distance > 0, got {distance_m}")
    points_camera_m, uv = depth_to_points(camera, depth_m, np.asarray(mask, bool))
    distances = cKDTree(template_points_camera_m).query(points_camera_m)[0]  # inf without template points
    far = uv[distances > distance_m]
    rest = np.zeros((camera.height, camera.width), dtype=bool)
    rest[far[:, 1], far[:, 0]] = True
    return rest


def register_mask(
    method: str,
    templates: Sequence[Template],
    templates_points_m: Sequence[np.ndarray],
    mask: np.ndarray,
    observation: Observation,
    observe_mask: Callable[[np.ndarray], Observation],
    camera: PinholeCamera,
    depth_m: np.ndarray,
    cfg: RegistrationConfig,
    rng: np.random.Generator,
    view: DepthView | None = None,
) -> list[MaskRegistration]:
    """The registration of ``observation`` (of ``mask``) and of its rests (module docstring).

    ``templates`` are what is registered (:func:`~shoepose.pose.registration.register_templates`);
    ``templates_points_m``, each one's points (M_k, 3) in the template frame (the whole template,
    denser than the registered subsample), decide which pixels a pose of that template explains.
    ``observe_mask(mask)`` gives the observation of a rest (its descriptors too). ``depth_m`` is the
    depth the masks are observed in; ``view``, the frame's own depth for the turn check of every
    registration (:func:`~shoepose.pose.registration.register`) and for each one's score, taken over
    the registered (subsampled) template's vertices. The first entry is always the mask's own
    registration, whatever its status; a rest is registered only after an "ok" pose.
    """

    def score(result: RegistrationResult, index: int) -> float:
        if result.status != "ok":
            return result.fitness
        registered = subsample_template(templates[index], cfg.template_points)
        posed = result.posed_points_camera_m(registered.points_m, registered.centre_m)
        return estimate_score(posed, result.fitness, view, cfg)

    start = time.perf_counter()
    result, index = register_templates(method, templates, observation, cfg, rng=rng, view=view)
    out = [
        MaskRegistration(
            mask, result, score(result, index), len(observation.points_camera_m), time.perf_counter() - start, 0, index
        )
    ]
    first_points = len(observation.points_camera_m)
    for round_ in range(1, cfg.mask_rest.rounds + 1):
        if out[-1].result.status != "ok":
            break
        start = time.perf_counter()
        last = out[-1]
        posed = last.result.posed_points_camera_m(templates_points_m[last.template], templates[last.template].centre_m)
        mask = unexplained_mask(camera, depth_m, mask, posed, cfg.mask_rest.distance_m)
        rest = observe_mask(mask)
        if rest.status != "ok" or len(rest.points_camera_m) < cfg.mask_rest.min_fraction * first_points:
            break
        result, index = register_templates(method, templates, rest, cfg, rng=rng, view=view)
        out.append(
            MaskRegistration(
                mask,
                result,
                score(result, index),
                len(rest.points_camera_m),
                time.perf_counter() - start,
                round_,
                index,
            )
        )
    return out
