"""The ``evaluate_poses`` stage: the ablation over masks x descriptors x method, and Table III.

Writes into ``out_dir``: ``pose_metrics.json`` (per combination: success rates overall, for
instances at least 30 % visible and by visible fraction, median errors, time; per instance
records; the paired comparisons of ``MASK_COMPARISONS``; Table III per descriptor source),
``tables.md`` (the ablation, the paired comparisons and Table III as tables),
``error_curves.png`` (cumulative rotation and translation error, one line per combination) and
``overlays.png`` (the template at its estimated poses projected onto a few images, the truth beside
it: the report's Figures 11 and 12).
"""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shoepose.config import (  # noqa: E402
    DescriptorsConfig,
    EstimatePosesConfig,
    EvaluatePosesConfig,
    RegistrationSourcesConfig,
)
from shoepose.descriptors.network import load_descriptor_net  # noqa: E402
from shoepose.errors import DataFileError  # noqa: E402
from shoepose.evaluation.pose_evaluation import (  # noqa: E402
    HEADLINE,
    THRESHOLDS,
    InstanceResult,
    evaluate_estimates,
    paired_comparison,
    rates_by_visibility,
    results_as_records,
    success_rates,
)
from shoepose.evaluation.table3 import (  # noqa: E402
    network_descriptor_images,
    oracle_descriptor_image,
    run_table3,
    select_cases,
    table3_markdown,
)
from shoepose.geometry.camera import project  # noqa: E402
from shoepose.geometry.symmetry import Symmetries  # noqa: E402
from shoepose.geometry.transforms import invert_transform, transform_points  # noqa: E402
from shoepose.io.bop import read_bop_scene  # noqa: E402
from shoepose.io.bop_results import read_bop_results  # noqa: E402
from shoepose.io.images import atomic_write_text, read_json, write_json  # noqa: E402
from shoepose.pose.combinations import Combination, combinations  # noqa: E402
from shoepose.pose.pipeline import class_templates, registration_for_source  # noqa: E402
from shoepose.synth.objects import load_objects  # noqa: E402
from shoepose.visualization import save_figure  # noqa: E402

MIN_VISIBLE = 0.3  # the "visible fraction >= 0.3" column
ADDS_POINTS = 1000  # model vertices used for ADD-S (every k-th)
# The questions the report left open, as paired comparisons of two mask sources on the same
# instances (same descriptors and method): does SLIC help, does segmentation matter at all, and
# what the masks still cost against the true ones.
MASK_COMPARISONS = (("maskrcnn_slic", "maskrcnn"), ("maskrcnn", "none"), ("gt", "maskrcnn_slic"))


