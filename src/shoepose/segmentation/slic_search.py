"""The ``optimize_slic`` stage: the search for SLIC's resolution k (the report's section III-B).

avgLoss(k) (Algorithm 3) is the mean mask loss ``L(m, e, n)`` (:mod:`.slic`) of the refined
predicted masks of a seeded random sample of crops (:mod:`.slic_crops`, at their resized
``crop_size``) against their ground truth. The search (:func:`search_k`):

1. *grid*: ``grid_points`` values of k at regular intervals over ``grid_range`` (rounded to ints;
   k = 0 is no refinement);
2. *descent*: inside the window (``window``, or one of its width centred on the grid's best k), from
   the two starting ks, ``k_{t+1} = k_t - eta_t * (avgLoss(k_t) - avgLoss(k_{t-1})) / (k_t - k_{t-1})``
   with ``eta_t = eta0 * eta_decay ** t``, rounded to an int and clipped into the window. When that
   lands on a k already evaluated (by the grid or the descent), the step goes one k further in the
   direction of descent; if that k too is evaluated or outside the window, or the slope is 0, the
   descent stops. At most ``max_iterations`` steps;
3. the result is the k of lowest avgLoss among *all* ks evaluated (ties: the smaller k).

avgLoss is a step function of k: scikit-image derives its seed grid from k, so neighbouring ks
often give the same labelling (on one 100 x 100 crop, 46 distinct labellings for k = 1..1000 and
3 in [250, 550]). A secant slope is therefore 0 on a plateau (the descent stops) or steep across a
step (the step is clipped to the window), and the grid carries much of the search.

No k is evaluated twice. Every evaluation is recorded in order with its phase (``"grid"`` or
``"descent"``). Fractions of missing and extra pixels are per crop, relative to its ground-truth
pixel count, then averaged, so ``avgLoss = w * missing_fraction + extra_fraction``.

Writes to ``out_dir``: ``search.json``, ``loss_curve.png`` (the report's Fig. 9) and
``examples.png`` (its Fig. 6: crops before and after refinement).
"""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from skimage.segmentation import mark_boundaries  # noqa: E402

from shoepose.config import SlicConfig  # noqa: E402
from shoepose.io.images import write_json  # noqa: E402
from shoepose.segmentation.slic import (  # noqa: E402
    MODES,
    MaskStats,
    mask_stats,
    refine_detection,
    refine_mask,
    slic_kwargs,
    superpixels,
)
from shoepose.segmentation.slic_crops import native_crop  # noqa: E402
from shoepose.visualization import save_figure  # noqa: E402

GRID, DESCENT = "grid", "descent"


# --------------------------------------------------------------------------- avgLoss (Algorithm 3)


def sample_indices(n_crops: int, sample_size: int, seed: int) -> np.ndarray:
    """Sorted indices of ``min(sample_size, n_crops)`` distinct crops drawn with ``seed``."""
    if n_crops < 1:
        raise ValueError("sample_indices: the crop dataset is empty")
    rng = np.random.default_rng(seed)
    return np.sort(rng.choice(n_crops, size=min(sample_size, n_crops), replace=False))


def crop_stats(crops: dict[str, np.ndarray], k: int, settings: SlicConfig, indices: Sequence[int]) -> list[MaskStats]:
    """:class:`~.slic.MaskStats` of the crops ``indices``' predicted masks refined with k, at crop size."""
    kwargs = slic_kwargs(settings)
    return [mask_stats(refine_mask(crops["rgb"][i], crops["pred"][i], k, **kwargs), crops["gt"][i]) for i in indices]


def summarise(stats: Sequence[MaskStats], weight_missing: float) -> dict[str, float]:
    """Means over crops: ``avg_loss``, ``mean_iou``, ``missing_fraction`` and ``extra_fraction``."""
    n_gt = np.array([s.n_gt for s in stats], dtype=np.float64)
    return {
        "avg_loss": float(np.mean([s.loss(weight_missing) for s in stats])),
        "mean_iou": float(np.mean([s.iou for s in stats])),
        "missing_fraction": float(np.mean(np.array([s.missing for s in stats]) / n_gt)),
        "extra_fraction": float(np.mean(np.array([s.extra for s in stats]) / n_gt)),
    }


