"""The fuse_template stage: the class template from one single-shoe scene; its files and their reader.

:func:`build_template` makes it, :func:`write_template` writes it, :func:`read_template` reads it
back (:func:`read_templates` with its extra templates, other shoes fused alike) and
:func:`fuse_template` is the stage. The template is built from the scene alone: TSDF fusion
of evenly spaced frames (:mod:`shoepose.fusion.tsdf`), the table plane and what is not the largest
connected component removed, Poisson-disk resampling, then DON descriptors averaged over the views
that see each point (:mod:`shoepose.fusion.colouring`). Points no view sees are dropped. Ground
truth is read only for the metrics.

A template folder (each file is written under a temporary name and renamed; template.json is
removed first and written last, so a folder holding template.json holds the files of one run)::

    template.ply     N points in the template frame (metres) with unit normals and fused RGB
                     colours (Open3D binary PLY)
    descriptors.npy  (N, D) float32; row i is the mean descriptor of point i of template.ply
    template.json    T_world_template (4x4 row-major), scene (folder name), obj_id (null without
                     ground truth), frames (indices fused), points (N), dropped_unseen, the fusion
                     settings, descriptor_dim and metrics (the stage's metrics, below)
    template.png     an RGB view of the scene, the template's geometry and its descriptors as colour
    extra/<scene>/   the same four files for each of ``fuse_template.extra_scenes`` (folder names
                     listed in template.json's ``extra_templates``, in that order): further shoes
                     of the class, each in its own template frame

The template frame (:mod:`shoepose.fusion.template`): the world axes of the scene, origin at the
centre of the template points' bounding box.

Metrics (millimetres), when ``models_dir`` holds the scene's shoe and the scene has
``processed/ground_truth/object.yaml``: the true surface is the shoe's model placed at
``T_world_object``, restricted to the part more than ``table_distance_m`` above the table that at
least one fused camera sees (ray-cast against the true mesh), sampled uniformly at
``CHAMFER_POINTS_PER_M2``. ``chamfer_*`` compare it with the template's surface (the cleaned fused
mesh) sampled at the same density: the chamfer mean and p95 of
:func:`~shoepose.fusion.template.chamfer_distance_m`, and its two directed means. Two samplings of
one surface at this density are 0.25 mm apart on average, the floor of these numbers.
``points_chamfer_*`` compare the true surface with the N template points themselves (dominated by
their spacing when N is small).
"""

from __future__ import annotations

import io
import os
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import open3d as o3d  # noqa: E402

from shoepose.config import DescriptorsConfig, FuseTemplateConfig  # noqa: E402
from shoepose.descriptors.network import compute_descriptors, load_descriptor_net  # noqa: E402
from shoepose.descriptors.scenes import scene_dirs  # noqa: E402
from shoepose.devices import torch_device  # noqa: E402
from shoepose.errors import ConfigError, DataFileError  # noqa: E402
from shoepose.fusion.colouring import colour_vertices  # noqa: E402
from shoepose.fusion.template import (  # noqa: E402
    chamfer_distance_m,
    largest_component,
    remove_table,
    sample_surface_m,
    sample_template,
    template_frame,
    visible_from_cameras,
)
from shoepose.fusion.tsdf import fuse_depth_frames  # noqa: E402
from shoepose.geometry.transforms import invert_transform, transform_points  # noqa: E402
from shoepose.io.don import GROUND_TRUTH_DIR, RENDERED_DIR, DonScene, read_don_scene  # noqa: E402
from shoepose.io.images import (  # noqa: E402
    atomic_write_bytes,
    finite_numbers,
    read_json,
    read_yaml,
    write_json,
)
from shoepose.io.models import read_model  # noqa: E402
from shoepose.synth.objects import model_path  # noqa: E402
from shoepose.visualization import descriptors_to_colour, save_figure  # noqa: E402

CHAMFER_POINTS_PER_M2 = 4.0e6  # 0.5 mm mean spacing; sampling alone gives a chamfer mean of 0.25 mm
VISIBILITY_TOLERANCE_M = 0.0005  # a true-surface point counts as seen when nothing is this much nearer