def models_for_scoring(
    models_dir: Path, models_info_path: Path
) -> tuple[dict[int, np.ndarray], dict[int, float], dict[int, Symmetries]]:
    """Per obj_id: up to about ``ADDS_POINTS`` mesh vertices (N, 3) metres (for ADD-S, MSSD, MSPD),
    the diameter in metres and the symmetries of its ``models_info.json`` entry."""
    meshes = load_objects(Path(models_dir))
    info = read_json(models_info_path)
    points = {obj_id: m.vertices_m[:: max(1, len(m.vertices_m) // ADDS_POINTS)] for obj_id, m in meshes.items()}
    diameters = {obj_id: float(info[str(obj_id)]["diameter"]) / 1000.0 for obj_id in meshes}
    symmetries = {}
    for obj_id in meshes:
        try:
            symmetries[obj_id] = Symmetries.from_models_info(info[str(obj_id)])
        except ValueError as error:
            raise DataFileError(Path(models_info_path), f"object {obj_id}: {error}") from None
    return points, diameters, symmetries


def ablation_markdown(rows: dict[str, dict], class_plural: str) -> str:
    """The ablation as a Markdown table, one row per combination; ``class_plural`` names the objects ("shoes")."""
    head = ["combination", "instances"] + [f"{t.deg:g} deg, {t.cm:g} cm" for t in THRESHOLDS]
    head += [
        f"{HEADLINE.deg:g} deg, {HEADLINE.cm:g} cm (visible >= {MIN_VISIBLE:g})",
        "ADD-S < 0.1 d",
        "median deg",
        "median cm",
        "s / image",
    ]
    lines = [
        "## Pose estimation on the clutter scenes: success rates",
        "",
        f"BOP's rule: of each image's estimates the n best-scoring count (n: its {class_plural}), matched greedily "
        "by score, each to a free instance it fits within the criterion; medians are of the errors matched without "
        "a criterion. Rotation and translation errors are symmetry-aware (against the nearest of the true pose's "
        "look-alikes under the model's symmetries); the plain ones, MSSD and MSPD are in pose_metrics.json.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    for name, row in rows.items():
        every, visible = row["all"], row[f"visible_{MIN_VISIBLE:g}"]
        cells = [name, f"{every['instances']:.0f}"] + [f"{every['success_' + t.name]:.3f}" for t in THRESHOLDS]
        cells += [
            f"{visible['success_' + HEADLINE.name]:.3f}",
            f"{every['success_adds_0.1d']:.3f}",
            f"{every['median_rotation_error_deg']:.1f}",
            f"{every['median_translation_error_cm']:.1f}",
            f"{row['seconds_per_image']:.2f}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def error_curves_figure(results: dict[str, list[InstanceResult]], path: Path) -> None:
    """Cumulative rotation and translation error over all instances (unmatched ones never succeed)."""
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    for name, instance_results in results.items():
        n = len(instance_results)
        for ax, attr in zip(axes, ("rotation_error_deg", "translation_error_cm")):
            values = np.sort([getattr(r, attr) for r in instance_results if r.matched])
            if n and len(values):
                ax.plot(values, np.arange(1, len(values) + 1) / n, label=name, linewidth=1.1)
    for ax, label, limit in zip(axes, ("rotation error (deg)", "translation error (cm)"), (45, 10)):
        ax.set_xlim(0, limit)
        ax.set_ylim(0, 1)
        ax.set_xlabel(label)
        ax.set_ylabel("fraction of instances")
        ax.grid(alpha=0.3)
    axes[1].legend(fontsize=6, ncol=2)
    save_figure(fig, path)


def overlays_figure(
    name: str,
    estimates_csv: Path,
    clutter_dir: Path,
    template_points_m: np.ndarray,
    T_template_model: np.ndarray,
    model_points_m: dict[int, np.ndarray],
    count: int,
    path: Path,
    class_plural: str,
) -> None:
    """For ``count`` images: the template at each estimated pose and fitted scale (left) and the true
    meshes (right, titled with ``class_plural``), projected onto the RGB image; the report's Figures
    11 and 12 in 2-D."""
    estimates = read_bop_results(estimates_csv)
    keys = sorted({(e.scene_id, e.im_id) for e in estimates})[:count]
    if not keys:  # nothing estimated at all: show the first images with their truth alone
        keys = [
            (int(d.name), im_id)
            for d in sorted(p for p in Path(clutter_dir).iterdir() if p.is_dir())
            for im_id in read_bop_scene(d).images
        ][:count]
    fig, axes = plt.subplots(len(keys), 2, figsize=(8, 3.1 * len(keys)), squeeze=False)
    palette = plt.get_cmap("tab10")
    template_points_model_m = transform_points(invert_transform(T_template_model), template_points_m)
    for (scene_id, im_id), (ax_est, ax_gt) in zip(keys, axes):
        scene = read_bop_scene(Path(clutter_dir) / f"{scene_id:06d}")
        image = scene.images[im_id]
        rgb = scene.rgb(im_id)
        for ax in (ax_est, ax_gt):
            ax.imshow(rgb)
            ax.set_xlim(0, rgb.shape[1])
            ax.set_ylim(rgb.shape[0], 0)
            ax.axis("off")
        mine = [e for e in estimates if (e.scene_id, e.im_id) == (scene_id, im_id)]
        for k, e in enumerate(mine):
            uv, _ = project(image.camera, transform_points(e.T_camera_model, e.scale * template_points_model_m))
            ax_est.scatter(uv[:, 0], uv[:, 1], s=0.3, color=palette(k % 10), alpha=0.6)
        for k, gt in enumerate(image.gts):
            uv, _ = project(image.camera, transform_points(gt.T_camera_model, model_points_m[gt.obj_id]))
            ax_gt.scatter(uv[:, 0], uv[:, 1], s=0.3, color=palette(k % 10), alpha=0.6)
        ax_est.set_title(f"{name}: scene {scene_id} image {im_id}, {len(mine)} estimates", fontsize=7)
        ax_gt.set_title(f"ground truth: {len(image.gts)} {class_plural}", fontsize=7)
    save_figure(fig, path)


def paired_rows(results: dict[str, list[InstanceResult]], estimate: EstimatePosesConfig) -> dict[str, dict]:
    """:func:`paired_comparison` at the headline threshold, over all instances and over those at least
    ``MIN_VISIBLE`` visible, for each pair of ``MASK_COMPARISONS`` whose two combinations ran, keyed
    ``"<a> vs <b>"``."""
    rows = {}
    for descriptors in estimate.descriptor_sources:
        for method in estimate.methods:
            for masks_a, masks_b in MASK_COMPARISONS:
                a, b = Combination(masks_a, descriptors, method).name, Combination(masks_b, descriptors, method).name
                if a in results and b in results:
                    every = paired_comparison(results[a], results[b])
                    visible = paired_comparison(results[a], results[b], min_visib_fract=MIN_VISIBLE)
                    rows[f"{a} vs {b}"] = {"all": every, f"visible_{MIN_VISIBLE:g}": visible}
    return rows


def paired_markdown(rows: dict[str, dict]) -> str:
    """The paired comparisons as a Markdown table, one row per pair."""
    head = [
        "a vs b",
        "instances",
        "both",
        "only a",
        "only b",
        "neither",
        "a - b",
        "p (McNemar)",
        f"a - b (visible >= {MIN_VISIBLE:g})",
        f"p (visible >= {MIN_VISIBLE:g})",
    ]
    lines = [
        f"## Paired comparisons of mask sources: success at {HEADLINE.deg:g} deg, {HEADLINE.cm:g} cm, "
        "instance by instance",
        "",
        "p: McNemar's exact test, the chance of a split of the instances only one got right at least this "
        "uneven if a and b succeeded equally often.",
        "",
        "| " + " | ".join(head) + " |",
        "|" + " --- |" * len(head),
    ]
    for name, row in rows.items():
        every, visible = row["all"], row[f"visible_{MIN_VISIBLE:g}"]
        cells = [name] + [f"{every[k]:.0f}" for k in ("instances", "both", "only_a", "only_b", "neither")]
        cells += [
            f"{every['difference']:+.3f}",
            f"{every['p_mcnemar']:.3g}",
            f"{visible['difference']:+.3f}",
            f"{visible['p_mcnemar']:.3g}",
        ]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def evaluate_poses(
    cfg: EvaluatePosesConfig,
    estimate: EstimatePosesConfig,
    registration: RegistrationSourcesConfig,
    descriptors: DescriptorsConfig,
    poses_dir: Path,
    clutter_dir: Path,
    models_dir: Path,
    models_info_path: Path,
    single_scenes_dir: Path,
    descriptor_model_path: Path,
    template_dir: Path,
    out_dir: Path,
    class_plural: str,
) -> dict[str, float]:
    """Score every results CSV of ``poses_dir``, run Table III, write the files; flat metrics.
    ``class_plural`` names the objects in the tables and figures ("shoes")."""
    model_points, diameters, symmetries = models_for_scoring(models_dir, models_info_path)
    summary = read_json(Path(poses_dir) / "summary.json")["combinations"]
    rows, all_results = {}, {}
    for combo in combinations(estimate):
        results = evaluate_estimates(
            read_bop_results(Path(poses_dir) / f"{combo.name}.csv"),
            Path(clutter_dir),
            model_points,
            diameters,
            symmetries,
        )
        all_results[combo.name] = results
        rows[combo.name] = {
            "all": success_rates(results),
            f"visible_{MIN_VISIBLE:g}": success_rates(results, MIN_VISIBLE),
            "by_visible_fraction": rates_by_visibility(results),
            "seconds_per_image": summary[combo.name]["seconds_per_image"],
            "ms_per_registration": summary[combo.name]["ms_per_registration"],
        }

    templates = class_templates(Path(template_dir), Path(single_scenes_dir), registration)
    cases = select_cases(Path(clutter_dir), cfg)
    table3 = {}
    for source in estimate.descriptor_sources:
        network = None
        if source == "oracle":
            descriptor_image_of = oracle_descriptor_image
        else:
            network = load_descriptor_net(Path(descriptor_model_path), expected_cfg=descriptors)
            descriptor_image_of = network_descriptor_images(network)
        table3[source] = run_table3(
            cases,
            descriptor_image_of,
            templates.registration[source],
            templates.T_template_model,
            registration_for_source(registration, source),
            symmetries=symmetries,
            network=network,
        )

    paired = paired_rows(all_results, estimate)
    out_dir = Path(out_dir)
    write_json(
        out_dir / "pose_metrics.json",
        {
            "ablation": rows,
            "paired": paired,
            "table3": table3,
            "instances": {name: results_as_records(results) for name, results in all_results.items()},
        },
    )
    refine = registration.oracle.refine.enabled
    tables = [ablation_markdown(rows, class_plural), paired_markdown(paired), table3_markdown(table3, refine)]
    atomic_write_text(out_dir / "tables.md", "# Pose evaluation\n\n" + "\n".join(tables))
    error_curves_figure(all_results, out_dir / "error_curves.png")
    shown = next(
        (c.name for c in combinations(estimate) if c.name == "multilink-maskrcnn_slic-don"),
        combinations(estimate)[0].name,
    )
    overlays_figure(
        shown,
        Path(poses_dir) / f"{shown}.csv",
        Path(clutter_dir),
        templates.points_m[0],
        templates.T_template_model,
        model_points,
        cfg.overlay_images,
        out_dir / "overlays.png",
        class_plural,
    )

    metrics = {}
    for name, row in rows.items():
        metrics[f"{name}.success_{HEADLINE.name}"] = row["all"][f"success_{HEADLINE.name}"]
        metrics[f"{name}.success_{HEADLINE.name}_visible_{MIN_VISIBLE:g}"] = row[f"visible_{MIN_VISIBLE:g}"][
            f"success_{HEADLINE.name}"
        ]
    for name, row in paired.items():
        key = name.replace(" vs ", "_vs_")
        metrics[f"paired.{key}.difference"] = row["all"]["difference"]
        metrics[f"paired.{key}.p_mcnemar"] = row["all"]["p_mcnemar"]
    for source, table in table3.items():
        for method, row in table.items():
            metrics[f"table3.{source}.{method}.success_rate"] = row["success_rate"]
            metrics[f"table3.{source}.{method}.median_ms"] = row["median_ms"]
    return metrics