def average_loss(crops: dict[str, np.ndarray], k: int, settings: SlicConfig, sample_indices: Sequence[int]) -> float:
    """avgLoss(k) over the crops ``sample_indices`` (Algorithm 3), uncached; see :class:`AverageLoss`."""
    return summarise(crop_stats(crops, k, settings, sample_indices), settings.weight_missing)["avg_loss"]


class AverageLoss:
    """avgLoss(k) over a fixed sample, memoised: each k is refined once, its per-crop stats kept."""

    def __init__(self, crops: dict[str, np.ndarray], settings: SlicConfig, sample_indices: Sequence[int]) -> None:
        self.crops, self.settings, self.indices = crops, settings, sample_indices
        self.cache: dict[int, list[MaskStats]] = {}

    def stats(self, k: int) -> list[MaskStats]:
        if k not in self.cache:
            self.cache[k] = crop_stats(self.crops, k, self.settings, self.indices)
        return self.cache[k]

    def summary(self, k: int) -> dict[str, float]:
        return summarise(self.stats(k), self.settings.weight_missing)

    def __call__(self, k: int) -> float:
        return self.summary(k)["avg_loss"]


# --------------------------------------------------------------------------- the search


@dataclass(frozen=True)
class Evaluation:
    """One avgLoss evaluation: ``k``, its ``avg_loss`` and the ``phase`` that asked for it."""

    k: int
    avg_loss: float
    phase: str


@dataclass(frozen=True)
class SearchResult:
    """``best_k`` and its ``best_loss`` over all ``evaluations`` (in order); the descent's ``window``."""

    best_k: int
    best_loss: float
    window: tuple[int, int]
    evaluations: tuple[Evaluation, ...]


def grid_values(settings: SlicConfig) -> list[int]:
    """The grid's ks: ``grid_points`` regular steps over ``grid_range``, both ends included, rounded."""
    values = np.rint(np.linspace(*settings.grid_range, settings.grid_points)).astype(int)
    return list(dict.fromkeys(int(k) for k in values))


