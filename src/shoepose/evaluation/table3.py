"""The global-registration benchmark, the report's Table III, on views we can score.

Each case is one shoe of a clutter image with a visible fraction in the configured range (heavy
occlusion), observed as every depth pixel inside its visible box grown by ``context_px`` on each
side, less the pixels of the image's other shoes: the table and whatever else is in the box are
left in as outliers (the report: "we treat the background as outliers"; unlike the pipeline, which
takes the support plane out first, ``observation.support_plane_*``), and the shoe stays as
occluded as it is. The other shoes are taken out because they are the class too: a registration
that lands on a neighbour has found a shoe, and this benchmark asks whether the one in view is
found despite occlusion and outliers, not which instance a box meant (with them left in, the
oracle's multi-link success fell from 29/30 to 14/30, nearly every failure a neighbour's pose).
No initial pose is given. Descriptors come from each source (:func:`network_descriptor_images`,
:func:`oracle_descriptor_image`). A crop network describes the shoe from the crop of its visible
box, as the pipeline describes each detection from the crop of its mask's box (a Mask R-CNN +
SLIC mask's box is a median 1.00 times its shoe's visible box), and the rest of the box from the
crop of the whole box: the network sees the shoe at the scale it sees it in the pipeline, and the
registration faces the same outliers. With DON's descriptors, the pixels the network calls
background are left out as they are in the pipeline
(:func:`~shoepose.pose.pipeline.observed_pixels`): what remains of the table and the rest is the
outliers the registration faces. A registration succeeds at the headline
threshold (10 deg, 2 cm) of the object frame.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from shoepose.config import EvaluatePosesConfig, RegistrationConfig
from shoepose.descriptors.network import DenseDescriptorNet, compute_descriptors
from shoepose.evaluation.pose_errors import symmetric_rotation_translation_errors
from shoepose.evaluation.pose_evaluation import HEADLINE
from shoepose.geometry.symmetry import Symmetries
from shoepose.io.bop import BopScene, read_bop_scene
from shoepose.pose.observation import Observation, observe
from shoepose.pose.pipeline import observed_pixels, oracle_descriptors
from shoepose.pose.registration import METHODS, RegistrationResult, Template, register_templates
from shoepose.pose.turn_check import DepthView

# the report's Table III: successes of 30 and milliseconds per registration
REPORT_TABLE3 = {"multilink": (29, 13.0), "feature_icp": (25, 34.0)}


@dataclass(frozen=True)
class Table3Case:
    """One benchmark view: the scene, image and ground-truth index, the pixel box observed (the
    visible box grown by the context) and the shoe's visible box (x0, y0, x1, y1), x1 and y1 past the last pixel."""

    scene_dir: Path
    im_id: int
    gt_index: int
    visib_fract: float
    box_xyxy: tuple[int, int, int, int]
    visible_box_xyxy: tuple[int, int, int, int]


def select_cases(clutter_dir: Path, cfg: EvaluatePosesConfig) -> list[Table3Case]:
    """``cfg.table3_views`` instances drawn with ``cfg.seed`` among those whose visible fraction lies
    in ``cfg.table3_visib_fract_range`` (all of them when there are fewer)."""
    low, high = cfg.table3_visib_fract_range
    candidates = []
    for scene_dir in sorted(p for p in Path(clutter_dir).iterdir() if p.is_dir()):
        for im_id, image in read_bop_scene(scene_dir).images.items():
            for g, info in enumerate(image.gt_info):
                if low <= info["visib_fract"] <= high and info["px_count_visib"] > 0:
                    x, y, w, h = info["bbox_visib"]
                    c = cfg.table3_context_px
                    box = (
                        max(0, x - c),
                        max(0, y - c),
                        min(image.camera.width, x + w + 1 + c),
                        min(image.camera.height, y + h + 1 + c),
                    )
                    visible_box = (x, y, x + w + 1, y + h + 1)
                    candidates.append(Table3Case(scene_dir, im_id, g, float(info["visib_fract"]), box, visible_box))
    rng = np.random.default_rng(cfg.seed)
    picks = (
        rng.choice(len(candidates), size=min(cfg.table3_views, len(candidates)), replace=False) if candidates else []
    )
    return [candidates[i] for i in sorted(picks)]


