"""DON layout: write/read round trip, and a clear DataFileError for each kind of bad file."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import axis_angle_to_matrix, make_transform
from shoepose.io.don import DonSceneWriter, read_don_scene
from shoepose.io.images import read_depth_m, read_object_coords, write_depth_m, write_object_coords

CAMERA = PinholeCamera(width=32, height=24, fx=30.0, fy=31.0, cx=15.2, cy=11.7)
INDICES = (0, 3, 7)


def _frame(index: int, rng: np.random.Generator):
    rgb = rng.integers(0, 256, size=(24, 32, 3), dtype=np.uint8)
    depth = rng.uniform(0.4, 2.0, size=(24, 32))
    depth[0, :5] = 0.0
    mask = rng.random((24, 32)) > 0.5
    T = make_transform(axis_angle_to_matrix(rng.normal(size=3), rng.uniform(0, np.pi)), rng.normal(size=3))
    return rgb, depth, mask, T


def _write_scene(scene_dir, rendered_for=(3,)):
    rng = np.random.default_rng(0)
    frames = {}
    with DonSceneWriter(scene_dir, CAMERA) as writer:
        for index in INDICES:
            rgb, depth, mask, T = _frame(index, rng)
            rendered = depth + 0.1 if index in rendered_for else None
            writer.add_frame(index, rgb, depth, T, mask=mask, rendered_depth_m=rendered, timestamp=1000 + index)
            frames[index] = (rgb, depth, mask, T, rendered)
    return frames


def test_round_trip(tmp_path):
    scene_dir = tmp_path / "scene"
    written = _write_scene(scene_dir)
    assert not (tmp_path / "scene.partial").exists()
    scene = read_don_scene(scene_dir)
    assert scene.camera == CAMERA
    assert list(scene.frames) == list(INDICES)
    for index, (rgb, depth, mask, T, rendered) in written.items():
        frame = scene.frames[index]
        np.testing.assert_allclose(frame.T_world_camera, T, atol=1e-9)
        assert frame.timestamp == 1000 + index
        np.testing.assert_array_equal(scene.rgb(index), rgb)
        np.testing.assert_array_equal(scene.mask(index), mask)
        sensor = scene.depth_m(index, prefer_rendered=False)
        np.testing.assert_allclose(sensor, depth, atol=0.0005 + 1e-6)
        assert sensor.dtype == np.float32 and (sensor[0, :5] == 0).all()
        expected_default = depth if rendered is None else rendered
        np.testing.assert_allclose(scene.depth_m(index), expected_default, atol=0.0005 + 1e-6)
        assert (frame.rendered_depth_path is not None) == (rendered is not None)


def test_writer_never_replaces_and_cleans_up_on_error(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    with pytest.raises(FileExistsError):
        DonSceneWriter(scene_dir, CAMERA)
    other = tmp_path / "other"
    with pytest.raises(RuntimeError, match="boom"):
        with DonSceneWriter(other, CAMERA) as writer:
            rgb, depth, _, T = _frame(0, np.random.default_rng(1))
            writer.add_frame(0, rgb, depth, T)
            raise RuntimeError("boom")
    assert not other.exists() and not (tmp_path / "other.partial").exists()


def test_depth_encoding(tmp_path):
    depth = np.array([[0.0, -1.0, np.nan, 1.2344], [1.2346, 65.535, 0.0004, 2.0]])
    write_depth_m(tmp_path / "d.png", depth)
    np.testing.assert_allclose(read_depth_m(tmp_path / "d.png"), [[0, 0, 0, 1.234], [1.235, 65.535, 0, 2.0]], atol=1e-6)
    with pytest.raises(ValueError, match="65.535"):
        write_depth_m(tmp_path / "far.png", np.full((2, 2), 70.0))


def test_object_coords_round_trip(tmp_path):
    rng = np.random.default_rng(2)
    coords = rng.uniform(-3.2, 3.2, size=(6, 5, 3))
    coords[1, 2] = np.nan
    write_object_coords(tmp_path / "xyz.png", coords)
    back = read_object_coords(tmp_path / "xyz.png")
    empty = np.isnan(coords).any(axis=2)
    assert back.dtype == np.float32 and np.isnan(back[empty]).all()
    np.testing.assert_allclose(back[~empty], coords[~empty], atol=0.5e-4 + 1e-6)


def _images_dir(scene_dir):
    return scene_dir / "processed" / "images"


def test_corrupt_png(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    bad = _images_dir(scene_dir) / "000003_rgb.png"
    bad.write_bytes(np.random.default_rng(3).bytes(500))
    scene = read_don_scene(scene_dir)
    with pytest.raises(DataFileError, match="000003_rgb.png") as info:
        scene.rgb(3)
    assert info.value.path == bad


def test_truncated_png(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    bad = _images_dir(scene_dir) / "000007_depth.png"
    bad.write_bytes(bad.read_bytes()[:60])
    with pytest.raises(DataFileError, match="000007_depth.png"):
        read_don_scene(scene_dir).depth_m(7, prefer_rendered=False)


def test_truncated_pose_data(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    pose_path = _images_dir(scene_dir) / "pose_data.yaml"
    text = pose_path.read_text()
    pose_path.write_text(text[: text.rindex("translation") + 6])  # cut inside the last entry's "translation"
    with pytest.raises(DataFileError, match="pose_data.yaml") as info:
        read_don_scene(scene_dir)
    assert info.value.path == pose_path


def test_malformed_pose_entry_names_key(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    pose_path = _images_dir(scene_dir) / "pose_data.yaml"
    pose_path.write_text(pose_path.read_text().replace("      w:", "      v:", 1))
    with pytest.raises(DataFileError, match=r"frame 0: missing key 'camera_to_world.quaternion.w'"):
        read_don_scene(scene_dir)


def test_missing_frame_image(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    (_images_dir(scene_dir) / "000003_depth.png").unlink()
    with pytest.raises(DataFileError, match="000003_depth.png") as info:
        read_don_scene(scene_dir)
    assert "frame 3" in info.value.problem


def test_depth_of_wrong_dtype(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    path = _images_dir(scene_dir) / "000000_depth.png"
    cv2.imwrite(str(path), np.full((24, 32), 7, dtype=np.uint8))
    with pytest.raises(DataFileError, match="uint16 single-channel PNG of millimetres") as info:
        read_don_scene(scene_dir).depth_m(0)
    assert info.value.path == path


def test_missing_camera_info(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    camera_path = _images_dir(scene_dir) / "camera_info.yaml"
    camera_path.unlink()
    with pytest.raises(DataFileError, match="camera_info.yaml") as info:
        read_don_scene(scene_dir)
    assert info.value.path == camera_path


def test_camera_comes_from_camera_info(tmp_path):
    scene_dir = tmp_path / "scene"
    _write_scene(scene_dir)
    camera_path = _images_dir(scene_dir) / "camera_info.yaml"
    text = camera_path.read_text()
    camera_path.write_text(text.replace("- 30.0", "- 612.5").replace("image_width: 32", "image_width: 64"))
    camera = read_don_scene(scene_dir).camera
    assert (camera.fx, camera.width, camera.fy, camera.cy) == (612.5, 64, 31.0, 11.7)
