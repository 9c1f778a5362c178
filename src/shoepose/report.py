"""The ``report`` stage: one self-contained HTML page of a results folder (images embedded).

Sections, in DAG order: the run (profile, each stage's wall time and memory from Snakemake's
``benchmark:`` records, the resolved config), the object class and scenes, instance segmentation
(the report's Tables I and II, on the composite val set and on the rendered clutter), the SLIC
search (Figure 9, k* and the masks before and after refinement), the descriptors (match errors,
CDFs, Figure 4), the template (Chamfer distance, Figure 3) and the poses (the ablation, Table III,
error curves, overlays, Figures 11 and 12). Numbers the report gives stand beside ours.

Every number on the page is read from the stages' own outputs; a missing output is a
:class:`~shoepose.errors.DataFileError` naming it, never a blank section. A stage run outside
Snakemake has no benchmark record: its time is shown as "not recorded".
"""

from __future__ import annotations

import base64
import csv
from dataclasses import dataclass
from datetime import UTC, datetime
from importlib import resources
from pathlib import Path

import jinja2
import markdown
from markupsafe import Markup

from shoepose.errors import DataFileError
from shoepose.io.images import atomic_write_text, read_json
from shoepose.paths import ResultPaths

STAGES = (
    "objects",
    "render_single",
    "render_clutter",
    "render_clutter_train",
    "composite_coco",
    "train_maskrcnn",
    "eval_maskrcnn",
    "slic_crops",
    "optimize_slic",
    "train_descriptors",
    "eval_descriptors",
    "fuse_template",
    "estimate_poses",
    "evaluate_poses",
)
REPORT_K_STAR = 324  # the report's optimal SLIC resolution
TEMPLATE_CHAMFER_TARGET_MM = 3.0


@dataclass(frozen=True)
class StageTime:
    """One stage's Snakemake benchmark record: wall seconds and peak resident memory (MiB); None when
    absent (no record, or Snakemake's ``NA`` for a job that ended before its first memory sample)."""

    stage: str
    seconds: float | None
    max_rss_mib: float | None


def read_stage_times(results_dir: Path) -> list[StageTime]:
    """The benchmark record of every stage of :data:`STAGES` (``benchmarks/<rule>.tsv``)."""
    paths = ResultPaths(Path(results_dir))
    times = []
    for stage in STAGES:
        path = paths.stage_benchmark(stage)
        if not path.is_file():
            times.append(StageTime(stage, None, None))
            continue
        rows = list(csv.DictReader(path.read_text().splitlines(), delimiter="\t"))
        try:
            rss = rows[-1]["max_rss"]
            times.append(StageTime(stage, float(rows[-1]["s"]), None if rss == "NA" else float(rss)))
        except (IndexError, KeyError, ValueError):
            raise DataFileError(
                path, "expected Snakemake's benchmark TSV with columns s and max_rss and one row"
            ) from None
    return times


def _stage_output(path: Path, what: str) -> Path:
    """``path``, or a DataFileError naming it when the stage that writes it has not run."""
    if not path.is_file():
        raise DataFileError(path, f"{what} not found: expected the stage that writes it to have run")
    return path


def _image(path: Path) -> str:
    """A PNG as a data URI."""
    return "data:image/png;base64," + base64.b64encode(_stage_output(path, "figure").read_bytes()).decode("ascii")


def _markdown(path: Path) -> Markup:
    """A stage's markdown tables as HTML (trusted: our own stages wrote them)."""
    text = _stage_output(path, "table").read_text()
    body = text.split("\n", 1)[1] if text.startswith("# ") else text  # the page has its own headings
    return Markup(markdown.markdown(body, extensions=["tables", "toc"], extension_configs={"toc": {"baselevel": 2}}))


def _json(path: Path) -> dict:
    return read_json(_stage_output(path, "file"))


def _slic_rows(search: dict) -> list[dict]:
    """The masks before and after refinement at k*; [] when the search had no crops (k* null)."""
    if search["k_star"] is None:
        return []
    at = search["at_k_star"]
    return [
        {"masks": name, **{k: at[key][k] for k in ("avg_loss", "mean_iou", "missing_fraction", "extra_fraction")}}
        for name, key in (("Mask R-CNN", "unrefined"), ("Mask R-CNN + SLIC at k*", "refined"))
    ]


def build_report(results_dir: Path, out_path: Path, class_plural: str) -> dict[str, float]:
    """Write the report of ``results_dir`` to ``out_path`` (atomically); a few headline numbers.
    ``class_plural`` names the objects ("shoes")."""
    results_dir = Path(results_dir)
    p = ResultPaths(results_dir)
    if not p.config_yaml.is_file():
        raise DataFileError(p.config_yaml, "not found: expected the resolved config the pipeline writes")
    config_text = p.config_yaml.read_text()
    times = read_stage_times(results_dir)
    recorded = [t.seconds for t in times if t.seconds is not None]
    search = _json(p.slic_search)
    descriptors = _json(p.descriptors_eval)
    template = _json(p.templates_dir / "template.json")
    if not isinstance(template.get("metrics"), dict):
        raise DataFileError(
            p.templates_dir / "template.json",
            "expected the fuse_template metrics under 'metrics' (rerun fuse_template)",
        )
    coco = {split: _json(p.maskrcnn_eval(split)) for split in ("val", "clutter")}

    environment = jinja2.Environment(
        autoescape=True, undefined=jinja2.StrictUndefined, trim_blocks=True, lstrip_blocks=True
    )
    page = environment.from_string(resources.files("shoepose").joinpath("report.html.j2").read_text())
    text = page.render(
        title=f"shoepose report: {results_dir.name}",
        class_plural=class_plural,
        created=datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC"),
        results_dir=str(results_dir),
        config_text=config_text,
        times=times,
        total_seconds=sum(recorded),
        all_recorded=len(recorded) == len(times),
        figures={
            "models": _image(p.models_sheet),
            "single": _image(p.single_sheet),
            "clutter": _image(p.clutter_sheet),
            "maskrcnn_loss": _image(p.maskrcnn_loss_curve),
            "maskrcnn_overlays": _image(p.maskrcnn_overlays),
            "slic_loss": _image(p.slic_dir / "loss_curve.png"),
            "slic_examples": _image(p.slic_dir / "examples.png"),
            "descriptor_loss": _image(p.descriptors_loss_curve),
            "descriptor_cdf": _image(p.descriptors_dir / "eval_cdf.png"),
            "descriptor_images": _image(p.descriptors_dir / "descriptor_images.png"),
            "template": _image(p.templates_dir / "template.png"),
            "pose_curves": _image(p.pose_eval_dir / "error_curves.png"),
            "pose_overlays": _image(p.pose_eval_dir / "overlays.png"),
        },
        maskrcnn_tables=_markdown(p.maskrcnn_tables),
        coco=coco,
        slic=search,
        slic_rows=_slic_rows(search),
        report_k_star=REPORT_K_STAR,
        descriptors=descriptors,
        template=template,
        chamfer_target_mm=TEMPLATE_CHAMFER_TARGET_MM,
        pose_tables=_markdown(p.pose_eval_dir / "tables.md"),
    )
    atomic_write_text(out_path, text)
    return {
        "stages_timed": float(len(recorded)),
        "pipeline_seconds": float(sum(recorded)),
        "report_bytes": float(len(text.encode())),
    }
