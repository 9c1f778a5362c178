"""TSDF fusion: ours (``shoepose.fusion.tsdf.fuse_depth_frames``, Open3D's tensor ``VoxelBlockGrid``)
against Open3D's own example pipeline (``examples/python/reconstruction_system/integrate_scene.py``:
the legacy ``ScalableTSDFVolume``, and its ``UniformTSDFVolume`` sibling), on the same frames.

Frames: the template scene of ``results/demo`` (``fuse_template.scene``, its ``fuse_template.frames``
sensor depth images with poses), at the demo's voxel size and truncation; the legacy volumes get the
same intrinsics (pixel centres moved by +0.5 as Open3D integrates, see ``shoepose.fusion.tsdf``) so
the comparison is of the integrators alone. Time: integration and mesh extraction, the best of
``REPEATS``. Quality: each mesh gets the same table and stray-component removal, then the Chamfer
distance (mean, p95) to the true shoe mesh, both surfaces sampled at 4 points per mm^2; the true
mesh includes its unseen underside, so the numbers compare methods and are larger than
``fuse_template``'s (which keeps only the visible part).
Needs ``results/demo/`` from ``make demo`` (it says so and writes nothing when absent).
Run: ``.venv/bin/python benchmarks/bench_fusion.py`` (or ``make bench``).
"""

from __future__ import annotations

import time

import numpy as np
import open3d as o3d
from common import DEMO_RESULTS, demo_run_missing, write_result

from shoepose.config import read_config
from shoepose.fusion.fuse_template import evenly_spaced, select_scene, true_mesh_world
from shoepose.fusion.template import chamfer_distance_m, largest_component, remove_table, sample_surface_m
from shoepose.fusion.tsdf import fuse_depth_frames, open3d_intrinsic
from shoepose.geometry.transforms import invert_transform
from shoepose.io.don import read_don_scene

REPEATS = 3
POINTS_PER_M2 = 4.0e6
UNIFORM_CUBE_M = 0.5  # the UniformTSDFVolume's edge: a shoe is at most 0.32 m long


def open3d_example(
    kind: str, camera, depths, rgbs, poses, centre_world_m, voxel_m, trunc_m, max_depth_m
) -> o3d.geometry.TriangleMesh:
    """Open3D's legacy integration as its reconstruction-system example does it (``centre_world_m``
    places the uniform volume)."""
    K = open3d_intrinsic(camera).numpy()
    intrinsic = o3d.camera.PinholeCameraIntrinsic(camera.width, camera.height, K[0, 0], K[1, 1], K[0, 2], K[1, 2])
    colour = o3d.pipelines.integration.TSDFVolumeColorType.RGB8
    if kind == "ScalableTSDFVolume":
        volume = o3d.pipelines.integration.ScalableTSDFVolume(
            voxel_length=voxel_m, sdf_trunc=trunc_m, color_type=colour
        )
    else:  # a cube of UNIFORM_CUBE_M around the shoe, its floor just under the table
        resolution = int(np.ceil(UNIFORM_CUBE_M / voxel_m))
        origin = np.array([centre_world_m[0] - UNIFORM_CUBE_M / 2, centre_world_m[1] - UNIFORM_CUBE_M / 2, -0.05])
        volume = o3d.pipelines.integration.UniformTSDFVolume(
            length=resolution * voxel_m, resolution=resolution, sdf_trunc=trunc_m, color_type=colour, origin=origin
        )
    for depth, rgb, T_world_camera in zip(depths, rgbs, poses):
        rgbd = o3d.geometry.RGBDImage.create_from_color_and_depth(
            o3d.geometry.Image(np.ascontiguousarray(rgb)),
            o3d.geometry.Image(depth.astype(np.float32)),
            depth_scale=1.0,
            depth_trunc=max_depth_m,
            convert_rgb_to_intensity=False,
        )
        volume.integrate(rgbd, intrinsic, invert_transform(T_world_camera))
    return volume.extract_triangle_mesh()


def best_seconds(fuse) -> tuple[float, o3d.geometry.TriangleMesh]:
    times, mesh = [], None
    for _ in range(REPEATS):
        start = time.perf_counter()
        mesh = fuse()
        times.append(time.perf_counter() - start)
    return min(times), mesh


def main() -> None:
    if demo_run_missing("bench_fusion"):
        return
    cfg = read_config(DEMO_RESULTS.config_yaml).fuse_template
    scene = read_don_scene(select_scene(DEMO_RESULTS.single_scenes_dir, cfg.scene))
    indices = evenly_spaced(list(scene.frames), cfg.frames)
    depths = [scene.depth_m(i, prefer_rendered=False) for i in indices]
    rgbs = [scene.rgb(i) for i in indices]
    poses = [scene.frames[i].T_world_camera for i in indices]
    _, true_mesh = true_mesh_world(scene.scene_dir, DEMO_RESULTS.models_dir)
    true_points = sample_surface_m(true_mesh, POINTS_PER_M2, 0)
    centre = true_mesh.get_axis_aligned_bounding_box().get_center()  # where the uniform volume goes

    settings = (cfg.voxel_size_m, cfg.sdf_trunc_m, cfg.max_depth_m)
    methods = {
        "shoepose (VoxelBlockGrid)": lambda: fuse_depth_frames(scene.camera, depths, poses, *settings, colours=rgbs),
        "Open3D example (ScalableTSDFVolume)": lambda: open3d_example(
            "ScalableTSDFVolume", scene.camera, depths, rgbs, poses, centre, *settings
        ),
        "Open3D UniformTSDFVolume": lambda: open3d_example(
            "UniformTSDFVolume", scene.camera, depths, rgbs, poses, centre, *settings
        ),
    }
    rows = []
    for name, fuse in methods.items():
        seconds, mesh = best_seconds(fuse)
        row = {"method": name, "seconds": round(seconds, 3), "triangles": len(mesh.triangles)}
        if len(mesh.triangles):
            shoe = largest_component(remove_table(mesh, cfg.table_distance_m))
            chamfer = chamfer_distance_m(sample_surface_m(shoe, POINTS_PER_M2, 0), true_points)
            row |= {
                "chamfer_mean_mm": round(1000 * chamfer["mean"], 2),
                "chamfer_p95_mm": round(1000 * chamfer["p95"], 2),
            }
        rows.append(row)
        print(row)
    print(
        write_result(
            "fusion",
            {
                "scene": scene.scene_dir.name,
                "frames": len(indices),
                "voxel_size_m": cfg.voxel_size_m,
                "sdf_trunc_m": cfg.sdf_trunc_m,
                "rows": rows,
            },
        )
    )


if __name__ == "__main__":
    main()
