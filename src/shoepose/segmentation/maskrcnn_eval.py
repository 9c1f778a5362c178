"""The ``eval_maskrcnn`` stage: the trained Mask R-CNN scored with COCOeval on two test sets.

(a) the composite val set (the report's Tables I and II: synthetic composites of held-out shoes),
(b) the rendered clutter scenes (real occlusion, shoes on their side, stacking: what the report
could not measure), with ground truth from their visible masks.

(c) optionally, images with no shoe in them (``eval_maskrcnn.shoe_free_dir``): every detection
the pose stages would take there (score at least ``detection.score_threshold``, duplicates
dropped) is a false one.

Writes ``coco_eval_val.json`` and ``coco_eval_clutter.json`` (the twelve numbers for bbox and segm,
the inference time, the image and instance counts), ``shoe_free.json`` (the detections per
shoe-free image; none without a folder), ``tables.md`` (the four tables, the report's numbers beside
the composite ones, and the shoe-free count) and ``overlays.png`` (predicted masks on a few images
of each).
"""

from __future__ import annotations

import logging
import time
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

from shoepose.config import DetectionConfig, EvalMaskRCNNConfig, MaskRCNNConfig  # noqa: E402
from shoepose.errors import DataFileError  # noqa: E402
from shoepose.io.coco import bop_scenes_to_coco, read_coco  # noqa: E402
from shoepose.io.images import atomic_write_text, read_rgb, resize_to_width, write_json  # noqa: E402
from shoepose.segmentation.coco_eval import REPORT_TABLES, coco_evaluate, detection_results, format_table  # noqa: E402
from shoepose.segmentation.maskrcnn import Detection, drop_duplicates, load_maskrcnn, predict  # noqa: E402
from shoepose.visualization import save_figure  # noqa: E402

log = logging.getLogger(__name__)


def first_images(dataset: dict, count: int) -> dict:
    """The COCO dataset dict cut to its first ``count`` images (file order) and their annotations."""
    kept = dataset["images"][:count]
    kept_ids = {image["id"] for image in kept}
    return {**dataset, "images": kept, "annotations": [a for a in dataset["annotations"] if a["image_id"] in kept_ids]}


def evaluate_set(
    model, name: str, ground_truth: dict, paths: list[Path], score_threshold: float, mask_threshold: float
):
    """COCOeval of ``model`` on the images at ``paths`` (one per ``ground_truth`` image, same order):
    the summary (counts, inference ms per image, the twelve numbers for bbox and segm) and each
    image's (rgb, detections)."""
    results, seconds, examples = [], [], []
    for image, path in tqdm(list(zip(ground_truth["images"], paths)), desc=f"eval_maskrcnn {name}", unit="image"):
        rgb = read_rgb(path)
        start = time.perf_counter()
        detections = predict(model, rgb, score_threshold, mask_threshold)
        seconds.append(time.perf_counter() - start)
        results += detection_results(
            image["id"], [d.score for d in detections], [d.box_xyxy for d in detections], [d.mask for d in detections]
        )
        examples.append((rgb, detections))
    stats = coco_evaluate(ground_truth, results)
    summary = {
        "images": len(paths),
        "instances": len(ground_truth["annotations"]),
        "detections": len(results),
        "inference_ms_per_image": 1000 * float(np.mean(seconds)) if seconds else 0.0,
        **stats,
    }
    return summary, examples


def overlay(rgb: np.ndarray, detections: list[Detection], threshold: float) -> np.ndarray:
    """(H, W, 3) float image: each detection at or above ``threshold`` tinted in its own colour."""
    image = rgb.astype(np.float64) / 255.0
    palette = plt.get_cmap("tab10")
    for k, detection in enumerate(d for d in detections if d.score >= threshold):
        colour = np.array(palette(k % 10)[:3])
        image[detection.mask] = 0.45 * image[detection.mask] + 0.55 * colour
    return image


IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")