def network_descriptor_images(
    network: DenseDescriptorNet,
) -> Callable[[BopScene, int, np.ndarray, np.ndarray], np.ndarray]:
    """``descriptor_image_of(scene, im_id, region, shoe_box) -> (H, W, D)`` for :func:`run_table3`:
    the network's descriptors of that clutter image. A crop network's (``crop_size`` > 0) are those
    of the crop around ``shoe_box`` (H, W) bool, the shoe's visible box, and, at the pixels of
    ``region`` (H, W) bool outside that crop, those of the crop around ``region``; each image is
    computed once, so runs over the same cases share them."""
    cache: dict[tuple[Path, int, bytes], np.ndarray] = {}

    def descriptor_image_of(scene: BopScene, im_id: int, region: np.ndarray, shoe_box: np.ndarray) -> np.ndarray:
        key = (scene.scene_dir, im_id, region.tobytes() + shoe_box.tobytes() if network.crop_size else b"")
        if key not in cache:
            rgb = scene.rgb(im_id)
            descriptors = compute_descriptors(network, rgb, shoe_box if network.crop_size else None)
            outside = region & np.isnan(descriptors[..., 0])
            if outside.any():
                descriptors[outside] = compute_descriptors(network, rgb, region)[outside]
            cache[key] = descriptors
        return cache[key]

    return descriptor_image_of


def oracle_descriptor_image(scene: BopScene, im_id: int, region: np.ndarray, shoe_box: np.ndarray) -> np.ndarray:
    """``descriptor_image_of`` for :func:`run_table3` with the oracle's descriptors: the object
    coordinates of the whole image (:func:`shoepose.pose.pipeline.oracle_descriptors`; ``region``
    and ``shoe_box`` unused)."""
    return oracle_descriptors(scene, im_id)


def observed_region(scene: BopScene, case: Table3Case) -> np.ndarray:
    """(H, W) bool: the case's box less the visible pixels of the image's other shoes."""
    image = scene.images[case.im_id]
    region = box_pixels(image.camera.height, image.camera.width, case.box_xyxy)
    for g in range(len(image.gts)):
        if g != case.gt_index:
            region &= ~scene.mask_visib(case.im_id, g)
    return region


def box_pixels(height: int, width: int, box_xyxy: tuple[int, int, int, int]) -> np.ndarray:
    """(height, width) bool: True inside ``box_xyxy`` (x0, y0, x1, y1; x1 and y1 past the last pixel)."""
    x0, y0, x1, y1 = box_xyxy
    pixels = np.zeros((height, width), bool)
    pixels[y0:y1, x0:x1] = True
    return pixels


@dataclass(frozen=True)
class Table3View:
    """What a case's registration sees: its observation, the image's depth for the turn check, and
    the descriptor image (H, W, D) the observation's descriptors come from."""

    observation: Observation
    view: DepthView
    descriptor_image: np.ndarray


def case_view(
    scene: BopScene,
    case: Table3Case,
    descriptor_image_of,
    registration: RegistrationConfig,
    network: DenseDescriptorNet | None = None,
) -> Table3View:
    """The case's observation (:func:`observed_region`, less what ``network`` calls background where
    ``registration`` leaves it out) with the descriptors of ``descriptor_image_of`` (:func:`run_table3`)."""
    image = scene.images[case.im_id]
    region = observed_region(scene, case)
    view = DepthView(image.camera, scene.depth_m(case.im_id))
    shoe_box = box_pixels(image.camera.height, image.camera.width, case.visible_box_xyxy)
    descriptor_image = descriptor_image_of(scene, case.im_id, region, shoe_box)
    observed = observed_pixels(region, descriptor_image, network, registration)
    observation = observe(image.camera, view.depth_m, observed, descriptor_image, registration)
    return Table3View(observation, view, descriptor_image)


def case_rng(registration: RegistrationConfig, case: Table3Case) -> np.random.Generator:
    """The generator a case's registration draws its hypotheses from: a seed of the case, so every
    run of it registers alike."""
    return np.random.default_rng([registration.seed, case.im_id, case.gt_index])


def case_errors(
    result: RegistrationResult, T_template_model: np.ndarray, T_camera_model_gt: np.ndarray, symmetry: Symmetries
) -> tuple[float, float]:
    """(degrees, cm) of ``result``'s object pose (its template pose times ``T_template_model``, both
    (4, 4)) from the truth, symmetry-aware; (NaN, NaN) when the registration is not "ok"."""
    if result.status != "ok":
        return float("nan"), float("nan")
    T_est = result.T_camera_template @ T_template_model
    return symmetric_rotation_translation_errors(T_est, T_camera_model_gt, symmetry)


