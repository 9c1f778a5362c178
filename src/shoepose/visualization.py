"""Pictures of the data for people: contact sheets of models and scenes, written as PNG.

Every figure is saved atomically (rendered to memory, then written to a temporary name and
renamed), so a half-written PNG never has its final name.
"""

from __future__ import annotations

import io
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from shoepose.geometry.camera import PinholeCamera  # noqa: E402
from shoepose.geometry.mesh import ObjectMesh  # noqa: E402
from shoepose.geometry.transforms import look_at, make_transform  # noqa: E402
from shoepose.io.bop import read_bop_scene  # noqa: E402
from shoepose.io.don import GROUND_TRUTH_DIR, object_coords_name, read_don_scene  # noqa: E402
from shoepose.io.images import atomic_write_bytes, read_object_coords  # noqa: E402

MAX_ROWS = 4


def save_figure(fig: plt.Figure, path: Path) -> None:
    """Write ``fig`` as a PNG to ``path`` atomically and close it."""
    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=100, bbox_inches="tight")
    plt.close(fig)
    atomic_write_bytes(path, buffer.getvalue())


def depth_to_colour(depth_m: np.ndarray) -> np.ndarray:
    """(H, W, 3) float image of a depth map (metres; 0 = no reading, shown black)."""
    valid = depth_m > 0
    if not valid.any():
        return np.zeros(depth_m.shape + (3,))
    low, high = np.percentile(depth_m[valid], [1, 99])
    scaled = np.clip((depth_m - low) / max(high - low, 1e-6), 0, 1)
    colour = plt.get_cmap("turbo")(scaled)[..., :3]
    colour[~valid] = 0
    return colour


def coords_to_colour(coords_m: np.ndarray, half_extent_m: float = 0.17) -> np.ndarray:
    """(H, W, 3) float image of object coordinates (x, y, z -> r, g, b; NaN shown white)."""
    colour = np.clip(coords_m / (2 * half_extent_m) + 0.5, 0, 1)
    colour[np.isnan(coords_m).any(axis=-1)] = 1.0
    return colour


