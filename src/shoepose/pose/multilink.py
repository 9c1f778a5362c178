"""Multi-link registration: each template vertex pulled towards a Gaussian-weighted mean of observation points.

The report's eqs. (2)-(3), solved as FilterReg (Gao and Tedrake, CVPR 2019) solves a Gaussian
mixture registration: EM whose E-step is a Gaussian filter against CPD's uniform outliers (Myronenko
and Song, 2010; :mod:`shoepose.pose.kernel_sums`, :mod:`shoepose.pose.e_step`) and whose M-step is a
weighted rigid fit (:mod:`shoepose.pose.m_step`). This module runs the EM (:func:`_em`, many runs side
by side) and registers (:func:`multilink`): locally, or from the hypotheses of
:mod:`shoepose.pose.hypotheses`.

Conventions: template vertex ``v_i`` (M, 3) in the template frame with outward normal ``n_i`` and
descriptor ``g_i`` (M, D); observation point ``u_j`` (N, 3) in the camera frame (camera at the
origin) with descriptor ``f_j`` (N, D); metres, descriptor units. The pose is ``T_camera_template``
(4, 4); ``p_i = T v_i``. Pose updates are left perturbations ``T <- exp(xi) @ T``.

Scale. The shoes of a class differ in size: with ``cfg.multilink.scale_min < scale_max`` the template's size is a
seventh unknown, vertex i at ``p_i = T (c + s (v_i - c))``, scaled by ``s`` about ``c`` (the class
frame's origin: :attr:`shoepose.pose.registration.Template.centre_m`). The point-to-plane M-step's
Gauss-Newton step also solves for ``d log s`` (its Jacobian column is ``p_i - T c``), the result
clipped to [``scale_min``, ``scale_max``]; the Kabsch M-step keeps ``s`` fixed. The hypotheses' short
runs keep ``s = 1`` (from a wide kernel a free scale shrinks the template into the middle of the
observation); the kept ones' convergence and geometric refinement estimate it.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shoepose.config import RegistrationConfig
from shoepose.geometry.transforms import invert_transform
from shoepose.geometry.twist import transform_to_twist, twist_to_transform
from shoepose.pose.e_step import Problem, descriptor_e_step, make_problem, posed_e_step, targets_and_weights, unlinked
from shoepose.pose.hypotheses import hypothesis_scores, minimal_set_poses, principal_turns
from shoepose.pose.kernel_sums import KernelSums
from shoepose.pose.m_step import point_to_plane_step, variance_m2, weighted_kabsch
from shoepose.pose.observation import voxel_average


class NoCorrespondences(Exception):
    """Every template vertex is an outlier: the kernel sums vanish against the outlier weight."""


def _posed(problem: Problem, T: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For K poses (K, 4, 4) of the template at scales (K,): its vertices scaled about its centre, in the
    template frame (K, M, 3), the same posed in the camera frame (K, M, 3), and their normals rotated (K, M, 3)."""
    centre = problem.centre_template_m
    scaled = centre + scale[:, None, None] * (problem.points_template_m - centre)
    R_transposed = np.swapaxes(T[:, :3, :3], 1, 2)
    return scaled, scaled @ R_transposed + T[:, None, :3, 3], problem.normals_template @ R_transposed


class _Runs(NamedTuple):
    """P EM runs: poses (P, 4, 4), sigmas (P,) metres, template scales (P,), iterations run (P,) and
    which lost every link (P,) bool (those runs' other entries are where they stood)."""

    T: np.ndarray
    sigma_m: np.ndarray
    scale: np.ndarray
    iterations: np.ndarray
    lost: np.ndarray


