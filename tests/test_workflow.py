"""The Snakemake DAG and the CLI on the ci profile, run for real into tmp_path."""

import json
import re
import subprocess
from concurrent.futures import ThreadPoolExecutor
from dataclasses import replace

import mlflow
import numpy as np
import open3d as o3d
import pytest
from ci_pipeline import REALDATA, REPO, RULES, SNAKEMAKE, clean_env, planned_rules, shoepose, snakemake

from shoepose.config import read_config
from shoepose.descriptors.network import descriptor_channels
from shoepose.io.bop_results import read_bop_results, scales_path
from shoepose.pose.pipeline import estimate_poses


def test_dry_run_lists_every_rule(tmp_path):
    result = snakemake(tmp_path, "-n")
    assert result.returncode == 0, result.stderr
    assert planned_rules(result) == RULES


def test_clutter_pairs_make_the_descriptor_training_wait_for_the_clutter_scenes(tmp_path):
    def upstream(overrides: str) -> set[str]:
        result = snakemake(tmp_path, "-n", "train_descriptors", overrides=overrides)
        assert result.returncode == 0, result.stderr
        return planned_rules(result)

    assert "render_clutter_train" not in upstream("profile=ci")
    assert "render_clutter_train" in upstream("profile=ci,descriptors.pair_mix.clutter=1")


def test_lint_is_clean():
    result = subprocess.run(
        [str(SNAKEMAKE), "-s", str(REPO / "Snakefile"), "--lint", "--config", "overrides=[profile=ci]"],
        capture_output=True,
        text=True,
        env=clean_env(),
        cwd=REPO,
        timeout=300,
    )
    assert result.returncode == 0, result.stdout + result.stderr


def test_slurm_profile_plans_every_rule_with_its_resources(tmp_path):
    result = snakemake(tmp_path, "-n", "--profile", str(REPO / "workflow" / "profiles" / "slurm"))
    assert result.returncode == 0, result.stderr
    assert planned_rules(result) == RULES
    for rule in ("train_maskrcnn", "train_descriptors"):
        block = re.search(rf"^rule {rule}:\n(.*?)\n\[", result.stdout + result.stderr, flags=re.M | re.S).group(1)
        assert re.search(r"resources:.*\bgpu=1\b", block) and "cpus_per_task=8" in block


def test_bad_override_stops_before_any_rule(tmp_path):
    result = snakemake(tmp_path, "-n", overrides="profile=ci,render.camera.width=3")
    assert result.returncode != 0
    assert "render.camera.width = 3: expected a value >= 16" in result.stdout + result.stderr


def test_pipeline_writes_every_output(pipeline):
    results = pipeline / "results" / "ci"
    assert (results / "config.yaml").read_text().startswith("profile_name: ci")
    assert len(list((results / "objects" / "models").glob("obj_*.ply"))) == 3
    assert (results / "objects" / "models_info.json").is_file()
    single = sorted(p for p in (results / "scenes" / "single").iterdir() if p.is_dir())
    assert len(single) == 3 and all((p / "processed" / "images" / "pose_data.yaml").is_file() for p in single)
    clutter = sorted(p for p in (results / "scenes" / "clutter").iterdir() if p.is_dir())
    assert len(clutter) == 2 and all((p / "scene_gt.json").is_file() for p in clutter)
    clutter_train = sorted(p for p in (results / "scenes" / "clutter_train").iterdir() if p.is_dir())
    assert len(clutter_train) == 2
    rendered_train_images = sum(len(list((p / "rgb").glob("*.png"))) for p in clutter_train)
    composites = read_config(results / "config.yaml").composite_coco
    train_images = composites.num_train + composites.photo_negatives + rendered_train_images
    assert len(list((results / "coco" / "train" / "images").glob("*.png"))) == train_images
    assert (results / "maskrcnn" / "model.pt").is_file()
    for split in ("val", "clutter"):
        evaluation = json.loads((results / "maskrcnn" / f"coco_eval_{split}.json").read_text())
        assert set(evaluation["segm"]) >= {"AP", "AP50"} and evaluation["images"] > 0
    assert "Segmentation metric on the rendered clutter scenes" in (results / "maskrcnn" / "tables.md").read_text()
    search = json.loads((results / "slic" / "search.json").read_text())
    assert search["n_crops"] == len(np.load(results / "slic" / "crops.npz")["rgb"])
    assert (results / "slic" / "loss_curve.png").stat().st_size > 0
    descriptors = json.loads((results / "descriptors" / "eval.json").read_text())
    assert descriptors["within_scene"]["matches"] > 0 and descriptors["across_instances"]["matches"] > 0
    template_points = np.asarray(o3d.io.read_point_cloud(str(results / "templates" / "template.ply")).points)
    assert len(template_points) > 0
    descriptors_cfg = read_config(results / "config.yaml").descriptors
    channels = descriptor_channels(descriptors_cfg.descriptor_dim, descriptors_cfg.object_coordinates)
    assert np.load(results / "templates" / "descriptors.npy").shape == (len(template_points), channels)
    poses = json.loads((results / "poses" / "summary.json").read_text())["combinations"]
    assert len(poses) == 16 and all((results / "poses" / f"{name}.csv").is_file() for name in poses)
    assert poses["multilink-gt-oracle"]["registrations"] > 0
    assert poses["multilink-gt-don"]["rejected_detections"] == 0  # true masks are not size-checked
    don = read_config(results / "config.yaml").registration.don  # DON's rows fit the template's size
    fitted = [e.scale for e in read_bop_results(results / "poses" / "multilink-gt-don.csv")]
    assert all(scales_path(results / "poses" / f"{name}.csv").is_file() for name in poses)
    assert fitted and all(don.multilink.scale_min <= s <= don.multilink.scale_max for s in fitted)
    metrics = json.loads((results / "eval" / "pose_metrics.json").read_text())
    assert set(metrics["ablation"]) == set(poses) and set(metrics["table3"]) == {"don", "oracle"}
    assert all(set(table) == {"feature_icp", "multilink"} for table in metrics["table3"].values())
    assert "multilink-maskrcnn_slic-don vs multilink-maskrcnn-don" in metrics["paired"] and len(metrics["paired"]) == 12
    assert "Table III" in (results / "eval" / "tables.md").read_text()
    assert "Paired comparisons of mask sources" in (results / "eval" / "tables.md").read_text()
    for sheet in (
        "objects/models_sheet.png",
        "scenes/single_contact_sheet.png",
        "scenes/clutter_contact_sheet.png",
        "maskrcnn/overlays.png",
        "descriptors/descriptor_images.png",
        "templates/template.png",
        "eval/overlays.png",
        "eval/error_curves.png",
    ):
        assert (results / sheet).stat().st_size > 10_000
    assert (results / "report.html").stat().st_size > 100_000
    for rule in RULES:
        assert (results / "logs" / f"{rule}.log").is_file()
        assert (results / "benchmarks" / f"{rule}.tsv").read_text().startswith("s\th:m:s\tmax_rss")
    assert not list(results.rglob("*.partial"))


