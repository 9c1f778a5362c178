"""The turn check: a registered pose against its turns, judged by what the camera sees.

A template of one shoe registered to another shoe by descriptors that do not quite hold across
shoes often ends turned the wrong way round: heel and toe swapped, upside down, or laid on its side
with its ends swapped (on the validation scenes with true masks, 26 of DON's 51 failures were
turned by 170-180 degrees). Geometric fitness (template vertices near the observation) cannot tell
these apart: the other shoe's shape fits the template's either way about as well, and the wrong
pose often fits better. The depth image can. A depth reading d at a pixel says that the ray through
it is empty up to d, so a template point that projects there at a depth z < d - margin sits in
space the camera sees through: a pose turned the wrong way sticks out of the shoe's outline over
the table, or over the shoe behind it.

So the pose a registration returns is also tried turned by each rotation of ``cfg.turn_check.turns``
about the template's principal axes (:func:`shoepose.pose.hypotheses.principal_turns`), each turned
pose refined as the registration's own are (``cfg.refine``), and the one with the best view score
wins (the weights of ``cfg.turn_check``):

    view score = coverage - free_space_weight * free-space fraction + agreement_weight * agreement

With more turns than ``cfg.turn_check.kept`` and ``cfg.turn_check.screen_iterations`` > 0, the
turns are screened first: each refined for that many iterations only, and the ``kept`` of best
view score then refined in full from where that left them. A wrong turn does not converge:
it drifts on for every iteration of its budget (the 23 of the rotation group ran 29 of 30 on
average on Table III's views), so refining every turn in full cost two fifths of a DON registration.

- coverage: the fraction of observation points within ``cfg.score.inlier_distance_m`` of a posed
  template point (how much of what was seen the pose explains);
- free-space fraction: the fraction of posed template points that project into the image at a
  depth reading farther than theirs by more than ``cfg.score.free_space_margin_m``;
- agreement: coverage weighted by the descriptors, each covered observation point counting
  exp(-|d - d_v|^2 / (2 sigma^2)) instead of 1, d its descriptor, d_v that of the posed template
  vertex nearest it and sigma ``cfg.multilink.sigma_descriptor``. Geometry cannot tell a shoe from itself turned where the turned
  shape fits the outline as well; the descriptors, whose object-coordinate channels follow the
  shoe's length, can say which end is which.

Conventions: the OpenCV camera frame and metres (:mod:`shoepose.geometry.camera`), poses
``T_camera_template`` (4, 4); depth is z-depth in metres, 0 or NaN where the sensor gave none.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from scipy.spatial import cKDTree

from shoepose.config import RegistrationConfig
from shoepose.geometry.camera import PinholeCamera, project_to_pixels
from shoepose.geometry.transforms import scale_about, transform_points
from shoepose.pose.hypotheses import principal_turns
from shoepose.pose.observation import Observation
from shoepose.pose.refine import refine


@dataclass(frozen=True)
class DepthView:
    """The frame a registration's observation came from: its ``camera`` and its whole ``depth_m``
    (H, W) metres, as the sensor gave it (the table included: it shows where a shoe is not)."""

    camera: PinholeCamera
    depth_m: np.ndarray

    def __post_init__(self) -> None:
        shape = (self.camera.height, self.camera.width)
        if np.shape(self.depth_m) != shape:
            raise ValueError(f"depth_m: expected shape {shape} to match the camera, got {np.shape(self.depth_m)}")


def free_space_fraction(points_camera_m: np.ndarray, view: DepthView, margin_m: float) -> float:
    """The fraction of ``points_camera_m`` (M, 3) lying in front of the depth reading at their pixel
    by more than ``margin_m``; a point outside the image, behind the camera or on a pixel without a
    reading is not counted as one."""
    points_camera_m = np.asarray(points_camera_m, dtype=np.float64)
    if points_camera_m.ndim != 2 or points_camera_m.shape[1] != 3 or not len(points_camera_m):
        raise ValueError(f"points_camera_m: expected shape (M, 3) with M >= 1, got {points_camera_m.shape}")
    pixels, z, inside = project_to_pixels(view.camera, points_camera_m)
    seen_m = np.asarray(view.depth_m, dtype=np.float64)[pixels[inside, 1], pixels[inside, 0]]
    with np.errstate(invalid="ignore"):
        violations = np.isfinite(seen_m) & (seen_m > 0) & (seen_m > z[inside] + margin_m)
    return float(violations.sum() / len(points_camera_m))


def _nearest_vertex(
    points_camera_m: np.ndarray, observation_points_camera_m: np.ndarray, distance_m: float
) -> tuple[np.ndarray, np.ndarray]:
    """(near (N,) bool, index (N,) int): for each observation point (N, 3), whether a posed template
    point (M, 3) lies within ``distance_m`` of it, and which one is nearest (meaningful where near)."""
    distances, index = cKDTree(points_camera_m).query(observation_points_camera_m, distance_upper_bound=distance_m)
    return np.isfinite(distances), index


def coverage(points_camera_m: np.ndarray, observation_points_camera_m: np.ndarray, distance_m: float) -> float:
    """The fraction of ``observation_points_camera_m`` (N, 3) within ``distance_m`` of one of the
    posed template's ``points_camera_m`` (M, 3); 0 without observation points."""
    if not len(observation_points_camera_m):
        return 0.0
    return float(np.mean(_nearest_vertex(points_camera_m, observation_points_camera_m, distance_m)[0]))