@dataclass
class FusedTemplate:
    """A class template (written by :func:`write_template`, read by :func:`read_template`).

    points_m: (N, 3) float64, template frame, metres. normals: (N, 3) float64 unit vectors.
    colours: (N, 3) float64 RGB in [0, 1], fused from the scene's images (8-bit in the PLY file).
    descriptors: (N, D) float32, row i belongs to point i. T_world_template: (4, 4) float64, maps
    template-frame points into the world frame of the scene fused. metadata: template.json as read.
    """

    points_m: np.ndarray
    normals: np.ndarray
    colours: np.ndarray
    descriptors: np.ndarray
    T_world_template: np.ndarray
    metadata: dict[str, Any]


# --------------------------------------------------------------------------- choosing the input


def select_scene(single_scenes_dir: Path, scene: int, key: str = "fuse_template.scene") -> Path:
    """The ``scene``-th folder (name order) of ``single_scenes_dir``; ConfigError naming the setting
    ``key`` when there are not that many."""
    scenes = scene_dirs(Path(single_scenes_dir))
    if not 0 <= scene < len(scenes):
        raise ConfigError(f"{key} = {scene}: expected an index below the {len(scenes)} scenes in {single_scenes_dir}")
    return scenes[scene]


def evenly_spaced(indices: list[int], count: int) -> list[int]:
    """At most ``count`` of the frame ``indices``, evenly spaced from the first to the last."""
    if count < 1:
        raise ValueError(f"count: expected at least 1, got {count}")
    if count >= len(indices):
        return list(indices)
    positions = np.unique(np.rint(np.linspace(0, len(indices) - 1, count)).astype(int))
    return [indices[p] for p in positions]


def _depth_m(scene: DonScene, index: int, use_rendered_depth: bool) -> np.ndarray:
    if use_rendered_depth and scene.frames[index].rendered_depth_path is None:
        raise DataFileError(
            scene.scene_dir / RENDERED_DIR,
            f"frame {index} has no rendered depth; fuse_template.use_rendered_depth=true needs one per frame",
        )
    return scene.depth_m(index, prefer_rendered=use_rendered_depth)


# --------------------------------------------------------------------------- ground truth


def true_mesh_world(scene_dir: Path, models_dir: Path) -> tuple[int, o3d.geometry.TriangleMesh] | None:
    """(obj_id, the true shoe mesh in the world frame), or None when the scene has no ground truth."""
    truth_path = scene_dir / GROUND_TRUTH_DIR / "object.yaml"
    if not truth_path.is_file():
        return None
    truth = read_yaml(truth_path)
    if not isinstance(truth, dict) or not isinstance(truth.get("obj_id"), int) or "T_world_object" not in truth:
        raise DataFileError(truth_path, f"expected {{obj_id: int, T_world_object: 4x4}}, got {truth!r}")
    T_world_object = finite_numbers(truth_path, truth["T_world_object"], 16, "T_world_object").reshape(4, 4)
    model = read_model(model_path(models_dir, truth["obj_id"]))
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(transform_points(T_world_object, model.vertices_m)),
        o3d.utility.Vector3iVector(model.triangles),
    )
    return truth["obj_id"], mesh


def _truth_metrics(
    true_mesh: o3d.geometry.TriangleMesh,
    shoe_mesh: o3d.geometry.TriangleMesh,
    template_points_world_m: np.ndarray,
    scene: DonScene,
    T_world_cameras: list[np.ndarray],
    cfg: FuseTemplateConfig,
) -> dict[str, float]:
    """The chamfer metrics of the module docstring, millimetres."""
    truth = sample_surface_m(true_mesh, CHAMFER_POINTS_PER_M2, cfg.seed)
    truth = truth[truth[:, 2] > cfg.table_distance_m]
    truth = truth[visible_from_cameras(truth, true_mesh, scene.camera, T_world_cameras, VISIBILITY_TOLERANCE_M)]
    if len(truth) == 0:
        raise DataFileError(scene.scene_dir, "no camera of the fused frames sees the true shoe above the table")
    surface = chamfer_distance_m(sample_surface_m(shoe_mesh, CHAMFER_POINTS_PER_M2, cfg.seed), truth)
    points = chamfer_distance_m(template_points_world_m, truth)
    return {
        "chamfer_mean_mm": 1000 * surface["mean"],
        "chamfer_p95_mm": 1000 * surface["p95"],
        "chamfer_template_to_truth_mm": 1000 * surface["a_to_b_mean"],
        "chamfer_truth_to_template_mm": 1000 * surface["b_to_a_mean"],
        "points_chamfer_mean_mm": 1000 * points["mean"],
        "points_chamfer_p95_mm": 1000 * points["p95"],
    }


