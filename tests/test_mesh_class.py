"""A user's own object class through the real DAG: boxes as users bring them (textured OBJ of quads
whose MTL names its texture with a trailing space, PLY with vertex colours), bad meshes at the CLI,
the DAG tracking the mesh files, and the symmetry-aware scoring of a box turned half a turn.

The tests on the box class's DAG are ``slow`` (a second ci DAG, about 2.5 minutes): ``make
test-slow`` runs them."""

from __future__ import annotations

import json
import os
import shutil
from concurrent.futures import ThreadPoolExecutor

import numpy as np
import pytest
from ci_pipeline import RULES, clean_env, planned_rules, shoepose, snakemake
from mesh_files import box_overrides, framed_texture, write_coloured_box_ply, write_textured_box_obj

from shoepose.evaluation.evaluate_poses import models_for_scoring
from shoepose.evaluation.pose_evaluation import HEADLINE, evaluate_estimates
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform
from shoepose.io.bop import read_bop_scene
from shoepose.io.bop_results import PoseEstimate


@pytest.mark.slow
def test_the_dag_runs_to_the_report_for_textured_obj_and_coloured_ply_boxes(box_pipeline):
    workdir, _ = box_pipeline
    results = workdir / "results" / "ci"
    info = json.loads((results / "objects" / "models_info.json").read_text())
    assert list(info) == ["1", "2", "3"]
    assert [info[k]["size_x"] for k in info] == pytest.approx([200, 260, 240])
    for entry in info.values():  # three side lengths: the three half turns, framed textures and one colour alike
        assert len(entry["symmetries_discrete"]) == 3 and "symmetries_continuous" not in entry
    models = results / "objects" / "models"
    assert sorted(p.name for p in models.glob("*_texture.npz")) == ["obj_000001_texture.npz", "obj_000002_texture.npz"]
    report = (results / "report.html").read_text()
    assert "across boxes" in report and "shoes" not in report.replace("shoe-free", "")
    assert "n: its boxes" in (results / "eval" / "tables.md").read_text()


@pytest.mark.slow
def test_touching_changing_adding_or_removing_a_mesh_file_reruns_objects_and_what_follows(box_pipeline):
    workdir, mesh_dir = box_pipeline
    overrides = box_overrides(mesh_dir)
    assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == set()
    saved = {f: (f.read_bytes(), f.stat()) for f in mesh_dir.iterdir()}
    os.utime(mesh_dir / "b_crate.png")  # touched, unchanged
    try:
        assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == RULES
        write_textured_box_obj(mesh_dir, "b_crate", [260, 150, 90], framed_texture(border=5))  # a new texture
        assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == RULES
    finally:
        for f, (data, stat) in saved.items():
            f.write_bytes(data)
            os.utime(f, ns=(stat.st_atime_ns, stat.st_mtime_ns))
    extra = mesh_dir / "d_box.ply"
    write_coloured_box_ply(extra, [180, 180, 60], (0.8, 0.7, 0.1))
    try:
        assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == RULES
    finally:
        extra.unlink()
    moved = mesh_dir.parent / "c_box.ply"
    shutil.move(mesh_dir / "c_box.ply", moved)
    try:
        assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == RULES
    finally:
        shutil.move(moved, mesh_dir / "c_box.ply")
    assert planned_rules(snakemake(workdir, "-n", overrides=overrides)) == set()


@pytest.mark.slow
def test_a_half_turned_box_is_a_success_when_symmetry_aware(box_pipeline):
    """Every box of the ci clutter scenes estimated at its true pose turned half a turn about its
    z axis: each a success, its plain rotation error 180 degrees."""
    workdir, _ = box_pipeline
    results = workdir / "results" / "ci"
    clutter = results / "scenes" / "clutter"
    half_turn = make_transform(axis_angle_to_matrix([0, 0, 1], np.pi), np.zeros(3))
    estimates = [
        PoseEstimate(int(d.name), im_id, gt.obj_id, 1.0 - 0.1 * g, gt.T_camera_model @ half_turn, 0.0)
        for d in sorted(p for p in clutter.iterdir() if p.is_dir())
        for im_id, image in read_bop_scene(d).images.items()
        for g, gt in enumerate(image.gts)
    ]
    scoring = models_for_scoring(results / "objects" / "models", results / "objects" / "models_info.json")
    scored = evaluate_estimates(estimates, clutter, *scoring)
    assert scored and all(r.success(HEADLINE) for r in scored)
    assert all(r.rotation_error_deg < 1e-3 and r.rotation_error_plain_deg == pytest.approx(180) for r in scored)
    assert all(r.mssd_m < 1e-6 for r in scored)
    plain = evaluate_estimates(estimates, clutter, *scoring[:2])  # no symmetries: the plain errors decide
    assert not any(r.success(HEADLINE) for r in plain)


BAD_MESHES = {  # the problem, and what the one error line says
    "no faces": "has no faces",
    "missing texture": "which is not there",
    "NaN vertices": "non-finite vertices",
    "10 km": "objects.mesh_scale_to_m",
}


def _bad_mesh_dir(folder, problem: str):
    """A mesh folder of one good PLY box and one OBJ crate with ``problem``; the file the error must name."""
    write_coloured_box_ply(folder.mkdir(parents=True) or folder / "a_good.ply", [200, 100, 80], (0.5, 0.5, 0.5))
    bad = write_textured_box_obj(folder, "b_bad", [200, 100, 80], framed_texture())
    if problem == "no faces":
        bad.write_text("\n".join(line for line in bad.read_text().splitlines() if not line.startswith("f ")) + "\n")
    elif problem == "missing texture":
        (folder / "b_bad.png").unlink()
        return folder / "b_bad.png"
    elif problem == "NaN vertices":
        bad.write_text(bad.read_text().replace("v 0.0 0.0 0.0", "v nan 0.0 0.0"))
    else:
        bad.write_text(bad.read_text().replace("v 200.0", "v 10000000.0"))
    return bad


def test_a_bad_mesh_is_exit_code_2_and_one_line_naming_it(tmp_path, mlflow_uri):
    env = clean_env()
    env["MLFLOW_TRACKING_URI"] = mlflow_uri

    def run(problem: str):
        folder = tmp_path / problem.replace(" ", "_")
        named = _bad_mesh_dir(folder / "meshes", problem)
        overrides = [
            f"results_root={folder / 'results'}",
            "objects.source=mesh_dir",
            f"objects.mesh_dir={folder / 'meshes'}",
        ]
        return named, shoepose("objects", "profile=ci", *overrides, "objects.mesh_scale_to_m=0.001", env=env)

    with ThreadPoolExecutor(max_workers=2) as pool:  # each run is one CPU-bound process: two at a time
        for (problem, expected), (named, result) in zip(BAD_MESHES.items(), pool.map(run, BAD_MESHES)):
            assert result.returncode == 2, (problem, result.stderr)
            errors = [line for line in result.stderr.splitlines() if "error" in line.lower()]
            assert len(errors) == 1 and "Traceback" not in result.stderr, (problem, result.stderr)
            assert expected in errors[0] and str(named) in errors[0], (problem, errors[0])
