"""TSDF fusion of posed depth images into one triangle mesh in the world frame.

Conventions (those of :mod:`shoepose.geometry.camera`): OpenCV camera frame, pixel centres at
integer (u, v), depth is z-depth in metres with 0 = no reading, poses are ``T_world_camera``
(camera-to-world, metres). Colours are (H, W, 3) uint8 RGB images registered to the depth.

The volume is Open3D's sparse ``o3d.t.geometry.VoxelBlockGrid`` (blocks of 8^3 voxels allocated
where the depth puts a surface), so it needs no bounds. Its integration reads, for a voxel that
projects to (fx x / z + cx, fy y / z + cy), the pixel whose square [i, i + 1) x [j, j + 1) holds
that point: pixel centres at half-integers (measured: given our K unchanged, a sphere seen from one
view is fused half a pixel off). It is therefore given ``cx + 0.5`` and ``cy + 0.5``, so that the
depth of our pixel (u, v) is integrated along the ray through (u, v); tests/test_fusion.py checks
this to a twentieth of a pixel. The surface is extracted with marching cubes over the voxels that have
been observed (integration weight above ``MIN_WEIGHT``). The volume's hash map is filled in
parallel, so the same frames give the same surface in another vertex and triangle order on each
run (measured on the demo's template scene), and the template sampled from it would differ; the mesh
is returned in a canonical order (:func:`in_canonical_order`).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d

from shoepose.geometry.camera import PinholeCamera
from shoepose.geometry.transforms import invert_transform

BLOCK_RESOLUTION = 8  # voxels along each side of a block
INITIAL_BLOCKS = 20_000  # initial capacity of the block hash map; it grows as needed
MIN_WEIGHT = 0.5  # voxels with a lower integration weight (never observed: 0) stay out of the surface

_CPU = o3d.core.Device("CPU:0")


def _check_frames(
    camera: PinholeCamera,
    depths_m: list[np.ndarray],
    T_world_cameras: list[np.ndarray],
    colours: list[np.ndarray] | None,
) -> None:
    if len(depths_m) == 0:
        raise ValueError("depths_m: expected at least one depth image, got none")
    if len(T_world_cameras) != len(depths_m):
        raise ValueError(
            f"T_world_cameras: expected {len(depths_m)} poses, one per depth image, got {len(T_world_cameras)}"
        )
    if colours is not None and len(colours) != len(depths_m):
        raise ValueError(f"colours: expected {len(depths_m)} images, one per depth image, got {len(colours)}")
    size = (camera.height, camera.width)
    for k, depth in enumerate(depths_m):
        if np.shape(depth) != size:
            raise ValueError(f"depths_m[{k}]: expected shape {size} to match the camera, got {np.shape(depth)}")
        if np.shape(T_world_cameras[k]) != (4, 4):
            raise ValueError(f"T_world_cameras[{k}]: expected shape (4, 4), got {np.shape(T_world_cameras[k])}")
        if colours is not None and (np.shape(colours[k]) != size + (3,) or np.asarray(colours[k]).dtype != np.uint8):
            raise ValueError(
                f"colours[{k}]: expected a uint8 array of shape {size + (3,)}, got "
                f"{np.asarray(colours[k]).dtype} {np.shape(colours[k])}"
            )


def open3d_intrinsic(camera: PinholeCamera) -> o3d.core.Tensor:
    """(3, 3) float64 intrinsic tensor for VoxelBlockGrid: our K with the principal point + 0.5 px."""
    K = camera.K.copy()
    K[0, 2] += 0.5
    K[1, 2] += 0.5
    return o3d.core.Tensor(K, o3d.core.float64)


def fuse_depth_frames(
    camera: PinholeCamera,
    depths_m: list[np.ndarray],
    T_world_cameras: list[np.ndarray],
    voxel_size_m: float,
    sdf_trunc_m: float,
    max_depth_m: float,
    colours: list[np.ndarray] | None = None,
) -> o3d.geometry.TriangleMesh:
    """Fuse depth images into a TSDF volume and extract its zero level set.

    camera: the intrinsics of every frame. depths_m: K (H, W) float depth images, metres, 0 (or NaN) = no
    reading; readings beyond ``max_depth_m`` are ignored. T_world_cameras: K (4, 4) camera-to-world
    poses. voxel_size_m: voxel edge, metres; sdf_trunc_m: truncation distance of the signed distance,
    metres (at least one voxel). colours: K (H, W, 3) uint8 RGB images, or None.

    Returns a world-frame mesh (vertices in metres, unit vertex normals pointing out of the surface
    towards the cameras, vertex colours in [0, 1] when ``colours`` is given). ValueError on
    mismatched inputs, and when nothing was fused.
    """
    _check_frames(camera, depths_m, T_world_cameras, colours)
    if not (voxel_size_m > 0 and max_depth_m > 0):
        raise ValueError(f"voxel_size_m, max_depth_m: expected positive values, got {voxel_size_m}, {max_depth_m}")
    if sdf_trunc_m < voxel_size_m:
        raise ValueError(f"sdf_trunc_m: expected at least voxel_size_m = {voxel_size_m}, got {sdf_trunc_m}")
    names, dtypes, channels = ["tsdf", "weight"], [o3d.core.float32, o3d.core.float32], [1, 1]
    if colours is not None:
        names.append("color")
        dtypes.append(o3d.core.float32)
        channels.append(3)
    grid = o3d.t.geometry.VoxelBlockGrid(
        attr_names=names,
        attr_dtypes=dtypes,
        attr_channels=channels,
        voxel_size=float(voxel_size_m),
        block_resolution=BLOCK_RESOLUTION,
        block_count=INITIAL_BLOCKS,
        device=_CPU,
    )
    intrinsic = open3d_intrinsic(camera)
    depth_settings = (1.0, float(max_depth_m), float(sdf_trunc_m / voxel_size_m))  # scale, max, truncation (voxels)
    for k, depth in enumerate(depths_m):
        depth = np.where(np.isfinite(depth), depth, 0.0).astype(np.float32)  # NaN: no reading
        if not ((depth > 0) & (depth <= max_depth_m)).any():
            continue  # Open3D refuses a frame that touches no block
        depth_image = o3d.t.geometry.Image(o3d.core.Tensor(depth))
        extrinsic = o3d.core.Tensor(invert_transform(T_world_cameras[k]), o3d.core.float64)
        blocks = grid.compute_unique_block_coordinates(depth_image, intrinsic, extrinsic, *depth_settings)
        if colours is None:
            grid.integrate(blocks, depth_image, intrinsic, extrinsic, *depth_settings)
        else:
            rgb = np.ascontiguousarray(colours[k], dtype=np.float32) / 255.0
            colour_image = o3d.t.geometry.Image(o3d.core.Tensor(rgb))
            grid.integrate(blocks, depth_image, colour_image, intrinsic, extrinsic, *depth_settings)
    mesh = grid.extract_triangle_mesh(weight_threshold=MIN_WEIGHT).to_legacy() if grid.hashmap().size() else None
    if mesh is None or len(mesh.triangles) == 0:
        with np.errstate(invalid="ignore"):
            readings = sum(int(((d > 0) & (d <= max_depth_m)).sum()) for d in depths_m)
        raise ValueError(
            f"TSDF fusion of {len(depths_m)} depth images ({readings} readings within max_depth_m = {max_depth_m} m) "
            f"produced no surface (voxel_size_m = {voxel_size_m}, sdf_trunc_m = {sdf_trunc_m})"
        )
    mesh = in_canonical_order(mesh)
    mesh.compute_vertex_normals()
    return mesh


def in_canonical_order(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """The same surface with its vertices sorted by (x, y, z) (colours along) and its triangles, each
    starting at its smallest vertex index (orientation kept), sorted by their indices: a mesh's order
    depends only on its geometry. Normals are not carried over."""
    vertices = np.asarray(mesh.vertices)
    order = np.lexsort(vertices.T[::-1])
    new_index = np.empty_like(order)
    new_index[order] = np.arange(len(order))
    triangles = new_index[np.asarray(mesh.triangles)]
    roll = (triangles.argmin(axis=1)[:, None] + np.arange(3)) % 3
    triangles = np.take_along_axis(triangles, roll, axis=1)
    triangles = triangles[np.lexsort(triangles.T[::-1])]
    out = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(vertices[order]), o3d.utility.Vector3iVector(triangles.astype(np.int32))
    )
    if mesh.has_vertex_colors():
        out.vertex_colors = o3d.utility.Vector3dVector(np.asarray(mesh.vertex_colors)[order])
    return out