def _em(
    problem: Problem,
    T: np.ndarray,
    sigma_m: np.ndarray,
    iterations: int | np.ndarray,
    cfg: RegistrationConfig,
    scale: np.ndarray,
    estimate_scale: bool = True,
) -> _Runs:
    """EM runs from P poses ``T`` (P, 4, 4), each with its ``sigma_m`` (P,), iteration budget
    (``iterations``, one for all or (P,)) and template ``scale`` (P,), side by side: each iteration
    does one E-step for every run still going (:func:`posed_e_step`) and each run's own M-step.

    The scale is an unknown (kept within [``cfg.multilink.scale_min``, ``cfg.multilink.scale_max``]) when
    ``estimate_scale`` and the range is not empty, else fixed. A run stops when both its update's
    norm (the twist and the change of log scale) and its change of sigma (metres) are below
    ``cfg.tolerance``, when its budget is spent, or when it loses every link (:attr:`_Runs.lost`).

    Each run goes exactly as it would alone (tests/test_registration.py, to 1e-9): the hypotheses'
    short runs, the kept ones' convergence and the refinements of :mod:`shoepose.pose.refine` share
    one truncated E-step an iteration, each vertex at its own run's kernel, and one batched M-step.
    """
    estimate_scale = estimate_scale and cfg.multilink.scale_min < cfg.multilink.scale_max
    T, sigma_m, scale = (np.array(values, dtype=np.float64) for values in (T, sigma_m, scale))
    budget = np.broadcast_to(iterations, (len(T),))
    done, lost = np.zeros(len(T), dtype=int), np.zeros(len(T), dtype=bool)
    going = np.flatnonzero(budget > 0)
    scaled, posed, normals = _posed(problem, T[going], scale[going])  # the runs still going, as they stand
    while len(going):
        sums, c = posed_e_step(problem, posed, normals, sigma_m[going], cfg)
        targets, weights = targets_and_weights(sums, c)
        no_links = unlinked(weights)
        lost[going[no_links]] = True
        if no_links.any():
            keep = ~no_links
            going, scaled, posed, normals = going[keep], scaled[keep], posed[keep], normals[keep]
            targets, weights, c = targets[keep], weights[keep], c[keep]
            sums = KernelSums(*(m[keep] for m in sums))
            if not len(going):
                break
        T_old, scale_old = T[going], scale[going]
        scale_new = scale_old
        if cfg.multilink.point_to_plane:
            lever = None
            if estimate_scale:
                lever = (scaled - problem.centre_template_m) @ np.swapaxes(T_old[:, :3, :3], 1, 2)
            step = point_to_plane_step(posed, normals, targets, weights, cfg.multilink.point_to_point_weight, lever)
            T_new = twist_to_transform(step[:, :6]) @ T_old
            if estimate_scale:
                scale_new = np.clip(scale_old * np.exp(step[:, 6]), cfg.multilink.scale_min, cfg.multilink.scale_max)
            twist_norm = np.linalg.norm(step[:, :6], axis=1)
        else:
            T_new = weighted_kabsch(scaled, targets, weights)
            twist_norm = np.array([
                np.linalg.norm(transform_to_twist(new @ invert_transform(old))) for new, old in zip(T_new, T_old)
            ])  # fmt: skip
        change = np.hypot(twist_norm, np.log(scale_new / scale_old))
        scaled, posed, normals = _posed(problem, T_new, scale_new)
        sigma_new = np.maximum(np.sqrt(variance_m2(posed, sums, c)), cfg.multilink.sigma_min_m)
        converged = (change < cfg.tolerance) & (np.abs(sigma_new - sigma_m[going]) < cfg.tolerance)
        T[going], sigma_m[going], scale[going] = T_new, sigma_new, scale_new
        done[going] += 1
        still = ~converged & (done[going] < budget[going])
        going, scaled, posed, normals = going[still], scaled[still], posed[still], normals[still]
    return _Runs(T, sigma_m, scale, done, lost)