def shoe_free_detections(
    model, image_dir: Path, width: int, detection: DetectionConfig
) -> tuple[dict, list[tuple[np.ndarray, list[Detection]]]]:
    """The detections the pose stages would take on each image of ``image_dir`` (none shows a shoe),
    each image first resized to ``width`` pixels wide as ``shoepose predict`` does.

    Returns {"images": {file name: [score, ...]}, "detections": total} and each image's (resized
    rgb, detections). DataFileError when the folder is missing or holds no PNG or JPEG image.
    """
    paths = (
        sorted(p for p in Path(image_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if Path(image_dir).is_dir()
        else []
    )
    if not paths:
        raise DataFileError(
            image_dir, "eval_maskrcnn.shoe_free_dir: expected a folder of PNG or JPEG images, found none"
        )
    scores, examples = {}, []
    for path in tqdm(paths, desc="eval_maskrcnn shoe-free", unit="image"):
        rgb = resize_to_width(read_rgb(path), width)
        kept = drop_duplicates(
            predict(model, rgb, detection.score_threshold, detection.mask_threshold), detection.duplicate_mask_iou
        )
        scores[path.name] = [round(d.score, 4) for d in kept]
        examples.append((rgb, kept))
    return {"images": scores, "detections": sum(len(s) for s in scores.values())}, examples


def evaluate_maskrcnn(
    model_path: Path,
    maskrcnn: MaskRCNNConfig,
    detection: DetectionConfig,
    cfg: EvalMaskRCNNConfig,
    coco_val_dir: Path,
    clutter_dir: Path,
    out_dir: Path,
) -> dict[str, float]:
    """Score the model on the composite val set and the clutter scenes; returns flat metrics."""
    model, _ = load_maskrcnn(model_path, expected_cfg=maskrcnn)
    val = first_images(read_coco(Path(coco_val_dir) / "annotations.json"), cfg.max_val_images)
    val_paths = [Path(coco_val_dir) / image["file_name"] for image in val["images"]]
    clutter, clutter_paths = bop_scenes_to_coco(Path(clutter_dir), cfg.min_visible_pixels)

    summaries, figure_rows = {}, []
    for name, ground_truth, paths in (("val", val, val_paths), ("clutter", clutter, clutter_paths)):
        summary, examples = evaluate_set(
            model, name, ground_truth, paths, cfg.score_threshold, detection.mask_threshold
        )
        summaries[name] = summary
        write_json(Path(out_dir) / f"coco_eval_{name}.json", summary)
        figure_rows.append((name, examples[: cfg.overlay_images]))

    shoe_free = {"images": {}, "detections": 0}
    if cfg.shoe_free_dir is not None:
        shoe_free, examples = shoe_free_detections(model, Path(cfg.shoe_free_dir), val["images"][0]["width"], detection)
        figure_rows.append(("shoe-free", examples[: cfg.overlay_images]))
    write_json(Path(out_dir) / "shoe_free.json", shoe_free)

    tables = ["# Mask R-CNN: COCO evaluation", ""]
    for name, title in (("val", "composite val set"), ("clutter", "rendered clutter scenes")):
        for iou_type, label in (("bbox", "Bounding box"), ("segm", "Segmentation")):
            report = REPORT_TABLES[iou_type] if name == "val" else None
            tables.append(format_table(summaries[name][iou_type], f"{label} metric on the {title}", report))
    if cfg.shoe_free_dir is not None:
        tables.append(
            f"Shoe-free images (`{cfg.shoe_free_dir}`): {shoe_free['detections']} detections at score >= "
            f"{detection.score_threshold} in {len(shoe_free['images'])} images (every one is false).\n"
        )
    atomic_write_text(Path(out_dir) / "tables.md", "\n".join(tables))

    columns = max(len(examples) for _, examples in figure_rows)
    fig, axes = plt.subplots(len(figure_rows), columns, figsize=(3.2 * columns, 2.6 * len(figure_rows)), squeeze=False)
    for ax_row, (name, examples) in zip(axes, figure_rows):
        for ax in ax_row:
            ax.axis("off")
        for ax, (rgb, detections) in zip(ax_row, examples):
            ax.imshow(overlay(rgb, detections, detection.score_threshold))
            shown = sum(d.score >= detection.score_threshold for d in detections)
            ax.set_title(f"{name}: {shown} detections at score >= {detection.score_threshold}", fontsize=8)
    save_figure(fig, Path(out_dir) / "overlays.png")

    metrics = {
        "shoe_free_images": float(len(shoe_free["images"])),
        "shoe_free_detections": float(shoe_free["detections"]),
    }
    for name, summary in summaries.items():
        metrics[f"{name}_inference_ms_per_image"] = summary["inference_ms_per_image"]
        for iou_type in ("bbox", "segm"):
            for stat, value in summary[iou_type].items():
                metrics[f"{name}_{iou_type}_{stat}"] = value
    return metrics