def test_pipeline_logs_one_mlflow_run_per_stage(pipeline):
    client = mlflow.tracking.MlflowClient(f"sqlite:///{pipeline}/results/mlflow.db")
    experiment = client.get_experiment_by_name("shoepose")
    runs = client.search_runs([experiment.experiment_id])
    assert sorted(r.info.run_name for r in runs) == sorted(RULES)
    assert {r.info.status for r in runs} == {"FINISHED"}
    assert len({r.data.tags["shoepose.pipeline_run_id"] for r in runs}) == 1
    render = next(r for r in runs if r.info.run_name == "render_single")
    assert render.data.params["render.camera.width"] == "160"
    assert render.data.metrics["frames"] == 12
    assert [a.path for a in client.list_artifacts(render.info.run_id)] == ["single_contact_sheet.png"]


def test_parallel_jobs_lose_no_run_and_no_metric(pipeline):
    """With --cores 2 stages log to the one SQLite store at the same time: every run is there (above)
    and so is every step of every training curve."""
    client = mlflow.tracking.MlflowClient(f"sqlite:///{pipeline}/results/mlflow.db")
    runs = client.search_runs([client.get_experiment_by_name("shoepose").experiment_id])
    spans = sorted((r.info.start_time, r.info.end_time) for r in runs)
    assert any(start < previous_end for (_, previous_end), (start, _) in zip(spans, spans[1:])), (
        "no two stages overlapped"
    )
    by_name = {r.info.run_name: r for r in runs}
    for stage, key in (("train_descriptors", "loss"), ("train_maskrcnn", "loss")):
        run = by_name[stage]
        iterations = int(run.data.params[f"{stage.removeprefix('train_')}.iterations"])
        steps = sorted(m.step for m in client.get_metric_history(run.info.run_id, key) if m.step > 0)  # 0: the summary
        assert steps == list(range(1, iterations + 1)), (stage, steps)
    for run in runs:
        assert run.data.metrics, f"{run.info.run_name} logged no metric"