def multilink(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    T_init: np.ndarray | None,
    cfg: RegistrationConfig,
    rng: np.random.Generator,
    centre_template_m: np.ndarray | None = None,
    scale_init: np.ndarray | None = None,
) -> list[tuple[np.ndarray, int, float] | None]:
    """Poses ``T_camera_template`` (4, 4) by multi-link EM, each with the EM iterations on its path and
    the template's scale about ``centre_template_m`` (3,; None: the vertices' centroid).

    Template vertices (M, 3) metres, outward unit normals (M, 3), descriptors (M, D); observation
    points (N, 3) metres, descriptors (N, D). With ``T_init`` (P, 4, 4): local EM from each start at
    its ``scale_init`` (P,; None: 1), side by side, one entry per start, None for a start that lost
    every link. Without: global registration, the ``cfg.hypotheses.kept`` best-ranked hypotheses,
    each run to convergence, best first (none is None). The scale stays fixed unless
    ``cfg.multilink.scale_min < cfg.multilink.scale_max``. ``cfg.multilink.sigma_descriptor = inf``:
    geometry alone, FilterReg's point-set registration (the descriptors are ignored; local only:
    :mod:`shoepose.pose.refine`).
    Raises :class:`NoCorrespondences` when a global registration keeps no pose.

    Global registration: the descriptor-only E-step's soft links give one pose by weighted Kabsch,
    and ``cfg.hypotheses.minimal_sets`` more come from minimal sets drawn with ``rng``
    (:func:`~shoepose.pose.hypotheses.minimal_set_poses`), each also tried turned by
    ``cfg.hypotheses.turns`` (:func:`~shoepose.pose.hypotheses.principal_turns`). Each candidate runs
    ``cfg.hypotheses.iterations`` EM iterations from ``cfg.multilink.sigma_init_m`` at scale 1, on the
    observation averaged per voxel of ``cfg.hypotheses.voxel_size_m`` when that is > 0 (from a wide
    kernel each vertex links to nearly every point), and is ranked on the observation itself by
    ``cfg.hypotheses.score`` (:func:`~shoepose.pose.hypotheses.hypothesis_scores`). The
    ``cfg.hypotheses.kept`` best go on to convergence on the observation itself; a kept pose that
    loses every link there is dropped.
    """
    centre = points_template_m.mean(axis=0) if centre_template_m is None else centre_template_m
    template = (points_template_m, normals_template, descriptors_template)
    problem = make_problem(*template, points_camera_m, descriptors_camera, centre, cfg)
    if T_init is not None:
        T_start = np.asarray(T_init, dtype=np.float64)
        if T_start.ndim != 3 or T_start.shape[1:] != (4, 4):
            raise ValueError(f"T_init: expected shape (P, 4, 4), got {T_start.shape}")
        starts = len(T_start)
        scales = np.ones(starts) if scale_init is None else np.asarray(scale_init, dtype=np.float64)
        runs = _em(problem, T_start, np.full(starts, cfg.multilink.sigma_init_m), cfg.multilink.iterations, cfg, scales)
        return [
            None if runs.lost[k] else (runs.T[k], int(runs.iterations[k]), float(runs.scale[k])) for k in range(starts)
        ]
    if np.isinf(cfg.multilink.sigma_descriptor):
        raise ValueError("sigma_descriptor: global registration needs a finite descriptor kernel, got inf")
    sums, outlier_constant = descriptor_e_step(problem, cfg)
    targets, weights = targets_and_weights(sums, outlier_constant)
    if unlinked(weights):
        message = f"all {len(weights)} template vertices are outliers (max kernel sum {sums.m0.max():.3g})"
        raise NoCorrespondences(message)
    candidates = [weighted_kabsch(points_template_m, targets, weights)]
    if cfg.hypotheses.minimal_sets > 0:
        candidates += minimal_set_poses(problem, cfg.hypotheses.minimal_sets, rng)
    search = problem
    if cfg.hypotheses.voxel_size_m > 0:
        coarse = voxel_average(points_camera_m, descriptors_camera, cfg.hypotheses.voxel_size_m)
        search = make_problem(*template, *coarse, centre, cfg)
    turns = principal_turns(points_template_m, cfg.hypotheses.turns)
    candidates = np.stack([T @ turn for T in candidates for turn in turns])
    short = min(cfg.hypotheses.iterations, cfg.multilink.iterations)
    count = len(candidates)
    sigma_m = np.full(count, cfg.multilink.sigma_init_m)
    runs = _em(search, candidates, sigma_m, short, cfg, np.ones(count), estimate_scale=False)
    reached = np.flatnonzero(~runs.lost)  # a far-off hypothesis: no vertex links within the kernel
    if not len(reached):
        raise NoCorrespondences(f"none of the {count} initial poses has a template vertex with links")
    scores = hypothesis_scores(problem, list(runs.T[reached]), list(runs.scale[reached]), cfg)
    best = reached[np.argsort(-scores, kind="stable")[: cfg.hypotheses.kept]]
    done = runs.iterations[best]
    # on the coarse observation, or not converged within the short run: on to convergence on the observation
    goes_on = (search is not problem) | ~((0 < done) & (done < short))
    final = _em(
        problem, runs.T[best], runs.sigma_m[best], np.where(goes_on, cfg.multilink.iterations - done, 0), cfg,
        runs.scale[best],
    )  # fmt: skip
    kept = [  # a lost one drifted out of reach of every observation point
        (final.T[k], int(done[k] + final.iterations[k]), float(final.scale[k]))
        for k in range(len(best))
        if not final.lost[k]
    ]
    if not kept:
        raise NoCorrespondences(f"each of the {len(best)} kept poses lost every link")
    return kept
