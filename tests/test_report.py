"""The report rule's page and Snakemake's own --report, from the ci pipeline's outputs."""

import json
import re
import shutil

import pytest
from ci_pipeline import RULES, snakemake

from shoepose.errors import DataFileError
from shoepose.report import STAGES, build_report

SECTIONS = ("run", "data", "segmentation", "slic", "descriptors", "template", "poses")


def test_report_has_every_section_with_the_stages_numbers(pipeline):
    results = pipeline / "results" / "ci"
    page = (results / "report.html").read_text()
    for section in SECTIONS:
        assert f'<h2 id="{section}">' in page
    assert "Bounding box metric on the composite val set" in page and "Table III" in page
    images = re.findall(r'<img src="([^"]+)"', page)
    assert len(images) == 13 and all(src.startswith("data:image/png;base64,") for src in images)  # self-contained
    search = json.loads((results / "slic" / "search.json").read_text())
    if search["k_star"] is None:  # the ci model matched no instance: the documented empty search
        assert f"No search: {search['reason']}" in page
    else:
        assert f"k* = <b>{search['k_star']}</b> (the report: 324)" in page
    template = json.loads((results / "templates" / "template.json").read_text())
    assert f"mean <b>{template['metrics']['chamfer_mean_mm']:.2f} mm</b>" in page
    assert "not recorded" not in page  # every stage ran under Snakemake, so each has its time
    assert set(STAGES) == RULES - {"report"}
    for stage in STAGES:
        assert f"<tr><td>{stage}</td>" in page


def _what_the_report_reads(pipeline, tmp_path):
    """A copy of the ci results without the scenes, composites and models (the report reads none of them)."""
    results = tmp_path / "ci"
    shutil.copytree(
        pipeline / "results" / "ci", results, ignore=shutil.ignore_patterns("scenes", "coco", "*.pt", "train_state")
    )
    shutil.copytree(
        pipeline / "results" / "ci" / "scenes", results / "scenes", ignore=shutil.ignore_patterns("[0-9]*", "scene_*")
    )
    return results


def test_report_names_a_missing_output(pipeline, tmp_path):
    results = _what_the_report_reads(pipeline, tmp_path)
    build_report(results, tmp_path / "report.html", "shoes")  # what the page needs is all there
    (results / "slic" / "search.json").unlink()
    with pytest.raises(DataFileError, match="search.json"):
        build_report(results, tmp_path / "report2.html", "shoes")
    assert not (tmp_path / "report2.html").exists()


def test_report_of_a_slic_search_and_a_template_without_ground_truth(pipeline, tmp_path):
    """The branches the ci outputs do not reach: a search that found k*, and a template fused from a
    scene without ground truth (no Chamfer distance)."""
    results = _what_the_report_reads(pipeline, tmp_path)
    search = json.loads((results / "slic" / "search.json").read_text())
    at = {"avg_loss": 1.5, "mean_iou": 0.6, "missing_fraction": 0.1, "extra_fraction": 0.2}
    search |= {
        "k_star": 50,
        "n_crops": 12,
        "sample_size": 12,
        "at_k_star": {"refined": at, "unrefined": at | {"avg_loss": 4.0}},
        "evaluations": [{"k": 0, "avg_loss": 4.0, "phase": "grid"}, {"k": 50, "avg_loss": 1.5, "phase": "grid"}],
    }
    (results / "slic" / "search.json").write_text(json.dumps(search))
    template = json.loads((results / "templates" / "template.json").read_text())
    template["metrics"] = {k: v for k, v in template["metrics"].items() if "chamfer" not in k}
    (results / "templates" / "template.json").write_text(json.dumps(template))
    (results / "benchmarks" / "objects.tsv").write_text(
        "s\th:m:s\tmax_rss\n0.4\t0:00:00\tNA\n"
    )  # ended before a memory sample
    build_report(results, tmp_path / "report.html", "shoes")
    page = (tmp_path / "report.html").read_text()
    assert "k* = <b>50</b> (the report: 324), from 2 evaluations" in page and "<td>4.000</td>" in page
    assert "No Chamfer distance" in page and "<tr><td>objects</td>" in page


def test_snakemakes_own_report(pipeline, tmp_path):
    out = tmp_path / "snakemake_report.zip"
    result = snakemake(pipeline, "--report", str(out))
    assert result.returncode == 0, result.stderr[-3000:]
    assert out.stat().st_size > 100_000
