"""One interface for every registration method: the template, the result, and :func:`register`.

Conventions: the template lives in the template frame (the class template of
:mod:`shoepose.fusion`), the observation in the OpenCV camera frame, metres; a pose is
``T_camera_template`` (4, 4), mapping template points into the camera frame.

Methods (``METHODS``): ``"feature_icp"`` (:mod:`shoepose.pose.feature_icp`, the report's baseline)
and ``"multilink"`` (:mod:`shoepose.pose.multilink`), each followed by a local geometric refinement
(:mod:`shoepose.pose.refine`: point-to-plane ICP or geometric FilterReg) when ``cfg.refine.enabled``.
With ``cfg.multilink.scale_min < cfg.multilink.scale_max`` multi-link also fits the template's size
(:mod:`shoepose.pose.multilink`, "Scale"), and so does geometric FilterReg refinement, after
either method; feature ICP and ICP refinement keep the size they start from. Multi-link may keep
several hypotheses (``cfg.hypotheses.kept``): each is refined, and the one of best view score
(:func:`~shoepose.pose.turn_check.view_score`) is returned given the frame's depth (a
:class:`~shoepose.pose.turn_check.DepthView`), the one of best fitness without it. A pose from
which geometric FilterReg's kernel reaches no observation point is dropped; with none left the
status is ``"no_correspondences"``. Given the frame's depth and ``cfg.turn_check.turns`` other
than ``"none"``, a global registration then returns that pose or one of its turns, the one of best
view score (:mod:`shoepose.pose.turn_check`).

Several templates of the class (the extra templates of ``fuse_template.extra_scenes``, each given
in the first one's template frame): :func:`register_templates` registers each as :func:`register`
does when ``cfg.extra_templates`` and keeps the pose of best view score.

Fitness, the same for every method (:mod:`shoepose.pose.fitness`): the fraction of the
(subsampled) template's vertices within ``cfg.score.inlier_distance_m`` of an observation point at the
returned pose. The BOP score starts from it (:func:`shoepose.pose.turn_check.estimate_score`).

Statuses (``STATUSES``): ``"ok"``; ``"too_few_points"`` (the observation's own status, or fewer
than 3 points); ``"no_correspondences"`` (multi-link found no template vertex linked to the
observation). A result that is not "ok" has a NaN pose and fitness 0.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from shoepose.config import RegistrationConfig
from shoepose.geometry.transforms import scale_about, transform_points
from shoepose.pose.feature_icp import feature_icp
from shoepose.pose.fitness import fitness, observation_tree
from shoepose.pose.multilink import NoCorrespondences, multilink
from shoepose.pose.observation import Observation
from shoepose.pose.refine import refine
from shoepose.pose.turn_check import DepthView, check_turns, view_score

METHODS = ("feature_icp", "multilink")
STATUSES = ("ok", "too_few_points", "no_correspondences")


@dataclass(frozen=True)
class Template:
    """The class template, in the template frame (stored as float64).

    points_m: (M, 3) metres. normals: (M, 3) unit vectors pointing out of the object (culling relies
    on it). descriptors: (M, D), the descriptor of each vertex. centre_m: (3,) metres, the point a
    registration's scale is about (the class frame's origin; None: the points' centroid).
    """

    points_m: np.ndarray
    normals: np.ndarray
    descriptors: np.ndarray
    centre_m: np.ndarray | None = None

    def __post_init__(self) -> None:
        for name in ("points_m", "normals", "descriptors"):
            object.__setattr__(self, name, np.asarray(getattr(self, name), dtype=np.float64))
        centre = self.points_m.mean(axis=0) if self.centre_m is None else np.asarray(self.centre_m, dtype=np.float64)
        if centre.shape != (3,):
            raise ValueError(f"centre_m: expected shape (3,), got {centre.shape}")
        object.__setattr__(self, "centre_m", centre)
        m = len(self.points_m)
        if self.points_m.ndim != 2 or self.points_m.shape[1] != 3 or m < 3:
            raise ValueError(f"points_m: expected shape (M, 3) with M >= 3, got {self.points_m.shape}")
        if self.normals.shape != (m, 3):
            raise ValueError(f"normals: expected shape ({m}, 3) to match points_m, got {self.normals.shape}")
        if self.descriptors.ndim != 2 or len(self.descriptors) != m:
            raise ValueError(f"descriptors: expected shape ({m}, D) to match points_m, got {self.descriptors.shape}")


@dataclass(frozen=True)
class RegistrationResult:
    """What :func:`register` returns.

    T_camera_template: (4, 4) float64 (NaN when status is not "ok"), the pose of the template scaled
    by ``scale`` about its ``centre_m`` c: template point v is at ``T_camera_template @ (c + scale (v
    - c))`` (:meth:`posed_points_camera_m`). scale: 1 when held rigid, NaN when not "ok". fitness:
    in [0, 1] (module docstring), of the scaled template. iterations: Gauss-Newton (feature ICP) or
    EM (multi-link, along the returned pose's hypothesis) iterations; refinement's are not counted
    (Open3D does not report them). seconds: wall time of the whole :func:`register` call. status:
    one of ``STATUSES``.
    """

    T_camera_template: np.ndarray
    fitness: float
    iterations: int
    seconds: float
    status: str
    scale: float

    def posed_points_camera_m(self, template_points_m: np.ndarray, centre_m: np.ndarray) -> np.ndarray:
        """Template-frame points (M, 3) metres at this result's scale about ``centre_m`` (3,) and pose."""
        return transform_points(self.T_camera_template, scale_about(template_points_m, centre_m, self.scale))


def subsample_template(template: Template, num_points: int) -> Template:
    """The template reduced to ``num_points`` vertices by farthest-point sampling (Open3D, from vertex
    0, so deterministic); the template itself when it has no more than that."""
    if num_points < 3:
        raise ValueError(f"num_points: expected at least 3, got {num_points}")
    if len(template.points_m) <= num_points:
        return template
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template.points_m))
    kept = cloud.farthest_point_down_sample(num_points)
    index = cKDTree(template.points_m).query(np.asarray(kept.points))[1]
    return Template(template.points_m[index], template.normals[index], template.descriptors[index], template.centre_m)