# --------------------------------------------------------------------------- the figure


def _scatter(ax: Any, points_m: np.ndarray, colours: np.ndarray, title: str) -> None:
    ax.scatter(points_m[:, 0], points_m[:, 1], points_m[:, 2], c=np.clip(colours, 0, 1), s=2, depthshade=False)
    ax.set_box_aspect(np.ptp(points_m, axis=0) + 1e-6)
    ax.view_init(elev=35, azim=-60)
    ax.set_title(title, fontsize=9)
    ax.set_axis_off()


def template_figure(
    rgb: np.ndarray, points_m: np.ndarray, colours: np.ndarray, descriptors: np.ndarray, path: Path
) -> None:
    """The report's Figure 3: an RGB view (H, W, 3) uint8, the template points (N, 3) in their
    fused colours (N, 3) in [0, 1], and the same points coloured by their (N, D) descriptors."""
    fig = plt.figure(figsize=(12, 4))
    ax = fig.add_subplot(1, 3, 1)
    ax.imshow(rgb)
    ax.set_title("a view of the scene", fontsize=9)
    ax.set_axis_off()
    geometry_title = f"template geometry ({len(points_m)} points, fused colour)"
    _scatter(fig.add_subplot(1, 3, 2, projection="3d"), points_m, colours, geometry_title)
    dim = descriptors.shape[1]
    how = "first 3 principal components" if dim > 3 else "per-channel min-max"
    descriptor_title = f"descriptors, D = {dim} ({how})"
    _scatter(fig.add_subplot(1, 3, 3, projection="3d"), points_m, descriptors_to_colour(descriptors), descriptor_title)
    save_figure(fig, path)


# --------------------------------------------------------------------------- the stage


def build_template(
    cfg: FuseTemplateConfig,
    descriptors_cfg: DescriptorsConfig,
    scene: DonScene,
    descriptor_model_path: Path,
    models_dir: Path | None,
) -> tuple[FusedTemplate, dict[str, float]]:
    """The template of ``scene`` (module docstring) and the stage's metrics.

    The descriptor network is read from ``descriptor_model_path`` (its architecture must match
    ``descriptors_cfg``). ``models_dir`` (the objects stage's models) is read for the metrics only
    and may be None. Metrics: frames, fusion_seconds (fusion and table/component removal), points,
    dropped_unseen and, with ground truth, the chamfer metrics of the module docstring.
    """
    indices = evenly_spaced(list(scene.frames), cfg.frames)
    depths = [_depth_m(scene, i, cfg.use_rendered_depth) for i in indices]
    rgbs = [scene.rgb(i) for i in indices]
    T_world_cameras = [scene.frames[i].T_world_camera for i in indices]

    start = time.perf_counter()
    try:
        mesh = fuse_depth_frames(
            scene.camera, depths, T_world_cameras, cfg.voxel_size_m, cfg.sdf_trunc_m, cfg.max_depth_m, colours=rgbs
        )
        shoe = largest_component(remove_table(mesh, cfg.table_distance_m))
    except ValueError as error:
        raise DataFileError(scene.scene_dir, f"no template from frames {indices}: {error}") from error
    fusion_seconds = time.perf_counter() - start
    points_world, normals, colours = sample_template(shoe, cfg.num_points, cfg.seed)

    model = load_descriptor_net(Path(descriptor_model_path), expected_cfg=descriptors_cfg)
    model.to(torch_device(descriptors_cfg.device, "descriptors.device"))
    # a crop network describes the shoe in its mask's box (DON's mask: what stands on the table)
    descriptor_images = [
        compute_descriptors(model, rgb, scene.mask(i) if model.crop_size else None) for i, rgb in zip(indices, rgbs)
    ]
    descriptors, views_seen = colour_vertices(
        points_world, scene.camera, depths, T_world_cameras, descriptor_images, cfg.visibility_margin_m
    )
    seen = views_seen > 0
    if not seen.any():
        raise DataFileError(
            scene.scene_dir,
            f"none of the {len(points_world)} template points is visible in any frame within "
            f"fuse_template.visibility_margin_m = {cfg.visibility_margin_m}",
        )
    T_world_template = template_frame(points_world[seen])

    metrics: dict[str, float] = {
        "frames": len(indices),
        "fusion_seconds": fusion_seconds,
        "points": int(seen.sum()),
        "dropped_unseen": int((~seen).sum()),
    }
    truth = true_mesh_world(scene.scene_dir, Path(models_dir)) if models_dir is not None else None
    if truth is not None:
        metrics.update(_truth_metrics(truth[1], shoe, points_world[seen], scene, T_world_cameras, cfg))
    metadata = {
        "T_world_template": T_world_template.tolist(),
        "scene": scene.scene_dir.name,
        "obj_id": truth[0] if truth is not None else None,
        "frames": indices,
        "points": int(seen.sum()),
        "dropped_unseen": int((~seen).sum()),
        "voxel_size_m": cfg.voxel_size_m,
        "sdf_trunc_m": cfg.sdf_trunc_m,
        "use_rendered_depth": cfg.use_rendered_depth,
        "table_distance_m": cfg.table_distance_m,
        "descriptor_dim": int(descriptors.shape[1]),
        "metrics": metrics,
    }
    template = FusedTemplate(
        points_m=transform_points(invert_transform(T_world_template), points_world[seen]),
        normals=normals[seen],
        colours=colours[seen],
        descriptors=descriptors[seen],
        T_world_template=T_world_template,
        metadata=metadata,
    )
    return template, metrics