def run_table3(
    cases: list[Table3Case],
    descriptor_image_of,
    templates: Sequence[Template],
    T_template_model: np.ndarray,
    registration: RegistrationConfig,
    repeats: int = 1,
    symmetries: dict[int, Symmetries] | None = None,
    network: DenseDescriptorNet | None = None,
) -> dict[str, dict]:
    """Register every case with every method with ``registration``, one descriptor source's settings
    (refinement too, as its ``refine`` says).

    ``descriptor_image_of(scene, im_id, region, shoe_box) -> (H, W, D)`` gives the descriptors that
    ``templates``' are matched against, at least over ``region`` (:func:`observed_region`), with
    ``shoe_box`` the case's visible box (:func:`network_descriptor_images`);
    ``templates`` are registered by :func:`~shoepose.pose.registration.register_templates`, all in
    one template frame, whose object frame ``T_template_model`` places; ``network``: the one whose
    output the descriptors are, where ``registration`` leaves its background out. Each
    registration runs ``repeats`` times (the same one: its hypotheses are drawn from a seed of the
    case) and keeps its fastest time, which other jobs on the machine can only lengthen. Returns,
    per method: successes, cases, success rate, median and mean ms per registration, and the
    per-case rotation/translation errors, symmetry-aware with ``symmetries`` (per obj_id; None or a
    missing id: none).
    """
    symmetries = symmetries or {}
    if repeats < 1:
        raise ValueError(f"repeats: expected at least 1, got {repeats}")
    rows: dict[str, list[tuple[float, float, float]]] = {method: [] for method in METHODS}  # (deg, cm, seconds)
    scenes = {scene_dir: read_bop_scene(scene_dir) for scene_dir in sorted({case.scene_dir for case in cases})}
    for case in cases:
        scene = scenes[case.scene_dir]
        seen = case_view(scene, case, descriptor_image_of, registration, network)
        gt = scene.images[case.im_id].gts[case.gt_index]
        symmetry = symmetries.get(gt.obj_id, Symmetries.none())
        for method in METHODS:
            results = [
                register_templates(method, templates, seen.observation, registration, view=seen.view,
                                   rng=case_rng(registration, case))[0]
                for _ in range(repeats)
            ]  # fmt: skip
            result, seconds = results[0], min(r.seconds for r in results)
            rows[method].append((*case_errors(result, T_template_model, gt.T_camera_model, symmetry), seconds))
    out: dict[str, dict] = {}
    for method, method_rows in rows.items():
        success = [bool(deg < HEADLINE.deg and cm < HEADLINE.cm) for deg, cm, _ in method_rows]
        times = [seconds for _, _, seconds in method_rows]
        out[method] = {
            "cases": len(cases),
            "successes": int(np.sum(success)),
            "success_rate": float(np.mean(success)) if cases else float("nan"),
            "median_ms": 1000 * float(np.median(times)) if times else float("nan"),
            "mean_ms": 1000 * float(np.mean(times)) if times else float("nan"),
            "errors_deg_cm": [(deg, cm) for deg, cm, _ in method_rows],
        }
    return out


def table3_markdown(tables: dict[str, dict[str, dict]], refine: bool) -> str:
    """Table III laid out as the report's, one row per descriptor source and method (``tables``:
    descriptor source -> :func:`run_table3`'s result), the report's numbers beside ours."""
    lines = [
        f"## Global registration (the report's Table III){' with point-to-plane refinement' if refine else ''}",
        "",
        "| descriptors | method | successes | success rate | median ms / registration | report: successes of 30 | report: ms |",
        "| --- | --- | --- | --- | --- | --- | --- |",
    ]
    for source, table in tables.items():
        for method, row in table.items():
            report = REPORT_TABLE3.get(method)
            lines.append(
                f"| {source} | {method} | {row['successes']}/{row['cases']} | {row['success_rate']:.3f} | {row['median_ms']:.1f} | "
                f"{report[0] if report else '-'} | {report[1] if report else '-'} |"
            )
    return "\n".join(lines) + "\n"
