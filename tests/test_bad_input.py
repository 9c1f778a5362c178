"""Every stage's bad input, through the CLI on a copy of the ci pipeline's results: one corrupted,
missing or mismatched input, and the stage stops with exit code 2 and an error naming the file (or
setting) and what was expected, leaving none of its outputs behind."""

import shutil
from pathlib import Path

import numpy as np
import pytest

from shoepose.cli import main
from shoepose.io.images import write_depth_m


def _garbage(path: Path) -> None:
    path.write_bytes(b"\x89PNG this is not an image")


def _truncate(path: Path) -> None:
    path.write_bytes(path.read_bytes()[:200])


def _first(pattern: str):
    def pick(results: Path) -> Path:
        return sorted(results.glob(pattern))[0]

    return pick


def _zero_depth(scene: Path) -> None:
    for depth in (scene / "processed" / "images").glob("*_depth.png"):
        write_depth_m(depth, np.zeros((120, 160)))


# command, the input to break, how, the stage's outputs (removed first), what the error says, extra overrides
CASES = {
    "render-single: corrupt mesh": (
        "render-single",
        _first("objects/models/obj_*.ply"),
        _garbage,
        ["scenes/single", "scenes/single_contact_sheet.png"],
        "obj_000001.ply",
        [],
    ),
    "composite-coco: corrupt image": (
        "composite-coco",
        _first("scenes/single/*/processed/images/000000_rgb.png"),
        _garbage,
        ["coco"],
        "000000_rgb.png",
        [],
    ),
    "composite-coco: missing mask": (
        "composite-coco",
        _first("scenes/single/*/processed/image_masks/000001_mask.png"),
        Path.unlink,
        ["coco"],
        "000001_mask.png",
        [],
    ),
    "train-maskrcnn: corrupt annotations": (
        "train-maskrcnn",
        _first("coco/train/annotations.json"),
        _truncate,
        ["maskrcnn"],
        "annotations.json",
        [],
    ),
    "eval-maskrcnn: model of another config": (
        "eval-maskrcnn",
        _first("maskrcnn/model.pt"),
        None,
        [
            "maskrcnn/coco_eval_val.json",
            "maskrcnn/coco_eval_clutter.json",
            "maskrcnn/tables.md",
            "maskrcnn/overlays.png",
        ],
        "trained with another architecture",
        ["maskrcnn.mask_head_channels=[64]"],
    ),
    "optimize-slic: corrupt crops": (
        "optimize-slic",
        _first("slic/crops.npz"),
        _truncate,
        ["slic/search.json"],
        "crops.npz",
        [],
    ),
    "eval-descriptors: corrupt model": (
        "eval-descriptors",
        _first("descriptors/model.pt"),
        _truncate,
        ["descriptors/eval.json"],
        "model.pt",
        [],
    ),
    "fuse-template: zero depth": (
        "fuse-template",
        _first("scenes/single/scene_0000_*"),
        _zero_depth,
        ["templates"],
        "scene_0000_",
        [],
    ),
    "estimate-poses: corrupt depth": (
        "estimate-poses",
        _first("scenes/clutter/000000/depth/000000.png"),
        _garbage,
        ["poses"],
        "depth/000000.png",
        [],
    ),
    "evaluate-poses: malformed results": (
        "evaluate-poses",
        _first("poses/multilink-gt-oracle.csv"),
        lambda p: p.write_text("scene_id,im_id\n1,2\n"),
        ["eval"],
        "multilink-gt-oracle.csv",
        [],
    ),
}


@pytest.fixture(scope="module")
def pristine(pipeline):
    return pipeline / "results" / "ci"


@pytest.mark.parametrize("case", list(CASES))
def test_stage_stops_on_bad_input(case, pristine, tmp_path, mlflow_uri, monkeypatch, capsys):
    command, pick, damage, outputs, expected, overrides = CASES[case]
    results = tmp_path / "ci"
    shutil.copytree(pristine, results, ignore=shutil.ignore_patterns("train_state"))  # no stage reads the checkpoints
    for output in outputs:
        path = results / output
        shutil.rmtree(path) if path.is_dir() else path.unlink()
    if damage is not None:
        damage(pick(results))
    monkeypatch.setenv("MLFLOW_TRACKING_URI", mlflow_uri)
    with pytest.raises(SystemExit) as stopped:
        main([command, "profile=ci", f"results_root={tmp_path}", *overrides])
    assert stopped.value.code == 2
    error = capsys.readouterr().err
    assert f"shoepose {command}: error:" in error and expected in error, error
    assert not any((results / output).exists() for output in outputs)
    assert not list(results.rglob("*.partial"))