def write_template(template: FusedTemplate, rgb: np.ndarray, out_dir: Path) -> None:
    """Write the four files of the module docstring into ``out_dir`` (created when missing,
    earlier files replaced); ``rgb`` (H, W, 3) uint8 is the view shown in template.png."""
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "template.json").unlink(missing_ok=True)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(template.points_m))
    cloud.normals = o3d.utility.Vector3dVector(template.normals)
    cloud.colors = o3d.utility.Vector3dVector(template.colours)
    ply_path = out_dir / "template.ply"
    temporary = out_dir / f".{ply_path.name}.{os.getpid()}.tmp.ply"  # Open3D picks the format by suffix
    if not o3d.io.write_point_cloud(str(temporary), cloud, write_ascii=False):
        temporary.unlink(missing_ok=True)
        raise OSError(f"{ply_path}: Open3D could not write the template PLY")
    os.replace(temporary, ply_path)
    buffer = io.BytesIO()
    np.save(buffer, template.descriptors)
    atomic_write_bytes(out_dir / "descriptors.npy", buffer.getvalue())
    template_figure(rgb, template.points_m, template.colours, template.descriptors, out_dir / "template.png")
    write_json(out_dir / "template.json", template.metadata)


EXTRA_DIR = "extra"  # the subfolder of a template folder holding the extra templates


def fuse_template(
    cfg: FuseTemplateConfig,
    descriptors_cfg: DescriptorsConfig,
    single_scenes_dir: Path,
    descriptor_model_path: Path,
    models_dir: Path | None,
    out_dir: Path,
) -> dict[str, float]:
    """The stage: the template of scene ``cfg.scene`` of ``single_scenes_dir`` written to ``out_dir``
    (:func:`write_template`), and that of each of ``cfg.extra_scenes`` to ``out_dir/extra/<scene>``.
    Returns the metrics of :func:`build_template` for ``cfg.scene``.

    The extra templates are written first, into ``extra.partial`` renamed to ``extra`` when all are
    there (an earlier ``extra`` is removed, also without extra scenes); the first's template.json,
    which lists them, last."""
    out_dir = Path(out_dir)
    scenes = [select_scene(Path(single_scenes_dir), cfg.scene)]
    scenes += [select_scene(Path(single_scenes_dir), i, "fuse_template.extra_scenes") for i in cfg.extra_scenes]
    (out_dir / "template.json").unlink(missing_ok=True)
    shutil.rmtree(out_dir / EXTRA_DIR, ignore_errors=True)
    names = []
    if cfg.extra_scenes:
        partial = out_dir / f"{EXTRA_DIR}.partial"
        shutil.rmtree(partial, ignore_errors=True)
        partial.mkdir(parents=True)
        for scene_dir in scenes[1:]:
            scene = read_don_scene(scene_dir)
            extra, _ = build_template(cfg, descriptors_cfg, scene, Path(descriptor_model_path), models_dir)
            write_template(extra, scene.rgb(extra.metadata["frames"][0]), partial / scene_dir.name)
            names.append(f"{EXTRA_DIR}/{scene_dir.name}")
        os.replace(partial, out_dir / EXTRA_DIR)
    scene = read_don_scene(scenes[0])
    template, metrics = build_template(cfg, descriptors_cfg, scene, Path(descriptor_model_path), models_dir)
    template.metadata["extra_templates"] = names
    write_template(template, scene.rgb(template.metadata["frames"][0]), out_dir)
    return metrics


