"""Scene generation: where the shoes rest, where the cameras look from, and what is written.

World frame: the table top is the plane z = 0, z up. A shoe rests either upright (its object z
axis along world z) or on its side (turned 90 degrees about its heel-to-toe x axis), at a random
yaw. In clutter each shoe is dropped straight down onto the table and the shoes already placed,
and rests where it first touches them (see :func:`drop_height_m`); it is not tipped over, so a shoe
on top of another may rest on a single point of contact.

Cameras orbit a target on the table: distance, elevation and azimuth from the orbit settings, with
a small roll about the optical axis, like a wrist camera circling the scene.

Single-shoe scenes are written in the DON layout (:mod:`shoepose.io.don`) with masks made as DON
made them: every pixel whose rendered (noise-free) surface lies more than ``mask_height_m`` above
the known table plane, inside a box of half-size ``mask_box_half_size_m`` around the shoe. The
ground truth goes beside it under ``processed/ground_truth/``: ``object.yaml`` (obj_id and
T_world_object), ``NNNNNN_exact_mask.png`` (the renderer's visible mask) and
``NNNNNN_object_coords.png`` (:func:`shoepose.io.images.write_object_coords`).

Clutter scenes are written in the BOP layout (:mod:`shoepose.io.bop`) with the noise-free depth in
``depth_clean/`` and the object coordinates in ``object_coords/``.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from shoepose.config import OrbitConfig, RenderClutterConfig, RenderConfig, RenderSingleConfig
from shoepose.errors import DataFileError
from shoepose.geometry.camera import PinholeCamera, depth_to_points
from shoepose.geometry.mesh import ObjectMesh
from shoepose.geometry.transforms import (
    axis_angle_to_matrix,
    invert_transform,
    look_at,
    make_transform,
    transform_points,
)
from shoepose.io.bop import OBJECT_COORDS_DIR, BopGt, BopSceneWriter
from shoepose.io.don import GROUND_TRUTH_DIR, DonSceneWriter, object_coords_name
from shoepose.io.images import PartialFolder, write_depth_m, write_mask, write_object_coords, write_yaml
from shoepose.synth.distractors import random_distractor
from shoepose.synth.objects import load_objects
from shoepose.synth.renderer import MeshCasters, PlacedObject, SceneRenderer, random_light, random_table
from shoepose.synth.sensor import apply_depth_sensor

log = logging.getLogger(__name__)

MASK_BOX_HEIGHT_M = 0.5  # the DON-style mask box reaches this high above the table
CLEAN_DEPTH_DIR = "depth_clean"  # BOP scenes: the noise-free depth, beside the sensor's depth/


def camera_of(render: RenderConfig) -> PinholeCamera:
    c = render.camera
    return PinholeCamera(c.width, c.height, c.fx, c.fy, c.cx, c.cy)


# --------------------------------------------------------------------------- resting poses


def resting_rotation(rng: np.random.Generator, on_side_prob: float) -> np.ndarray:
    """``R_world_object`` (3, 3) of a shoe at rest: upright or on either side, at a random yaw."""
    yaw = axis_angle_to_matrix([0.0, 0.0, 1.0], rng.uniform(-np.pi, np.pi))
    if rng.uniform() < on_side_prob:
        return yaw @ axis_angle_to_matrix([1.0, 0.0, 0.0], rng.choice([-np.pi / 2, np.pi / 2]))
    return yaw


def _vertical_rays(from_points_m: np.ndarray, direction_z: float) -> np.ndarray:
    rays = np.zeros((len(from_points_m), 6))
    rays[:, :3] = from_points_m
    rays[:, 5] = direction_z
    return rays


def _inside_xy_box(points_m: np.ndarray, box_points_m: np.ndarray) -> np.ndarray:
    """(N,) bool: which of ``points_m`` (N, 3) lie within the (x, y) bounding box of ``box_points_m``."""
    low, high = box_points_m[:, :2].min(axis=0), box_points_m[:, :2].max(axis=0)
    return np.all((points_m[:, :2] >= low) & (points_m[:, :2] <= high), axis=1)


def drop_height_m(
    mesh: ObjectMesh, T_world_object: np.ndarray, supports: list[PlacedObject], casters: MeshCasters
) -> float:
    """How far (m) ``mesh`` at ``T_world_object`` (4, 4) can fall straight down.

    It falls until it touches the table (z = 0) or one of the ``supports`` (the objects already
    placed). Contact is found both ways: rays down from the falling mesh's vertices onto each
    support, and rays up from each support's vertices onto the falling mesh, so neither a vertex
    nor a face of either passes through the other; the error is bounded by the meshes' vertex
    spacing. Only the vertices inside the other's (x, y) bounding box cast rays: the others cannot
    hit it.
    """
    vertices = transform_points(T_world_object, mesh.vertices_m)
    gap = float(vertices[:, 2].min())
    for support in supports:
        support_vertices = support.vertices_world_m
        falling = vertices[_inside_xy_box(vertices, support_vertices)]
        rising = support_vertices[_inside_xy_box(support_vertices, vertices)]
        if len(falling):
            down = casters.t_hit(support.mesh, support.T_world_object, _vertical_rays(falling, -1.0))
            gap = min(gap, float(down.min()))
        if len(rising):
            gap = min(gap, float(casters.t_hit(mesh, T_world_object, _vertical_rays(rising, 1.0)).min()))
    return gap


def drop_onto(
    mesh: ObjectMesh, R_world_object: np.ndarray, xy_m: np.ndarray, supports: list[PlacedObject], casters: MeshCasters
) -> np.ndarray:
    """``T_world_object`` of ``mesh`` turned by ``R_world_object``, dropped at ``xy_m`` onto the supports."""
    rotated = mesh.vertices_m @ R_world_object.T
    top_of_supports = max([float(p.vertices_world_m[:, 2].max()) for p in supports], default=0.0)
    start_z = top_of_supports + 0.01 - rotated[:, 2].min()
    T = make_transform(R_world_object, [xy_m[0], xy_m[1], start_z])
    T[2, 3] -= drop_height_m(mesh, T, supports, casters)
    return T


# --------------------------------------------------------------------------- cameras


def orbit_poses(
    rng: np.random.Generator, orbit: OrbitConfig, target_world: np.ndarray, num_views: int, sweep: bool
) -> list[np.ndarray]:
    """``T_world_camera`` of ``num_views`` cameras looking at ``target_world`` from the orbit ranges.

    ``sweep``: azimuths advance around the target as a camera circling it would (DON's
    trajectories); otherwise they are independent.
    """
    start = rng.uniform(0, 2 * np.pi)
    poses = []
    for i in range(num_views):
        azimuth = start + 2 * np.pi * i / num_views + rng.normal(0, 0.1) if sweep else rng.uniform(0, 2 * np.pi)
        elevation = np.radians(rng.uniform(*orbit.elevation_deg_range))
        distance = rng.uniform(*orbit.distance_m_range)
        target = target_world + rng.normal(0, orbit.target_jitter_m, 3) * [1, 1, 0.5]
        direction = np.array(
            [np.cos(elevation) * np.cos(azimuth), np.cos(elevation) * np.sin(azimuth), np.sin(elevation)]
        )
        T_world_camera = look_at(target + distance * direction, target)
        roll = make_transform(axis_angle_to_matrix([0, 0, 1], np.radians(rng.uniform(-8, 8))), np.zeros(3))
        poses.append(T_world_camera @ roll)
    return poses


# --------------------------------------------------------------------------- single-shoe scenes


def don_style_mask(
    camera: PinholeCamera,
    depth_m: np.ndarray,
    T_world_camera: np.ndarray,
    centre_world: np.ndarray,
    cfg: RenderSingleConfig,
) -> np.ndarray:
    """(H, W) bool: pixels whose surface is above the table plane, inside the box around the shoe."""
    points_camera, uv = depth_to_points(camera, depth_m)
    points = transform_points(T_world_camera, points_camera)
    inside = (
        (points[:, 2] > cfg.mask_height_m)
        & (points[:, 2] < MASK_BOX_HEIGHT_M)
        & (np.abs(points[:, 0] - centre_world[0]) < cfg.mask_box_half_size_m)
        & (np.abs(points[:, 1] - centre_world[1]) < cfg.mask_box_half_size_m)
    )
    mask = np.zeros((camera.height, camera.width), dtype=bool)
    mask[uv[inside, 1], uv[inside, 0]] = True
    return mask


@dataclass
class _Counts:
    frames: int = 0
    seconds: float = 0.0
    object_pixels: int = 0
    valid_object_pixels: int = 0


def _render_single_scene(
    scene_dir: Path,
    obj_id: int,
    mesh: ObjectMesh,
    render: RenderConfig,
    cfg: RenderSingleConfig,
    rng: np.random.Generator,
    counts: _Counts,
) -> None:
    camera = camera_of(render)
    xy = rng.uniform(-0.1, 0.1, 2)
    T_world_object = drop_onto(mesh, resting_rotation(rng, cfg.on_side_prob), xy, [], MeshCasters())
    centre = transform_points(T_world_object, np.zeros((1, 3)))[0]
    renderer = SceneRenderer(
        [PlacedObject(1, mesh, T_world_object)], random_table(render.table_size_m, rng), tuple(render.background_rgb)
    )
    with DonSceneWriter(scene_dir, camera) as writer:
        truth = writer.partial_dir / GROUND_TRUTH_DIR
        write_yaml(truth / "object.yaml", {"obj_id": obj_id, "T_world_object": T_world_object.tolist()})
        for index, T_world_camera in enumerate(orbit_poses(rng, cfg.orbit, centre, cfg.views_per_scene, sweep=True)):
            start = time.perf_counter()
            out = renderer.render(camera, T_world_camera, random_light(render.lighting, rng), rng, render.rgb_noise_std)
            depth = apply_depth_sensor(out.depth_m, out.normals_camera, camera, render.sensor, rng)
            counts.seconds += time.perf_counter() - start
            exact = out.instance_id == 1
            writer.add_frame(
                index,
                out.rgb,
                depth,
                T_world_camera,
                mask=don_style_mask(camera, out.depth_m, T_world_camera, centre, cfg),
                rendered_depth_m=out.depth_m,
                timestamp=index,
            )
            write_mask(truth / f"{index:06d}_exact_mask.png", exact)
            write_object_coords(truth / object_coords_name(index), out.object_coords_m)
            counts.frames += 1
            counts.object_pixels += int(exact.sum())
            counts.valid_object_pixels += int((exact & (depth > 0)).sum())


def render_single_scenes(
    render: RenderConfig, cfg: RenderSingleConfig, models_dir: Path, out_dir: Path
) -> dict[str, float]:
    """Render ``cfg.num_scenes`` single-shoe scenes into ``out_dir/<scene>/`` (DON layout).

    Scenes show the N shoes in contiguous blocks (scene s shows the ``s * N // num_scenes``-th), so
    that any tail of the scenes, taken in name order, shows shoes that no earlier scene shows: the
    held-out scenes of a train/val split are held-out shoes. Returns metrics: frames,
    render seconds (ray casting, shading and sensor model), frames per second, the mean object
    pixels per frame and the fraction of them with a depth reading.
    """
    meshes = load_objects(models_dir)
    obj_ids = sorted(meshes)
    seeds = np.random.SeedSequence(cfg.seed).spawn(cfg.num_scenes)
    counts = _Counts()
    with PartialFolder(out_dir) as partial_dir:
        for s in tqdm(range(cfg.num_scenes), desc="render_single", unit="scene"):
            obj_id = obj_ids[s * len(obj_ids) // cfg.num_scenes]
            scene_dir = partial_dir / f"scene_{s:04d}_obj_{obj_id:06d}"
            _render_single_scene(
                scene_dir, obj_id, meshes[obj_id], render, cfg, np.random.default_rng(seeds[s]), counts
            )
    return _metrics(counts)


def _metrics(counts: _Counts) -> dict[str, float]:
    return {
        "frames": counts.frames,
        "render_seconds": counts.seconds,
        "frames_per_second": counts.frames / counts.seconds if counts.seconds else 0.0,
        "mean_object_pixels": counts.object_pixels / max(counts.frames, 1),
        "valid_depth_fraction": counts.valid_object_pixels / max(counts.object_pixels, 1),
    }


# --------------------------------------------------------------------------- clutter scenes


def place_clutter(
    meshes: dict[int, ObjectMesh],
    obj_ids: list[int],
    rng: np.random.Generator,
    cfg: RenderClutterConfig,
    casters: MeshCasters,
) -> list[PlacedObject]:
    """Drop the shoes ``obj_ids`` one by one around the origin; instance k is ``obj_ids[k - 1]``."""
    placed: list[PlacedObject] = []
    for k, obj_id in enumerate(obj_ids, start=1):
        mesh = meshes[obj_id]
        xy = rng.normal(0.0, cfg.spread_m, 2)
        placed.append(
            PlacedObject(k, mesh, drop_onto(mesh, resting_rotation(rng, cfg.on_side_prob), xy, placed, casters))
        )
    return placed


def place_distractors(
    shoes: list[PlacedObject], rng: np.random.Generator, cfg: RenderClutterConfig, casters: MeshCasters
) -> list[PlacedObject]:
    """Drop ``cfg.distractors_range`` distractors (:mod:`shoepose.synth.distractors`) after the shoes.

    They fall onto the table and the shoes at points spread twice as wide as the shoes', with
    instance ids after the shoes'. ``rng`` is a stream of its own, so the shoes, the cameras and the
    lights of a scene are the same with distractors or without.
    """
    low, high = cfg.distractors_range
    placed = list(shoes)
    for _ in range(int(rng.integers(low, high + 1))):
        mesh = random_distractor(rng)
        xy = rng.normal(0.0, 2 * cfg.spread_m, 2)
        placed.append(PlacedObject(len(placed) + 1, mesh, drop_onto(mesh, np.eye(3), xy, placed, casters)))
    return placed[len(shoes) :]


def _render_clutter_scene(
    scene_dir: Path,
    meshes: dict[int, ObjectMesh],
    ids: list[int],
    render: RenderConfig,
    cfg: RenderClutterConfig,
    rng: np.random.Generator,
    distractor_rng: np.random.Generator,
    casters: MeshCasters,
    counts: _Counts,
) -> list[float]:
    camera = camera_of(render)
    n = int(rng.integers(cfg.objects_range[0], cfg.objects_range[1] + 1))
    obj_ids = [int(i) for i in rng.choice(ids, size=n, replace=n > len(ids))]
    placed = place_clutter(meshes, obj_ids, rng, cfg, casters)
    centre = np.mean([p.T_world_object[:3, 3] for p in placed], axis=0)
    distractors = place_distractors(placed, distractor_rng, cfg, casters)
    table = random_table(render.table_size_m, rng)
    renderer = SceneRenderer(placed + distractors, table, tuple(render.background_rgb), casters)
    num_views = int(rng.integers(cfg.views_range[0], cfg.views_range[1] + 1))
    visible_fractions = []
    with BopSceneWriter(scene_dir) as writer:
        for im_id, T_world_camera in enumerate(orbit_poses(rng, cfg.orbit, centre, num_views, sweep=False)):
            start = time.perf_counter()
            out = renderer.render(camera, T_world_camera, random_light(render.lighting, rng), rng, render.rgb_noise_std)
            depth = apply_depth_sensor(out.depth_m, out.normals_camera, camera, render.sensor, rng)
            silhouettes = [renderer.silhouette(camera, T_world_camera, p.instance_id) for p in placed]
            counts.seconds += time.perf_counter() - start
            T_camera_world = invert_transform(T_world_camera)
            visible = [out.instance_id == p.instance_id for p in placed]
            info = writer.add_image(
                im_id,
                out.rgb,
                depth,
                camera,
                T_camera_world,
                [BopGt(obj_id, T_camera_world @ p.T_world_object) for p, obj_id in zip(placed, obj_ids)],
                silhouettes,
                visible,
            )
            write_depth_m(writer.partial_dir / CLEAN_DEPTH_DIR / f"{im_id:06d}.png", out.depth_m)
            out.object_coords_m[out.instance_id > len(placed)] = np.nan  # the shoes' coordinates only
            write_object_coords(writer.partial_dir / OBJECT_COORDS_DIR / f"{im_id:06d}.png", out.object_coords_m)
            visible_fractions += [entry["visib_fract"] for entry in info]
            counts.frames += 1
            counts.object_pixels += int(sum(v.sum() for v in visible))
            counts.valid_object_pixels += int(sum((v & (depth > 0)).sum() for v in visible))
    return visible_fractions


def render_clutter_scenes(
    render: RenderConfig, cfg: RenderClutterConfig, models_dir: Path, out_dir: Path, obj_ids: list[int] | None = None
) -> dict[str, float]:
    """Render ``cfg.num_scenes`` cluttered scenes into ``out_dir/NNNNNN/`` (BOP layout).

    Each scene's shoes are drawn from ``obj_ids`` (default: every model in ``models_dir``).
    Returns the metrics of :func:`render_single_scenes` plus the mean visible fraction of the
    instances and the mean number of instances per view.
    """
    meshes = load_objects(models_dir)
    ids = sorted(meshes) if obj_ids is None else sorted(obj_ids)
    unknown = sorted(set(ids) - set(meshes))
    if not ids or unknown:
        raise DataFileError(models_dir, f"expected models for the shoes {ids}, found none for {unknown or ids}")
    seeds = np.random.SeedSequence(cfg.seed).spawn(cfg.num_scenes)
    counts = _Counts()
    casters = MeshCasters()
    visible_fractions: list[float] = []
    with PartialFolder(out_dir) as partial_dir:
        for s in tqdm(range(cfg.num_scenes), desc=f"render {Path(out_dir).name}", unit="scene"):
            scene_rng, distractor_rng = np.random.default_rng(seeds[s]), np.random.default_rng(seeds[s].spawn(1)[0])
            visible_fractions += _render_clutter_scene(
                partial_dir / f"{s:06d}", meshes, ids, render, cfg, scene_rng, distractor_rng, casters, counts
            )
    metrics = _metrics(counts)
    metrics["mean_visible_fraction"] = float(np.mean(visible_fractions)) if visible_fractions else 0.0
    metrics["instances_per_view"] = len(visible_fractions) / max(counts.frames, 1)
    return metrics
