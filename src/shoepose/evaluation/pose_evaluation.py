"""Pose estimates of the clutter scenes scored against their ground truth, instance by instance.

Conventions, stated once: an estimate is a row of a BOP results CSV (:mod:`shoepose.io.bop_results`),
``T_camera_model`` of the class's object frame (which every shoe shares: origin at the bounding-box
centre, x heel to toe, z up). Errors are degrees, centimetres and metres.

BOP's rule (its ``pose_matching.match_poses`` in the ViVo task): of an image's estimates only the n
best-scoring count, n being the image's number of ground-truth instances; then, for each success
criterion (each of ``THRESHOLDS`` and ADD-S < 0.1 d), :func:`match_estimates` matches them greedily
by score, each to the free instance it fits best (ADD-S) among those it fits within the criterion.
An instance is a success at a criterion when that criterion's matching gives it an estimate.
So an estimate that fits no instance takes none, and it cannot take one from a better estimate.
Every ground-truth instance of every image gets one :class:`InstanceResult`; its errors are those of
the estimate that the same matching without a criterion gives it (for error curves and medians),
NaN when it gets none.

Rotation and translation errors, and so every (deg, cm) success, are symmetry-aware (BOP's way:
against the nearest look-alike of the true pose, :mod:`shoepose.evaluation.pose_errors`); the plain
errors stand beside them, with MSSD and MSPD. For a model without symmetries the two agree.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from scipy.stats import binomtest

from shoepose.errors import DataFileError
from shoepose.evaluation.pose_errors import (
    SuccessThreshold,
    adds_m,
    match_estimates,
    mspd_px,
    mssd_m,
    rotation_error_deg,
    symmetric_rotation_translation_errors,
    translation_error_cm,
)
from shoepose.geometry.symmetry import Symmetries
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate

# the thresholds; (10 deg, 2 cm) is the headline
THRESHOLDS = (SuccessThreshold(5, 1), SuccessThreshold(10, 2), SuccessThreshold(15, 5))
HEADLINE = THRESHOLDS[1]
ADDS_DIAMETER_FRACTION = 0.1
ADDS_SUCCESS = "adds_0.1d"  # the key of ADD-S < 0.1 d in InstanceResult.successes
# the errors whose medians success_rates gives
ERROR_NAMES = (
    "rotation_error_deg",
    "translation_error_cm",
    "rotation_error_plain_deg",
    "translation_error_plain_cm",
    "adds_m",
    "mssd_m",
    "mspd_px",
)
# visible-fraction bins: [low, high)
VISIBILITY_BINS = ((0.0, 0.3), (0.3, 0.7), (0.7, 1.01))


@dataclass
class InstanceResult:
    """One ground-truth instance: the errors of the estimate matched to it without a criterion (NaN
    when unmatched) and, per success criterion (``SuccessThreshold.name`` and ``ADDS_SUCCESS``),
    whether that criterion's matching gave it an estimate (module docstring). ``rotation_error_deg``
    and ``translation_error_cm`` are symmetry-aware, the ``_plain`` ones not."""

    scene_id: int
    im_id: int
    gt_index: int
    obj_id: int
    visib_fract: float
    matched: bool
    rotation_error_deg: float
    translation_error_cm: float
    rotation_error_plain_deg: float
    translation_error_plain_cm: float
    adds_m: float
    mssd_m: float
    mspd_px: float
    diameter_m: float
    successes: dict[str, bool]

    def success(self, threshold: SuccessThreshold) -> bool:
        return self.successes[threshold.name]

    def adds_success(self) -> bool:
        return self.successes[ADDS_SUCCESS]


def _pairwise(estimates: Sequence[PoseEstimate], gts: Sequence, error: Callable) -> np.ndarray:
    """(E, G) ``error(T_camera_model of estimate e, ground truth g)``."""
    return np.array([[error(e.T_camera_model, gt) for gt in gts] for e in estimates]).reshape(len(estimates), len(gts))


def evaluate_estimates(
    estimates: Sequence[PoseEstimate],
    clutter_dir: Path,
    model_points_m: dict[int, np.ndarray],
    diameters_m: dict[int, float],
    symmetries: dict[int, Symmetries] | None = None,
) -> list[InstanceResult]:
    """One result per ground-truth instance of every image of every scene in ``clutter_dir``.

    ``model_points_m``: per obj_id, (N, 3) object-frame points of its true mesh (for ADD-S, MSSD and
    MSPD); ``diameters_m``: per obj_id, the mesh diameter; ``symmetries``: per obj_id, the model's
    symmetries (None or a missing id: none). Estimates of images that are not in the scenes are an
    error (a results file of another data set).
    """
    symmetries = symmetries or {}
    by_image: dict[tuple[int, int], list[PoseEstimate]] = {}
    for estimate in estimates:
        by_image.setdefault((estimate.scene_id, estimate.im_id), []).append(estimate)
    results, seen = [], set()
    for scene_dir in sorted(p for p in Path(clutter_dir).iterdir() if p.is_dir()):
        scene = read_bop_scene(scene_dir)
        scene_id = int(scene_dir.name)
        for im_id, image in scene.images.items():
            seen.add((scene_id, im_id))
            best_first = sorted(by_image.get((scene_id, im_id), []), key=lambda e: -e.score)
            image_estimates = best_first[: len(image.gts)]  # BOP: the n best-scoring of the image
            adds = _pairwise(
                image_estimates, image.gts, lambda T, gt: adds_m(T, gt.T_camera_model, model_points_m[gt.obj_id])
            )

            def symmetric(T, gt):
                return symmetric_rotation_translation_errors(
                    T, gt.T_camera_model, symmetries.get(gt.obj_id, Symmetries.none())
                )

            errors = np.array([[symmetric(e.T_camera_model, gt) for gt in image.gts] for e in image_estimates]).reshape(
                len(image_estimates), len(image.gts), 2
            )
            degrees, centimetres = errors[..., 0], errors[..., 1]
            scores = np.array([e.score for e in image_estimates])
            criteria = {t.name: (degrees < t.deg) & (centimetres < t.cm) for t in THRESHOLDS}
            diameters = np.array([diameters_m[gt.obj_id] for gt in image.gts])
            criteria[ADDS_SUCCESS] = adds < ADDS_DIAMETER_FRACTION * diameters[None, :]
            within = {name: match_estimates(scores, adds, admissible) for name, admissible in criteria.items()}
            matches = match_estimates(scores, adds)
            nan = float("nan")
            for g, (gt, info) in enumerate(zip(image.gts, image.gt_info)):
                e = matches.get(g)
                T_est = image_estimates[e].T_camera_model if e is not None else None
                points, symmetry = model_points_m[gt.obj_id], symmetries.get(gt.obj_id, Symmetries.none())
                results.append(
                    InstanceResult(
                        scene_id=scene_id,
                        im_id=im_id,
                        gt_index=g,
                        obj_id=gt.obj_id,
                        visib_fract=float(info["visib_fract"]),
                        matched=e is not None,
                        rotation_error_deg=float(degrees[e, g]) if e is not None else nan,
                        translation_error_cm=float(centimetres[e, g]) if e is not None else nan,
                        rotation_error_plain_deg=rotation_error_deg(T_est, gt.T_camera_model) if e is not None else nan,
                        translation_error_plain_cm=(
                            translation_error_cm(T_est, gt.T_camera_model) if e is not None else nan
                        ),
                        adds_m=float(adds[e, g]) if e is not None else nan,
                        mssd_m=mssd_m(T_est, gt.T_camera_model, points, symmetry) if e is not None else nan,
                        mspd_px=(
                            mspd_px(T_est, gt.T_camera_model, points, symmetry, image.camera) if e is not None else nan
                        ),
                        diameter_m=float(diameters_m[gt.obj_id]),
                        successes={name: g in matched for name, matched in within.items()},
                    )
                )
    unknown = sorted(set(by_image) - seen)
    if unknown:
        raise DataFileError(Path(clutter_dir), f"estimates name images that are not in these scenes: {unknown[:5]}")
    return results


def success_rates(results: Sequence[InstanceResult], min_visib_fract: float = 0.0) -> dict[str, float]:
    """Success rate at each threshold and at ADD-S < 0.1 d over instances at least that visible,
    their count, and the median errors of the matched ones."""
    kept = [r for r in results if r.visib_fract >= min_visib_fract]
    rates: dict[str, float] = {"instances": float(len(kept))}
    for threshold in THRESHOLDS:
        rates[f"success_{threshold.name}"] = (
            float(np.mean([r.success(threshold) for r in kept])) if kept else float("nan")
        )
    rates[f"success_{ADDS_SUCCESS}"] = float(np.mean([r.adds_success() for r in kept])) if kept else float("nan")
    matched = [r for r in kept if r.matched]
    rates["matched"] = float(len(matched))
    for name in ERROR_NAMES:
        rates[f"median_{name}"] = float(np.median([getattr(r, name) for r in matched])) if matched else float("nan")
    return rates


def rates_by_visibility(results: Sequence[InstanceResult]) -> dict[str, dict[str, float]]:
    """:func:`success_rates` for each visible-fraction bin, keyed ``"0.3-0.7"`` and so on."""
    out = {}
    for low, high in VISIBILITY_BINS:
        in_bin = [r for r in results if low <= r.visib_fract < high]
        out[f"{low:g}-{min(high, 1.0):g}"] = success_rates(in_bin)
    return out


def mcnemar_exact_p(only_a: int, only_b: int) -> float:
    """McNemar's exact two-sided p-value of a paired comparison with ``only_a`` instances that only
    method a got right and ``only_b`` that only b did: under the hypothesis that a and b succeed
    equally often, each of those discordant instances goes either way with probability 1/2
    (a binomial test); 1.0 without discordant instances."""
    if only_a < 0 or only_b < 0:
        raise ValueError(f"only_a, only_b: expected counts >= 0, got {only_a}, {only_b}")
    return float(binomtest(only_a, only_a + only_b, 0.5).pvalue) if only_a + only_b else 1.0


def paired_comparison(
    a: Sequence[InstanceResult],
    b: Sequence[InstanceResult],
    threshold: SuccessThreshold = HEADLINE,
    min_visib_fract: float = 0.0,
) -> dict[str, float]:
    """Success of two combinations on the same instances (each instance at least ``min_visib_fract``
    visible), instance by instance at ``threshold``: how many both, only a, only b and neither got
    right, the difference of the success rates (a - b) and :func:`mcnemar_exact_p`.

    ``a`` and ``b`` must score the same ground-truth instances (two results of
    :func:`evaluate_estimates` on one set of scenes), else ValueError.
    """

    def by_instance(results: Sequence[InstanceResult]) -> dict[tuple[int, int, int], InstanceResult]:
        return {(r.scene_id, r.im_id, r.gt_index): r for r in results if r.visib_fract >= min_visib_fract}

    in_a, in_b = by_instance(a), by_instance(b)
    if set(in_a) != set(in_b):
        unshared = len(set(in_a) ^ set(in_b))
        raise ValueError(f"a, b: expected results of the same instances, got {unshared} that only one has")
    keys = sorted(in_a)
    success_a = np.array([in_a[k].success(threshold) for k in keys], dtype=bool)
    success_b = np.array([in_b[k].success(threshold) for k in keys], dtype=bool)
    only_a, only_b = int(np.sum(success_a & ~success_b)), int(np.sum(~success_a & success_b))
    n = len(success_a)
    return {
        "instances": float(n),
        "both": float(np.sum(success_a & success_b)),
        "only_a": float(only_a),
        "only_b": float(only_b),
        "neither": float(np.sum(~success_a & ~success_b)),
        "difference": float(success_a.mean() - success_b.mean()) if n else float("nan"),
        "p_mcnemar": mcnemar_exact_p(only_a, only_b),
    }


def results_as_records(results: Sequence[InstanceResult]) -> list[dict]:
    """The per-instance results as JSON-ready dicts (NaN as None)."""
    return [{k: (None if isinstance(v, float) and np.isnan(v) else v) for k, v in asdict(r).items()} for r in results]