def test_estimate_poses_gives_in_one_process_what_its_workers_gave(pipeline, tmp_path):
    """The DAG ran estimate_poses with --cores 2, two worker processes; one process gives the same
    estimates (every image draws from its own seeded generator)."""
    results = pipeline / "results" / "ci"
    client = mlflow.tracking.MlflowClient(f"sqlite:///{pipeline}/results/mlflow.db")
    runs = client.search_runs(
        [client.get_experiment_by_name("shoepose").experiment_id], "attributes.run_name = 'estimate_poses'"
    )
    assert runs[0].data.params["workers"] == "2"
    config = read_config(results / "config.yaml")
    cfg = replace(config.estimate_poses, mask_sources=["gt"], descriptor_sources=["oracle"], methods=["multilink"])
    args = (
        cfg,
        config.registration,
        config.maskrcnn,
        config.detection,
        config.slic,
        config.descriptors,
        results / "scenes" / "clutter",
        results / "scenes" / "single",
        results / "maskrcnn" / "model.pt",
        results / "slic" / "search.json",
        results / "descriptors" / "model.pt",
        results / "templates",
        tmp_path,
    )
    with pytest.raises(ValueError, match="workers: expected at least 1, got 0"):
        estimate_poses(*args, workers=0)
    estimate_poses(*args, workers=1)
    alone = read_bop_results(tmp_path / "multilink-gt-oracle.csv")
    pooled = read_bop_results(results / "poses" / "multilink-gt-oracle.csv")
    assert len(alone) == len(pooled) > 0
    for a, b in zip(alone, pooled):
        assert (a.scene_id, a.im_id) == (b.scene_id, b.im_id)
        np.testing.assert_allclose([a.score, a.scale], [b.score, b.scale], atol=1e-6)
        np.testing.assert_allclose(a.T_camera_model, b.T_camera_model, atol=1e-6)


def test_nothing_to_do_then_only_the_changed_stage(pipeline):
    """A second run does nothing; a changed setting reruns its stage, those downstream and the report."""
    assert planned_rules(snakemake(pipeline, "-n")) == set()
    changed = {
        "render_clutter.num_scenes=3": {"render_clutter", "eval_maskrcnn", "estimate_poses", "evaluate_poses"},
        "render_clutter_train.num_scenes=3": {
            "render_clutter_train",
            "composite_coco",
            "train_maskrcnn",
            "eval_maskrcnn",
            "slic_crops",
            "optimize_slic",
            "estimate_poses",
            "evaluate_poses",
        },
        "eval_maskrcnn.overlay_images=1": {"eval_maskrcnn"},
        "detection.mask_threshold=0.4": {
            "eval_maskrcnn",
            "slic_crops",
            "optimize_slic",
            "estimate_poses",
            "evaluate_poses",
        },
        "slic.weight_missing=10": {"optimize_slic", "estimate_poses", "evaluate_poses"},
        "fuse_template.num_points=200": {"fuse_template", "estimate_poses", "evaluate_poses"},
        "descriptors.base_lr=0.001": {
            "train_descriptors",
            "eval_descriptors",
            "fuse_template",
            "estimate_poses",
            "evaluate_poses",
        },
        "evaluate_poses.table3_views=5": {"evaluate_poses"},
        "render.rgb_noise_std=1.0": RULES - {"objects"},
        "objects.seed=5": RULES,
    }
    with ThreadPoolExecutor(max_workers=2) as pool:  # each dry run is one CPU-bound process: two at a time
        plans = pool.map(lambda override: snakemake(pipeline, "-n", overrides=f"profile=ci,{override}"), changed)
        for (override, rules), plan in zip(changed.items(), plans):
            assert planned_rules(plan) == rules | {"report"}, override


def test_cli_runs_a_stage_and_reports_bad_settings(tmp_path, mlflow_uri):
    env = clean_env()
    env["MLFLOW_TRACKING_URI"] = mlflow_uri
    ok = shoepose("objects", "profile=ci", f"results_root={tmp_path}", "objects.num_objects=1", env=env)
    assert ok.returncode == 0, ok.stderr
    assert (tmp_path / "ci" / "objects" / "models" / "obj_000001.ply").is_file()
    bad = shoepose("objects", "profile=ci", "objects.num_objects=0", env=env)
    assert bad.returncode == 2
    assert "objects.num_objects = 0: expected a value >= 1" in bad.stderr


def test_conda_env_pins_match_pyproject():
    import tomllib

    import yaml

    pins = tomllib.loads((REPO / "pyproject.toml").read_text())["project"]["dependencies"]
    env = yaml.safe_load((REPO / "workflow" / "envs" / "shoepose.yaml").read_text())
    (pip_section,) = [d["pip"] for d in env["dependencies"] if isinstance(d, dict)]
    assert pip_section == pins


def test_cli_imports_the_real_redwood_capture(tmp_path):
    realdata = REALDATA
    if not (realdata / "RGBD" / "trajectory.log").is_file():
        pytest.skip(f"real RGB-D test data not found: {realdata / 'RGBD'}")
    from shoepose.io.don import read_don_scene

    result = shoepose(
        "import-redwood", str(realdata / "RGBD"), str(realdata / "camera_primesense.json"), str(tmp_path / "scene")
    )
    assert result.returncode == 0, result.stderr
    scene = read_don_scene(tmp_path / "scene")
    assert len(scene.frames) == 5 and scene.camera.fx == 525.0
    missing = shoepose(
        "import-redwood", str(tmp_path / "nowhere"), str(realdata / "camera_primesense.json"), str(tmp_path / "scene2")
    )
    assert missing.returncode == 2
    assert "nowhere" in missing.stderr
