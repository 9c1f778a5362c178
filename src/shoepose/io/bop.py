"""The BOP scene layout (clutter test scenes with ground-truth poses).

A scene folder::

    rgb/NNNNNN.png (or .jpg)       8-bit RGB
    depth/NNNNNN.png               uint16, depth in mm = value * depth_scale (we write depth_scale 1.0)
    mask/NNNNNN_GGGGGG.png         full silhouette of ground truth GGGGGG, 0/255
    mask_visib/NNNNNN_GGGGGG.png   its visible part, 0/255
    scene_camera.json              {"im_id": {cam_K (9, row-major), depth_scale, cam_R_w2c (9, row-major),
                                   cam_t_w2c (3, mm)}}; cam_R_w2c, cam_t_w2c is T_camera_world (optional)
    scene_gt.json                  {"im_id": [{cam_R_m2c (9, row-major), cam_t_m2c (3, mm), obj_id}]};
                                   cam_R_m2c, cam_t_m2c is T_camera_model
    scene_gt_info.json             {"im_id": [{bbox_obj, bbox_visib, px_count_all, px_count_valid,
                                   px_count_visib, visib_fract}]} (see gt_info)
    object_coords/NNNNNN.png       our renderer's scenes: the class frame's object coordinates of every
                                   shoe pixel (:func:`~shoepose.io.images.write_object_coords`; optional)

Files hold millimetres; in code translations and depth are metres.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import make_transform
from shoepose.io.images import (
    PartialFolder,
    PartialFolderWriter,
    finite_numbers,
    image_size,
    read_depth_m,
    read_json,
    read_mask,
    read_object_coords,
    read_rgb,
    write_depth_m,
    write_json,
    write_mask,
    write_rgb,
)

OBJECT_COORDS_DIR = "object_coords"


@dataclass
class BopGt:
    """One ground-truth object instance: its BOP object id and T_camera_model (4, 4), metres."""

    obj_id: int
    T_camera_model: np.ndarray


def _bbox(mask: np.ndarray) -> list[int]:
    # BOP toolkit's calc_2d_bbox: width and height are max - min (a one-pixel box is 0 wide).
    ys, xs = np.nonzero(mask)
    return [int(xs.min()), int(ys.min()), int(xs.max() - xs.min()), int(ys.max() - ys.min())]


def gt_info(mask: np.ndarray, mask_visib: np.ndarray, depth_m: np.ndarray) -> dict[str, Any]:
    """BOP's scene_gt_info entry of one object from its masks (H, W) bool and the depth (H, W) metres.

    As the BOP toolkit (scripts/calc_gt_info.py) computes it, with the silhouette cut at the image
    border (our masks do not extend beyond it):
    px_count_all = silhouette pixels; px_count_valid = silhouette pixels with a depth reading;
    px_count_visib = visible pixels; visib_fract = px_count_visib / px_count_all (0 when that is 0);
    bbox_obj / bbox_visib = [x, y, w, h] of the silhouette / visible part, with w = x_max - x_min
    and h = y_max - y_min, both [-1, -1, -1, -1] when no pixel is visible.
    """
    mask = np.asarray(mask, dtype=bool)
    mask_visib = np.asarray(mask_visib, dtype=bool)
    depth = np.asarray(depth_m)
    if not mask.shape == mask_visib.shape == depth.shape:
        raise ValueError(f"gt_info: expected equal shapes, got {mask.shape}, {mask_visib.shape}, {depth.shape}")
    has_depth = np.isfinite(depth) & (depth > 0)
    px_count_all = int(mask.sum())
    px_count_visib = int(mask_visib.sum())
    return {
        "bbox_obj": _bbox(mask) if px_count_visib > 0 else [-1, -1, -1, -1],
        "bbox_visib": _bbox(mask_visib) if px_count_visib > 0 else [-1, -1, -1, -1],
        "px_count_all": px_count_all,
        "px_count_valid": int((mask & has_depth).sum()),
        "px_count_visib": px_count_visib,
        "visib_fract": px_count_visib / px_count_all if px_count_all > 0 else 0.0,
    }


@dataclass
class BopImage:
    """One image of a BOP scene.

    T_camera_world: (4, 4) metres, None where scene_camera.json has no cam_R_w2c / cam_t_w2c.
    gts and gt_info are parallel lists, one entry per ground-truth instance.
    """

    im_id: int
    rgb_path: Path
    depth_path: Path
    camera: PinholeCamera
    depth_scale: float
    T_camera_world: np.ndarray | None
    gts: list[BopGt]
    gt_info: list[dict[str, Any]]


def _image_name(im_id: int) -> str:
    return f"{im_id:06d}.png"


def _mask_name(im_id: int, gt_index: int) -> str:
    return f"{im_id:06d}_{gt_index:06d}.png"


@dataclass
class BopScene:
    """A BOP scene: its images by im_id, in id order; images are read on demand."""

    scene_dir: Path
    images: dict[int, BopImage]

    def rgb(self, im_id: int) -> np.ndarray:
        """(H, W, 3) uint8 RGB image."""
        return read_rgb(self.images[im_id].rgb_path)

    def depth_m(self, im_id: int) -> np.ndarray:
        """(H, W) float32 depth in metres (depth_scale applied), 0 = no reading."""
        image = self.images[im_id]
        return read_depth_m(image.depth_path) * np.float32(image.depth_scale)

    def mask(self, im_id: int, gt_index: int) -> np.ndarray:
        """(H, W) bool full silhouette of ground truth ``gt_index`` of image ``im_id``."""
        return read_mask(self.scene_dir / "mask" / _mask_name(im_id, gt_index))

    def mask_visib(self, im_id: int, gt_index: int) -> np.ndarray:
        """(H, W) bool visible part of ground truth ``gt_index`` of image ``im_id``."""
        return read_mask(self.scene_dir / "mask_visib" / _mask_name(im_id, gt_index))

    def object_coords_m(self, im_id: int) -> np.ndarray:
        """(H, W, 3) float32 class-frame object coordinates (metres) of image ``im_id``, NaN off the shoes."""
        return read_object_coords(self.object_coords_path(im_id))

    def object_coords_path(self, im_id: int) -> Path:
        """The object-coordinate PNG of image ``im_id`` (our renderer's scenes have one)."""
        return self.scene_dir / OBJECT_COORDS_DIR / _image_name(im_id)


# --- reading ------------------------------------------------------------------------------------


def _field(path: Path, entry: Any, key: str, where: str) -> Any:
    if not isinstance(entry, dict) or key not in entry:
        raise DataFileError(path, f"{where}: missing key '{key}'")
    return entry[key]


def _numbers(path: Path, entry: Any, key: str, count: int, where: str) -> np.ndarray:
    return finite_numbers(path, _field(path, entry, key, where), count, f"{where}: {key}")


def _transform_mm(path: Path, entry: Any, r_key: str, t_key: str, where: str) -> np.ndarray:
    R = _numbers(path, entry, r_key, 9, where).reshape(3, 3)
    t_mm = _numbers(path, entry, t_key, 3, where)
    return make_transform(R, t_mm / 1000.0)


def _by_im_id(path: Path) -> dict[int, Any]:
    content = read_json(path)
    if not isinstance(content, dict):
        raise DataFileError(path, "expected an object keyed by image id")
    try:
        return {int(key): value for key, value in content.items()}
    except ValueError as error:
        raise DataFileError(path, f"expected integer image ids as keys: {error}") from error


def _list_of(path: Path, content: dict[int, Any], im_id: int) -> list:
    entries = content.get(im_id, [])
    if not isinstance(entries, list):
        raise DataFileError(path, f"im_id {im_id}: expected a list, got {entries!r}")
    return entries


def _rgb_path(scene_dir: Path, im_id: int) -> Path:
    png = scene_dir / "rgb" / _image_name(im_id)
    jpg = png.with_suffix(".jpg")
    if jpg.is_file() and not png.is_file():
        return jpg
    if not png.is_file():
        raise DataFileError(png, f"rgb image of im_id {im_id} not found (nor {jpg.name})")
    return png


def _read_image(scene_dir: Path, im_id: int, camera_entry: Any, gt_entries: list, info_entries: list) -> BopImage:
    camera_path = scene_dir / "scene_camera.json"
    gt_path = scene_dir / "scene_gt.json"
    info_path = scene_dir / "scene_gt_info.json"
    where = f"im_id {im_id}"
    K = _numbers(camera_path, camera_entry, "cam_K", 9, where).reshape(3, 3)
    depth_scale = float(_numbers(camera_path, camera_entry, "depth_scale", 1, where)[0])
    T_camera_world = None
    if isinstance(camera_entry, dict) and "cam_R_w2c" in camera_entry:
        T_camera_world = _transform_mm(camera_path, camera_entry, "cam_R_w2c", "cam_t_w2c", where)
    gts = []
    for g, entry in enumerate(gt_entries):
        obj_id = _field(gt_path, entry, "obj_id", f"{where}, gt {g}")
        T_camera_model = _transform_mm(gt_path, entry, "cam_R_m2c", "cam_t_m2c", f"{where}, gt {g}")
        gts.append(BopGt(obj_id=int(obj_id), T_camera_model=T_camera_model))
    if len(info_entries) != len(gts):
        raise DataFileError(
            info_path, f"{where}: expected {len(gts)} entries (as in scene_gt.json), got {len(info_entries)}"
        )
    rgb_path = _rgb_path(scene_dir, im_id)
    width, height = image_size(rgb_path)
    depth_path = scene_dir / "depth" / _image_name(im_id)
    if not depth_path.is_file():
        raise DataFileError(depth_path, f"depth image of im_id {im_id} not found")
    return BopImage(
        im_id=im_id,
        rgb_path=rgb_path,
        depth_path=depth_path,
        camera=PinholeCamera.from_K(K, width, height),
        depth_scale=depth_scale,
        T_camera_world=T_camera_world,
        gts=gts,
        gt_info=info_entries,
    )


def read_bop_scene(scene_dir: str | Path) -> BopScene:
    """Read a BOP scene's cameras and ground truth (images are read on demand by BopScene)."""
    scene_dir = Path(scene_dir)
    scene_camera = _by_im_id(scene_dir / "scene_camera.json")
    scene_gt = _by_im_id(scene_dir / "scene_gt.json")
    scene_gt_info = _by_im_id(scene_dir / "scene_gt_info.json")
    images = {
        im_id: _read_image(
            scene_dir,
            im_id,
            scene_camera[im_id],
            _list_of(scene_dir / "scene_gt.json", scene_gt, im_id),
            _list_of(scene_dir / "scene_gt_info.json", scene_gt_info, im_id),
        )
        for im_id in sorted(scene_camera)
    }
    return BopScene(scene_dir=scene_dir, images=images)


# --- writing ------------------------------------------------------------------------------------


def _rotation_translation_mm(T: np.ndarray) -> tuple[list[float], list[float]]:
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        raise ValueError(f"expected a (4, 4) transform, got shape {T.shape}")
    return T[:3, :3].reshape(-1).tolist(), (T[:3, 3] * 1000.0).tolist()


class BopSceneWriter(PartialFolderWriter):
    """Writes a BOP scene into ``<scene_dir>.partial`` and renames it to ``scene_dir`` on close().

    Extra per-image files (say, object coordinates) may be written under ``partial_dir`` before
    close(); they move with the folder. As a context manager it closes on success and deletes the
    partial folder on an exception. ``scene_dir`` must not exist (FileExistsError).
    """

    def __init__(self, scene_dir: str | Path) -> None:
        self.scene_dir = Path(scene_dir)
        self._folder = PartialFolder(self.scene_dir)
        self._scene_camera: dict[str, dict] = {}
        self._scene_gt: dict[str, list] = {}
        self._scene_gt_info: dict[str, list] = {}
        self._closed = False

    @property
    def partial_dir(self) -> Path:
        """The folder being written; it becomes ``scene_dir`` on close()."""
        return self._folder.path

    def add_image(
        self,
        im_id: int,
        rgb: np.ndarray,
        depth_m: np.ndarray,
        camera: PinholeCamera,
        T_camera_world: np.ndarray,
        gts: list[BopGt],
        masks: list[np.ndarray],
        masks_visib: list[np.ndarray],
    ) -> list[dict[str, Any]]:
        """Write one image: rgb (H, W, 3) uint8, depth_m (H, W) metres, T_camera_world (4, 4), and per
        ground truth its BopGt, full mask and visible mask ((H, W) bool each), in the same order.

        Returns the image's ``scene_gt_info`` entries (see :func:`gt_info`)."""
        if self._closed:
            raise RuntimeError(f"{self.scene_dir}: add_image after close()")
        key = str(int(im_id))
        if key in self._scene_camera or im_id < 0:
            raise ValueError(f"im_id: expected a new non-negative image id, got {im_id}")
        if not len(gts) == len(masks) == len(masks_visib):
            lengths = f"{len(gts)}, {len(masks)}, {len(masks_visib)}"
            raise ValueError(f"gts, masks, masks_visib: expected equal lengths, got {lengths}")
        size = (camera.height, camera.width)
        for name, image in [("rgb", rgb), ("depth_m", depth_m), *[("masks", m) for m in masks + masks_visib]]:
            if np.shape(image)[:2] != size:
                raise ValueError(f"{name}: expected shape {size} to match the camera, got {np.shape(image)}")

        write_rgb(self.partial_dir / "rgb" / _image_name(im_id), rgb)
        write_depth_m(self.partial_dir / "depth" / _image_name(im_id), depth_m)
        for g, (mask, mask_visib) in enumerate(zip(masks, masks_visib)):
            write_mask(self.partial_dir / "mask" / _mask_name(im_id, g), mask)
            write_mask(self.partial_dir / "mask_visib" / _mask_name(im_id, g), mask_visib)

        R_w2c, t_w2c = _rotation_translation_mm(T_camera_world)
        self._scene_camera[key] = {
            "cam_K": camera.K.reshape(-1).tolist(),
            "depth_scale": 1.0,
            "cam_R_w2c": R_w2c,
            "cam_t_w2c": t_w2c,
        }
        self._scene_gt[key] = []
        for gt in gts:
            R_m2c, t_m2c = _rotation_translation_mm(gt.T_camera_model)
            self._scene_gt[key].append({"cam_R_m2c": R_m2c, "cam_t_m2c": t_m2c, "obj_id": int(gt.obj_id)})
        depth = np.asarray(depth_m)
        self._scene_gt_info[key] = [gt_info(m, mv, depth) for m, mv in zip(masks, masks_visib)]
        return self._scene_gt_info[key]

    def close(self) -> None:
        """Write the three scene JSON files, then rename the folder to ``scene_dir``."""
        if self._closed:
            return
        write_json(self.partial_dir / "scene_camera.json", self._scene_camera)
        write_json(self.partial_dir / "scene_gt.json", self._scene_gt)
        write_json(self.partial_dir / "scene_gt_info.json", self._scene_gt_info)
        self._folder.commit()
        self._closed = True
