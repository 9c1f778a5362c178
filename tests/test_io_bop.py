"""BOP layout: write/read round trip, gt_info checked by hand, and the partial-folder discipline."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform
from shoepose.io.bop import BopGt, BopSceneWriter, gt_info, read_bop_scene
from shoepose.io.images import read_json

CAMERA = PinholeCamera(width=5, height=4, fx=10.0, fy=11.0, cx=2.1, cy=1.4)

# Object 1: a 7-pixel silhouette, 3 pixels visible; no depth reading at (row 0, col 2) and (1, 1).
MASK_1 = np.array([[0, 1, 1, 0, 0], [0, 1, 1, 1, 0], [0, 0, 1, 1, 0], [0, 0, 0, 0, 0]], dtype=bool)
VISIB_1 = np.array([[0, 1, 0, 0, 0], [0, 1, 1, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 0, 0]], dtype=bool)
# Object 2: in view but fully hidden.
MASK_2 = np.array([[0, 0, 0, 0, 0], [0, 0, 0, 0, 0], [0, 0, 0, 1, 1], [0, 0, 0, 1, 1]], dtype=bool)
VISIB_2 = np.zeros((4, 5), dtype=bool)
DEPTH = np.full((4, 5), 0.8)
DEPTH[0, 2] = DEPTH[1, 1] = 0.0


def _pose(seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return make_transform(axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, np.pi)), rng.normal(size=3))


def test_gt_info_by_hand():
    info = gt_info(MASK_1, VISIB_1, DEPTH)
    assert info == {
        "bbox_obj": [1, 0, 2, 2],  # columns 1..3, rows 0..2; BOP's width is x_max - x_min
        "bbox_visib": [1, 0, 1, 1],
        "px_count_all": 7,
        "px_count_valid": 5,  # silhouette pixels with a depth reading
        "px_count_visib": 3,
        "visib_fract": 3 / 7,
    }
    hidden = gt_info(MASK_2, VISIB_2, DEPTH)
    assert hidden["bbox_obj"] == hidden["bbox_visib"] == [-1, -1, -1, -1]
    assert (hidden["px_count_all"], hidden["px_count_valid"], hidden["px_count_visib"]) == (4, 4, 0)
    assert hidden["visib_fract"] == 0.0
    empty = gt_info(np.zeros((4, 5), bool), np.zeros((4, 5), bool), DEPTH)
    assert empty["px_count_all"] == 0 and empty["visib_fract"] == 0.0


def _write_scene(scene_dir):
    rng = np.random.default_rng(0)
    written = {}
    with BopSceneWriter(scene_dir) as writer:
        for im_id in (0, 5):
            rgb = rng.integers(0, 256, size=(4, 5, 3), dtype=np.uint8)
            gts = [BopGt(obj_id=1, T_camera_model=_pose(im_id + 1)), BopGt(obj_id=2, T_camera_model=_pose(im_id + 2))]
            T_camera_world = _pose(im_id + 3)
            writer.add_image(im_id, rgb, DEPTH, CAMERA, T_camera_world, gts, [MASK_1, MASK_2], [VISIB_1, VISIB_2])
            written[im_id] = (rgb, T_camera_world, gts)
    return written


def test_round_trip(tmp_path):
    scene_dir = tmp_path / "000001"
    written = _write_scene(scene_dir)
    assert not (tmp_path / "000001.partial").exists()
    scene = read_bop_scene(scene_dir)
    assert list(scene.images) == [0, 5]
    for im_id, (rgb, T_camera_world, gts) in written.items():
        image = scene.images[im_id]
        assert image.camera == CAMERA and image.depth_scale == 1.0
        np.testing.assert_allclose(image.T_camera_world, T_camera_world, atol=1e-9)
        assert [gt.obj_id for gt in image.gts] == [1, 2]
        for read, expected in zip(image.gts, gts):
            np.testing.assert_allclose(read.T_camera_model, expected.T_camera_model, atol=1e-9)
        np.testing.assert_array_equal(scene.rgb(im_id), rgb)
        np.testing.assert_allclose(scene.depth_m(im_id), DEPTH, atol=1e-6)
        np.testing.assert_array_equal(scene.mask(im_id, 0), MASK_1)
        np.testing.assert_array_equal(scene.mask_visib(im_id, 0), VISIB_1)
        np.testing.assert_array_equal(scene.mask_visib(im_id, 1), VISIB_2)
        assert image.gt_info == [gt_info(MASK_1, VISIB_1, DEPTH), gt_info(MASK_2, VISIB_2, DEPTH)]

    on_disk = read_json(scene_dir / "scene_gt.json")["5"][0]
    assert on_disk["obj_id"] == 1
    np.testing.assert_allclose(on_disk["cam_t_m2c"], written[5][2][0].T_camera_model[:3, 3] * 1000.0)
    camera_entry = read_json(scene_dir / "scene_camera.json")["0"]
    assert camera_entry["cam_K"] == CAMERA.K.reshape(-1).tolist() and camera_entry["depth_scale"] == 1.0
    mask_png = (scene_dir / "mask_visib" / "000005_000000.png").read_bytes()
    assert mask_png.startswith(b"\x89PNG")


def test_masks_are_0_255(tmp_path):
    _write_scene(tmp_path / "scene")
    stored = cv2.imread(str(tmp_path / "scene" / "mask" / "000000_000000.png"), cv2.IMREAD_UNCHANGED)
    assert sorted(np.unique(stored).tolist()) == [0, 255]


def test_exception_leaves_no_scene(tmp_path):
    scene_dir = tmp_path / "scene"
    with pytest.raises(RuntimeError, match="renderer failed"):
        with BopSceneWriter(scene_dir) as writer:
            writer.add_image(0, np.zeros((4, 5, 3), np.uint8), DEPTH, CAMERA, np.eye(4), [], [], [])
            raise RuntimeError("renderer failed")
    assert not scene_dir.exists() and not (tmp_path / "scene.partial").exists()


def test_existing_scene_is_never_replaced(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    with pytest.raises(FileExistsError):
        BopSceneWriter(scene_dir)
    late = tmp_path / "late"
    with pytest.raises(FileExistsError):
        with BopSceneWriter(late):
            late.mkdir()  # someone else created the final folder meanwhile
    assert not (tmp_path / "late.partial").exists() and not any(late.iterdir())


def test_bad_scene_gt_names_file_and_key(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    gt_path = scene_dir / "scene_gt.json"
    gt_path.write_text(gt_path.read_text().replace('"cam_R_m2c"', '"cam_R"', 1))
    with pytest.raises(DataFileError, match=r"scene_gt.json: im_id 0, gt 0: missing key 'cam_R_m2c'"):
        read_bop_scene(scene_dir)
    gt_path.write_text(gt_path.read_text()[:100])
    with pytest.raises(DataFileError, match="scene_gt.json: invalid JSON"):
        read_bop_scene(scene_dir)