def labels_to_colour(masks: list[np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """(H, W, 3) float image with each mask in its own colour on black."""
    colour = np.zeros(shape + (3,))
    palette = plt.get_cmap("tab10")
    for k, mask in enumerate(masks):
        colour[mask] = palette(k % 10)[:3]
    return colour


def _grid(rows: list[list[tuple[str, np.ndarray]]], path: Path) -> None:
    n_rows, n_cols = len(rows), max(len(r) for r in rows)
    fig, axes = plt.subplots(n_rows, n_cols, figsize=(3.2 * n_cols, 2.6 * n_rows), squeeze=False)
    for ax_row, row in zip(axes, rows):
        for ax in ax_row:
            ax.axis("off")
        for ax, (title, image) in zip(ax_row, row):
            ax.imshow(image)
            ax.set_title(title, fontsize=9)
    save_figure(fig, path)


def models_sheet(meshes: dict[int, ObjectMesh], path: Path, image_size: int = 256) -> None:
    """Each model of the class rendered upright on a plain table from a three-quarter view."""
    from shoepose.synth.renderer import Light, PlacedObject, SceneRenderer

    camera = PinholeCamera(
        image_size, image_size, image_size * 1.1, image_size * 1.1, (image_size - 1) / 2, (image_size - 1) / 2
    )
    light = Light(
        direction_world=np.array([0.3, -0.4, 0.87]) / np.linalg.norm([0.3, -0.4, 0.87]),
        intensity=0.8,
        ambient=0.35,
        shadows=True,
    )
    tiles = []
    for obj_id, mesh in sorted(meshes.items()):
        T_world_object = make_transform(np.eye(3), [0.0, 0.0, -mesh.aabb_min_m[2]])
        renderer = SceneRenderer([PlacedObject(1, mesh, T_world_object)], None, (235, 235, 235))
        size_m = mesh.aabb_max_m - mesh.aabb_min_m
        target = np.array([0.0, 0.0, 0.5 * size_m[2]])
        eye = target + 1.3 * size_m[0] * np.array([0.55, -0.65, 0.52])
        out = renderer.render(camera, look_at(eye, target), light, np.random.default_rng(0))
        tiles.append((f"obj_{obj_id:06d}", out.rgb))
    n_cols = min(4, len(tiles))
    _grid([tiles[i : i + n_cols] for i in range(0, len(tiles), n_cols)], path)


def single_scenes_sheet(scenes_dir: Path, path: Path) -> None:
    """A row per single-shoe scene (up to four): RGB, sensor depth, DON-style mask, object coordinates."""
    rows = []
    for scene_dir in sorted(p for p in Path(scenes_dir).iterdir() if p.is_dir())[:MAX_ROWS]:
        scene = read_don_scene(scene_dir)
        index = next(iter(scene.frames))
        coords = read_object_coords(scene_dir / GROUND_TRUTH_DIR / object_coords_name(index))
        rows.append(
            [
                (f"{scene_dir.name} rgb", scene.rgb(index)),
                ("sensor depth", depth_to_colour(scene.depth_m(index, prefer_rendered=False))),
                ("DON-style mask", scene.mask(index)),
                ("object coordinates", coords_to_colour(coords)),
            ]
        )
    _grid(rows, path)


def clutter_scenes_sheet(scenes_dir: Path, path: Path, class_plural: str) -> None:
    """A row per clutter scene (up to four): RGB, sensor depth, visible masks (titled with
    ``class_plural``, "shoes"), object coordinates."""
    rows = []
    for scene_dir in sorted(p for p in Path(scenes_dir).iterdir() if p.is_dir())[:MAX_ROWS]:
        scene = read_bop_scene(scene_dir)
        im_id = next(iter(scene.images))
        image = scene.images[im_id]
        masks = [scene.mask_visib(im_id, g) for g in range(len(image.gts))]
        coords = scene.object_coords_m(im_id)
        rows.append(
            [
                (f"scene {scene_dir.name} rgb", scene.rgb(im_id)),
                ("sensor depth", depth_to_colour(scene.depth_m(im_id))),
                (f"visible masks ({len(masks)} {class_plural})", labels_to_colour(masks, coords.shape[:2])),
                ("object coordinates", coords_to_colour(coords)),
            ]
        )
    _grid(rows, path)


def curves_figure(curves: dict[str, list[tuple[int, float]]], path: Path, ylabel: str, log_y: bool = True) -> None:
    """One line per named curve of (step, value) pairs, e.g. training losses."""
    fig, ax = plt.subplots(figsize=(7, 4))
    for name, points in curves.items():
        if points:
            steps, values = zip(*points)
            ax.plot(steps, values, label=name, linewidth=1.2)
    ax.set_xlabel("iteration")
    ax.set_ylabel(ylabel)
    if log_y:
        ax.set_yscale("log")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    save_figure(fig, path)


def descriptors_to_colour(descriptors: np.ndarray) -> np.ndarray:
    """(..., 3) float RGB in [0, 1] of (..., D) descriptors, one colour scale for the whole array.

    D = 3: each channel min-max normalised over the array (over its 1st to 99th percentile, so a
    few outliers do not wash the rest out); D > 3: the first three principal components, normalised
    the same way; D < 3: the missing channels are 0. Pixels with a NaN descriptor (outside a crop
    network's box) are white.
    """
    values = np.asarray(descriptors, dtype=np.float64)
    message = f"descriptors: expected a (..., D) array with finite or NaN values, some finite, got shape {values.shape}"
    if values.ndim < 2:
        raise ValueError(message)
    flat = values.reshape(-1, values.shape[-1])
    described = np.isfinite(flat).all(axis=1)
    if not described.any() or np.isinf(values).any():
        raise ValueError(message)
    flat = flat[described]
    if flat.shape[1] > 3:
        centred = flat - flat.mean(axis=0)
        _, _, basis = np.linalg.svd(centred[:: max(1, len(centred) // 20000)], full_matrices=False)
        flat = centred @ basis[:3].T
    low, high = np.percentile(flat, [1, 99], axis=0)
    colour = np.ones((len(described), 3))
    colour[described] = np.pad(
        np.clip((flat - low) / np.where(high > low, high - low, 1.0), 0, 1), ((0, 0), (0, 3 - flat.shape[1]))
    )
    return colour.reshape(values.shape[:-1] + (3,))