def _failed(status: str, start: float) -> RegistrationResult:
    return RegistrationResult(np.full((4, 4), np.nan), 0.0, 0, time.perf_counter() - start, status, np.nan)


def register(
    method: str,
    template: Template,
    observation: Observation,
    cfg: RegistrationConfig,
    T_init: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    view: DepthView | None = None,
) -> RegistrationResult:
    """Register ``template`` to ``observation`` with ``method`` (one of ``METHODS``), then refine when
    ``cfg.refine.enabled``; of several kept poses, the one of best view score given ``view`` (best
    fitness without it).

    ``T_init`` (4, 4) ``T_camera_template``: start there (local registration); None: global
    registration from the descriptors alone. ``rng`` draws multi-link's hypotheses (default:
    ``numpy.random.default_rng(cfg.seed)``). ``view``: the frame the observation came from; with it
    a global registration runs the turn check of ``cfg.turn_check.turns`` (:func:`check_turns`) and
    returns its pick. A template with more than ``cfg.template_points``
    vertices is subsampled inside the call (and inside its time): pass one from
    :func:`subsample_template` to keep that out of every call.
    """
    start = time.perf_counter()
    if method not in METHODS:
        raise ValueError(f"method: expected one of {', '.join(METHODS)}, got {method!r}")
    if observation.descriptors.shape[1] != template.descriptors.shape[1]:
        raise ValueError(
            f"observation.descriptors: expected shape (N, {template.descriptors.shape[1]}) to match "
            f"template.descriptors, got {observation.descriptors.shape}"
        )
    if T_init is not None and np.shape(T_init) != (4, 4):
        raise ValueError(f"T_init: expected shape (4, 4), got {np.shape(T_init)}")
    if observation.status != "ok" or len(observation.points_camera_m) < 3:
        return _failed("too_few_points", start)
    template = subsample_template(template, cfg.template_points)
    points_camera_m = observation.points_camera_m
    if method == "feature_icp":
        poses = [(*feature_icp(
            template.points_m, template.descriptors, points_camera_m, observation.descriptors,
            T_init, cfg.feature_icp_iterations, cfg.tolerance,
        ), 1.0)]  # fmt: skip
    else:
        try:
            poses = multilink(
                template.points_m, template.normals, template.descriptors, points_camera_m, observation.descriptors,
                None if T_init is None else np.asarray(T_init)[None], cfg,
                np.random.default_rng(cfg.seed) if rng is None else rng, template.centre_m,
            )  # fmt: skip
        except NoCorrespondences:
            return _failed("no_correspondences", start)
        poses = [pose for pose in poses if pose is not None]  # a local start that lost every link
    if cfg.refine.enabled:
        refined = refine(
            template.points_m, template.normals, template.centre_m, points_camera_m, observation.normals_camera,
            [(T, scale) for T, _, scale in poses], cfg,
        )  # fmt: skip
        poses = [  # a pose from which FilterReg's kernel reaches no observation point is dropped
            (pose[0], iterations, pose[1]) for pose, (_, iterations, _) in zip(refined, poses) if pose is not None
        ]
    if not poses:
        return _failed("no_correspondences", start)
    tree = observation_tree(points_camera_m)

    def fitness_of(T: np.ndarray, scale: float) -> float:
        return fitness(scale_about(template.points_m, template.centre_m, scale), T, tree, cfg.score.inlier_distance_m)

    def view_score_of(T: np.ndarray, scale: float) -> float:
        posed = transform_points(T, scale_about(template.points_m, template.centre_m, scale))
        return view_score(posed, template.descriptors, observation, view, cfg)

    rank = fitness_of if view is None else view_score_of
    best = int(np.argmax([rank(T, scale) for T, _, scale in poses])) if len(poses) > 1 else 0
    T, iterations, scale = poses[best]
    score = fitness_of(T, scale)
    if view is not None and T_init is None and cfg.turn_check.turns != "none":
        T, scale = check_turns(
            template.points_m,
            template.normals,
            template.descriptors,
            template.centre_m,
            observation,
            view,
            T,
            scale,
            cfg,
        )
        score = fitness_of(T, scale)
    return RegistrationResult(T, score, iterations, time.perf_counter() - start, "ok", scale)