def descriptor_agreement(
    points_camera_m: np.ndarray,
    descriptors_template: np.ndarray,
    observation: Observation,
    distance_m: float,
    sigma_descriptor: float,
) -> float:
    """The agreement (module docstring) of the posed template's vertices (M, 3) metres, with their
    descriptors (M, D), and ``observation``: the mean over its N points of exp(-|d - d_v|^2 /
    (2 ``sigma_descriptor``^2)) for a point within ``distance_m`` of its nearest vertex v, 0 for the
    others and for a point whose descriptor is NaN; 0 without observation points."""
    _check_template_descriptors(points_camera_m, descriptors_template, observation)
    if not len(observation.points_camera_m):
        return 0.0
    near, index = _nearest_vertex(points_camera_m, observation.points_camera_m, distance_m)
    return _agreement(near, index, descriptors_template, observation, sigma_descriptor)


def _check_template_descriptors(
    points_camera_m: np.ndarray, descriptors_template: np.ndarray, observation: Observation
) -> None:
    expected = (len(points_camera_m), observation.descriptors.shape[1])
    if np.shape(descriptors_template) != expected:
        raise ValueError(
            f"descriptors_template: expected shape {expected} to match the template points and the "
            f"observation's descriptors, got {np.shape(descriptors_template)}"
        )


def _agreement(
    near: np.ndarray,
    index: np.ndarray,
    descriptors_template: np.ndarray,
    observation: Observation,
    sigma_descriptor: float,
) -> float:
    """:func:`descriptor_agreement` from :func:`_nearest_vertex`'s ``near`` and ``index`` (N,)."""
    difference = observation.descriptors[near] - descriptors_template[index[near]]
    weights = np.exp(-np.sum(difference * difference, axis=1) / (2.0 * sigma_descriptor**2))
    return float(np.nansum(weights) / len(observation.points_camera_m))