# --------------------------------------------------------------------------- reading


def _rigid(path: Path, values: Any) -> np.ndarray:
    T = finite_numbers(path, values, 16, "T_world_template").reshape(4, 4)
    R = T[:3, :3]
    if not (np.allclose(T[3], [0, 0, 0, 1]) and np.allclose(R.T @ R, np.eye(3), atol=1e-6)):
        raise DataFileError(path, f"T_world_template: expected a rigid 4x4 transform, got {T.tolist()}")
    return T


def read_template(template_dir: Path) -> FusedTemplate:
    """The template written by :func:`fuse_template`; DataFileError naming the file when one is
    missing or corrupt, or when the files disagree (point counts, descriptor rows)."""
    template_dir = Path(template_dir)
    if not template_dir.is_dir():
        raise DataFileError(template_dir, "expected a template folder written by fuse_template")
    json_path, ply_path, npy_path = (template_dir / n for n in ("template.json", "template.ply", "descriptors.npy"))
    metadata = read_json(json_path)
    if not (isinstance(metadata, dict) and "T_world_template" in metadata and isinstance(metadata.get("points"), int)):
        raise DataFileError(json_path, "expected an object with T_world_template (4x4) and points (int)")
    T_world_template = _rigid(json_path, metadata["T_world_template"])
    if not ply_path.is_file():
        raise DataFileError(ply_path, "file not found")
    cloud = o3d.io.read_point_cloud(str(ply_path))
    points, normals = np.asarray(cloud.points, dtype=np.float64), np.asarray(cloud.normals, dtype=np.float64)
    colours = np.asarray(cloud.colors, dtype=np.float64)
    if len(points) == 0 or normals.shape != points.shape or colours.shape != points.shape:
        raise DataFileError(
            ply_path,
            f"expected a PLY point cloud with normals and colours, read {len(points)} points, "
            f"normals {normals.shape}, colours {colours.shape}",
        )
    if len(points) != metadata["points"]:
        raise DataFileError(json_path, f"points = {metadata['points']}, but {ply_path.name} holds {len(points)}")
    if not npy_path.is_file():
        raise DataFileError(npy_path, "file not found")
    try:
        descriptors = np.load(npy_path, allow_pickle=False)
    except (ValueError, OSError, EOFError) as error:
        raise DataFileError(npy_path, f"not a NumPy array file: {error}") from error
    floats = np.issubdtype(descriptors.dtype, np.floating)
    if descriptors.ndim != 2 or descriptors.shape[0] != len(points) or not floats:
        raise DataFileError(
            npy_path,
            f"expected ({len(points)}, D) floats, one row per point of {ply_path.name}, "
            f"got {descriptors.dtype} {descriptors.shape}",
        )
    if not np.isfinite(descriptors).all():
        raise DataFileError(npy_path, "holds non-finite values")
    return FusedTemplate(points, normals, colours, descriptors.astype(np.float32), T_world_template, metadata)


def read_templates(template_dir: Path) -> list[FusedTemplate]:
    """The template of ``template_dir`` (:func:`read_template`) followed by the extra templates its
    template.json lists (``extra_templates``, each read the same way); DataFileError naming
    template.json when that list is not a list of folder names."""
    template = read_template(template_dir)
    names = template.metadata.get("extra_templates", [])
    if not (isinstance(names, list) and all(isinstance(n, str) for n in names)):
        expected = f"extra_templates: expected a list of folder names, got {names!r}"
        raise DataFileError(Path(template_dir) / "template.json", expected)
    return [template] + [read_template(Path(template_dir) / name) for name in names]