def register_templates(
    method: str,
    templates: Sequence[Template],
    observation: Observation,
    cfg: RegistrationConfig,
    T_init: np.ndarray | None = None,
    rng: np.random.Generator | None = None,
    view: DepthView | None = None,
) -> tuple[RegistrationResult, int]:
    """(result, index): :func:`register` of ``templates[0]``, or with ``cfg.extra_templates`` of each
    of ``templates`` (all in one template frame, as a pose of one applies to all), the one of best
    :func:`~shoepose.pose.turn_check.view_score` given ``view`` (best fitness without it) and its
    index. A failed registration is never picked over an "ok" one; with every one failed, the
    first's. ``seconds`` is the whole call's."""
    start = time.perf_counter()
    if not len(templates):
        raise ValueError("templates: expected at least one template, got none")
    tried = [subsample_template(t, cfg.template_points) for t in (templates if cfg.extra_templates else templates[:1])]
    results = [register(method, t, observation, cfg, T_init, rng, view) for t in tried]

    def score(result: RegistrationResult, template: Template) -> float:
        if result.status != "ok":
            return -np.inf
        if view is None:
            return result.fitness
        posed = result.posed_points_camera_m(template.points_m, template.centre_m)
        return view_score(posed, template.descriptors, observation, view, cfg)

    scores = [score(r, t) for r, t in zip(results, tried)]
    best = int(np.argmax(scores)) if np.isfinite(max(scores)) else 0
    return replace(results[best], seconds=time.perf_counter() - start), best