def view_score(
    points_camera_m: np.ndarray,
    descriptors_template: np.ndarray,
    observation: Observation,
    view: DepthView,
    cfg: RegistrationConfig,
) -> float:
    """coverage - ``cfg.turn_check.free_space_weight`` x free-space fraction + ``cfg.turn_check.agreement_weight``
    x agreement (with ``cfg.multilink.sigma_descriptor``) of the posed template (M, 3) and its descriptors
    (M, D) (module docstring). Coverage and agreement share one nearest-vertex search."""
    if cfg.turn_check.agreement_weight:
        _check_template_descriptors(points_camera_m, descriptors_template, observation)
    explained = agreement = 0.0
    if len(observation.points_camera_m):
        near, index = _nearest_vertex(points_camera_m, observation.points_camera_m, cfg.score.inlier_distance_m)
        explained = float(np.mean(near))
        if cfg.turn_check.agreement_weight:
            agreement = _agreement(near, index, descriptors_template, observation, cfg.multilink.sigma_descriptor)
    free = free_space_fraction(points_camera_m, view, cfg.score.free_space_margin_m)
    score = explained - cfg.turn_check.free_space_weight * free
    if cfg.turn_check.agreement_weight:
        score += cfg.turn_check.agreement_weight * agreement
    return score


def estimate_score(
    points_camera_m: np.ndarray, fitness: float, view: DepthView | None, cfg: RegistrationConfig
) -> float:
    """The score an estimate is ranked by (the BOP score): the registration's ``fitness`` less
    ``cfg.score.free_space_weight`` x the free-space fraction of the posed template (M, 3) in ``view``;
    ``fitness`` itself without the frame's depth (``view`` None) or at weight 0. Fitness alone
    cannot tell a pose that sticks out of the shoe over the table from one that does not, and the
    image's n best-scoring estimates are the ones BOP counts."""
    if view is None or cfg.score.free_space_weight == 0:
        return float(fitness)
    free = free_space_fraction(points_camera_m, view, cfg.score.free_space_margin_m)
    return float(fitness) - cfg.score.free_space_weight * free


def check_turns(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    descriptors_template: np.ndarray,
    centre_template_m: np.ndarray,
    observation: Observation,
    view: DepthView,
    T_camera_template: np.ndarray,
    scale: float,
    cfg: RegistrationConfig,
) -> tuple[np.ndarray, float]:
    """(T_camera_template (4, 4), scale): of the pose ``T_camera_template`` with the template's
    ``scale`` and of each of its turns by ``cfg.turn_check.turns``'s rotations (refined when
    ``cfg.refine.enabled``, after screening as the module docstring says), the one of best :func:`view_score`.

    Template vertices (M, 3) metres with outward unit normals (M, 3) and descriptors (M, D), scaled
    about ``centre_template_m`` (3,). A turned pose whose refinement reaches no observation point is
    skipped; a tie goes to the pose itself.
    """
    turns = principal_turns(points_template_m, cfg.turn_check.turns)[1:]  # the first is the identity: the pose itself
    T_camera_template = np.asarray(T_camera_template, dtype=np.float64)
    turned = [(T_camera_template @ turn, scale) for turn in turns]

    def score(pose: tuple[np.ndarray, float]) -> float:
        T, s = pose
        posed = transform_points(T, scale_about(points_template_m, centre_template_m, s))
        return view_score(posed, descriptors_template, observation, view, cfg)

    def refined(poses: list[tuple[np.ndarray, float]], settings: RegistrationConfig) -> list[tuple[np.ndarray, float]]:
        return [pose for pose in refine(
            points_template_m, normals_template, centre_template_m, observation.points_camera_m,
            observation.normals_camera, poses, settings,
        ) if pose is not None]  # fmt: skip

    if cfg.refine.enabled:
        if cfg.turn_check.screen_iterations and len(turned) > cfg.turn_check.kept:
            screening = replace(cfg, refine=replace(cfg.refine, iterations=cfg.turn_check.screen_iterations))
            screened = refined(turned, screening)
            order = np.argsort([-score(pose) for pose in screened], kind="stable")
            turned = [screened[i] for i in order[: cfg.turn_check.kept]]
        turned = refined(turned, cfg)
    candidates = [(T_camera_template, scale)] + turned
    return candidates[int(np.argmax([score(pose) for pose in candidates]))]