def descent_window(settings: SlicConfig, grid_best_k: int) -> tuple[int, int]:
    """``settings.window``, or with ``window_from_grid`` a window of its width centred on
    ``grid_best_k`` and shifted to lie inside ``grid_range``."""
    if not settings.window_from_grid:
        return tuple(settings.window)
    width = settings.window[1] - settings.window[0]
    low = min(max(grid_best_k - width // 2, settings.grid_range[0]), settings.grid_range[1] - width)
    return low, low + width


def descent_starts(settings: SlicConfig, window: tuple[int, int], grid_best_k: int) -> tuple[int, int]:
    """``settings.descent_starts``, or with ``window_from_grid`` the pair moved to start at
    ``grid_best_k`` (the second one gap below it where above would leave the window)."""
    if not settings.window_from_grid:
        return tuple(settings.descent_starts)
    gap = settings.descent_starts[1] - settings.descent_starts[0]
    first = min(max(grid_best_k, window[0]), window[1])
    second = first + gap if window[0] <= first + gap <= window[1] else first - gap
    return first, second


def search_k(avg_loss: Callable[[int], float], settings: SlicConfig) -> SearchResult:
    """The grid, then the secant descent, of the module docstring on ``avg_loss(k)``."""
    evaluations: list[Evaluation] = []
    known: dict[int, float] = {}

    def evaluate(k: int, phase: str) -> float:
        if k not in known:
            known[k] = float(avg_loss(k))
            evaluations.append(Evaluation(k, known[k], phase))
        return known[k]

    for k in grid_values(settings):
        evaluate(k, GRID)
    grid_best_k = min(evaluations, key=lambda e: (e.avg_loss, e.k)).k
    low, high = descent_window(settings, grid_best_k)
    k_prev, k_cur = descent_starts(settings, (low, high), grid_best_k)
    loss_prev, loss_cur = evaluate(k_prev, DESCENT), evaluate(k_cur, DESCENT)
    for t in range(settings.max_iterations):
        slope = (loss_cur - loss_prev) / (k_cur - k_prev)
        step = settings.eta0 * settings.eta_decay**t * slope
        k_next = int(np.clip(round(k_cur - step), low, high))
        if k_next in known:
            k_next -= int(np.sign(slope))
            if slope == 0 or k_next in known or not low <= k_next <= high:
                break
        k_prev, loss_prev = k_cur, loss_cur
        k_cur, loss_cur = k_next, evaluate(k_next, DESCENT)
    best = min(evaluations, key=lambda e: (e.avg_loss, e.k))
    return SearchResult(best.k, best.avg_loss, (low, high), tuple(evaluations))


# --------------------------------------------------------------------------- the stage


def compare_modes(
    crops: dict[str, np.ndarray], k: int, settings: SlicConfig, indices: Sequence[int]
) -> dict[str, dict[str, float]]:
    """At the crops' native size, against the native ground truth: the unrefined prediction and the
    refinement with k in each of :data:`~.slic.MODES` (summaries, plus ``ms_per_instance``)."""
    settings_k = dataclasses.replace(settings, n_segments=k)
    stats: dict[str, list[MaskStats]] = {"unrefined": [], **{mode: [] for mode in MODES}}
    seconds = dict.fromkeys(MODES, 0.0)
    for i in indices:
        rgb, gt, pred = native_crop(crops, i)
        stats["unrefined"].append(mask_stats(pred, gt))
        whole = np.array([0.0, 0.0, rgb.shape[1], rgb.shape[0]])
        for mode in MODES:
            start = time.perf_counter()
            refined = refine_detection(rgb, whole, pred, dataclasses.replace(settings_k, mode=mode))
            seconds[mode] += time.perf_counter() - start
            stats[mode].append(mask_stats(refined, gt))
    result = {name: summarise(s, settings.weight_missing) for name, s in stats.items()}
    for mode in MODES:
        result[mode]["ms_per_instance"] = 1000 * seconds[mode] / len(indices)
    return result


def loss_curve_figure(result: SearchResult, unrefined_loss: float, path: Path) -> None:
    """The report's Fig. 9: the grid's avgLoss over k, the descent's path in order, k* marked."""
    fig, ax = plt.subplots(figsize=(8, 4.5))
    grid = sorted((e.k, e.avg_loss) for e in result.evaluations if e.phase == GRID)
    descent = [(e.k, e.avg_loss) for e in result.evaluations if e.phase == DESCENT]
    ax.axvspan(*result.window, color="0.92", label=f"descent window {list(result.window)}")
    ax.plot(*zip(*grid), "o-", color="C0", label="grid")
    if descent:
        ax.plot(*zip(*descent), ".--", color="C1", label=f"descent ({len(descent)} evaluations, in order)")
        ax.annotate("start", descent[0], textcoords="offset points", xytext=(4, 6), fontsize=8, color="C1")
    ax.axhline(unrefined_loss, color="0.5", linestyle=":", label=f"no refinement ({unrefined_loss:.3f})")
    ax.plot([result.best_k], [result.best_loss], "*", color="C3", markersize=15,
            label=f"k* = {result.best_k} ({result.best_loss:.3f})")  # fmt: skip
    ax.set_xlabel("SLIC resolution k (superpixels per crop)")
    ax.set_ylabel("avgLoss")
    ax.legend(fontsize=8)
    save_figure(fig, path)


def examples_figure(
    crops: dict[str, np.ndarray], k: int, settings: SlicConfig, indices: Sequence[int], path: Path
) -> None:
    """The report's Fig. 6 for the crops ``indices``: RGB, superpixels at k, predicted, refined and
    ground-truth masks."""
    columns = ("RGB", f"superpixels (k = {k})", "predicted", "refined", "ground truth")
    size = (2.4 * len(columns), 2.5 * len(indices))
    fig, axes = plt.subplots(len(indices), len(columns), figsize=size, squeeze=False)
    kwargs, weight = slic_kwargs(settings), settings.weight_missing
    for row, i in zip(axes, indices):
        rgb, pred, gt = crops["rgb"][i], crops["pred"][i], crops["gt"][i]
        refined = refine_mask(rgb, pred, k, **kwargs)
        boundaries = mark_boundaries(rgb, superpixels(rgb, k, **kwargs)) if k else rgb
        before, after = mask_stats(pred, gt).loss(weight), mask_stats(refined, gt).loss(weight)
        panels = (rgb, boundaries, pred, refined, gt)
        titles = (f"crop {i}", columns[1], f"predicted, L = {before:.2f}", f"refined, L = {after:.2f}", columns[4])
        for ax, image, title in zip(row, panels, titles):
            if image.ndim == 2:
                ax.imshow(image, cmap="gray", vmin=0, vmax=1)
            else:
                ax.imshow(image)
            ax.set_title(title, fontsize=8)
            ax.axis("off")
    save_figure(fig, path)


def run_search(crops: dict[str, np.ndarray], settings: SlicConfig, out_dir: str | Path) -> dict[str, float]:
    """The whole stage on the crop dataset; writes the three files of the module docstring to
    ``out_dir`` and returns its figures of merit (flat, for MLflow).

    An empty crop dataset (no detection matched a ground-truth instance) is a documented empty
    result, not an error: ``search.json`` says ``"n_crops": 0`` and ``"k_star": null``, and both
    figures say that there was nothing to search.
    """
    out_dir = Path(out_dir)
    if len(crops["rgb"]) == 0:
        write_json(
            out_dir / "search.json",
            {
                "settings": dataclasses.asdict(settings),
                "n_crops": 0,
                "k_star": None,
                "evaluations": [],
                "reason": "no detection matched a ground-truth instance",
            },
        )
        for name in ("loss_curve.png", "examples.png"):
            fig, ax = plt.subplots(figsize=(5, 2))
            ax.axis("off")
            ax.text(
                0.5, 0.5, "no detection matched a ground-truth instance:\nnothing to search", ha="center", va="center"
            )
            save_figure(fig, out_dir / name)
        return {"n_crops": 0.0}
    indices = sample_indices(len(crops["rgb"]), settings.sample_size, settings.seed)
    avg_loss = AverageLoss(crops, settings, indices)
    start = time.perf_counter()
    result = search_k(avg_loss, settings)
    search_s = time.perf_counter() - start
    refined, unrefined = avg_loss.summary(result.best_k), avg_loss.summary(0)
    start = time.perf_counter()
    native = compare_modes(crops, result.best_k, settings, indices)
    compare_s = time.perf_counter() - start

    write_json(
        out_dir / "search.json",
        {
            "settings": dataclasses.asdict(settings),
            "n_crops": int(len(crops["rgb"])),
            "sample_size": int(len(indices)),
            "evaluations": [dataclasses.asdict(e) for e in result.evaluations],
            "window": list(result.window),
            "k_star": result.best_k,
            "avg_loss_k_star": result.best_loss,
            "avg_loss_unrefined": unrefined["avg_loss"],
            "at_k_star": {"refined": refined, "unrefined": unrefined},
            "native_size_comparison": {"k": result.best_k, **native},
            "timings_s": {"search": search_s, "mode_comparison": compare_s},
        },
    )
    loss_curve_figure(result, unrefined["avg_loss"], out_dir / "loss_curve.png")
    examples_figure(crops, result.best_k, settings, indices[: settings.examples], out_dir / "examples.png")

    metrics = {
        "n_crops": float(len(crops["rgb"])),
        "k_star": float(result.best_k),
        "n_evaluations": float(len(result.evaluations)),
        "search_s": search_s,
    }
    for name, summary in (("refined", refined), ("unrefined", unrefined)):
        metrics.update({f"{key}_{name}": value for key, value in summary.items()})
    for name, summary in native.items():
        metrics.update({f"native_{key}_{name}": value for key, value in summary.items()})
    return metrics
