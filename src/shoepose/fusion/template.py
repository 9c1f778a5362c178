"""From the fused scene mesh to the class template: table removal, the shoe, resampling, its error.

Conventions: the world frame of the scene (z up, the table top is the plane z = 0, metres); meshes
are ``o3d.geometry.TriangleMesh`` in that frame, as :func:`shoepose.fusion.tsdf.fuse_depth_frames`
returns them. Point sets are (N, 3) float64 metres, normals (N, 3) unit vectors.

The template frame needs no ground truth: its origin is the centre of the template points'
axis-aligned bounding box in world axes, and its x, y, z axes are the world axes of the fused scene
(``T_world_template`` is a pure translation).

Chamfer distance between point sets A and B: ``d_AB`` holds, for every point of A, the Euclidean
distance to its nearest neighbour in B, and ``d_BA`` the same from B to A. ``mean`` and ``p95`` are
the mean and the 95th percentile of the union (concatenation) of ``d_AB`` and ``d_BA``;
``a_to_b_mean`` and ``b_to_a_mean`` the means of each. When A and B sample two surfaces uniformly at
one density rho (points per m^2), ``mean`` is the area-weighted mean, over both surfaces together,
of the distance to the other surface, plus a sampling floor of about 1 / (2 sqrt(rho)).
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
from scipy.spatial import cKDTree

from shoepose.geometry.camera import PinholeCamera, project
from shoepose.geometry.transforms import invert_transform, make_transform, transform_points

POISSON_INIT_FACTOR = 5  # Poisson-disk elimination starts from this many uniform samples per point


def _check_points(name: str, points: np.ndarray) -> np.ndarray:
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"{name}: expected shape (N, 3), got {points.shape}")
    return points


def remove_table(mesh: o3d.geometry.TriangleMesh, table_distance_m: float) -> o3d.geometry.TriangleMesh:
    """A copy of the world-frame ``mesh`` without its vertices at or below z = ``table_distance_m``
    (metres above the table plane z = 0) and the triangles using them."""
    if table_distance_m < 0:
        raise ValueError(f"table_distance_m: expected a distance >= 0, got {table_distance_m}")
    kept = o3d.geometry.TriangleMesh(mesh)
    kept.remove_vertices_by_mask(np.asarray(kept.vertices)[:, 2] <= table_distance_m)
    if len(kept.triangles) == 0:
        raise ValueError(
            f"remove_table: none of the mesh's {len(mesh.vertices)} vertices lies above z = {table_distance_m} m"
        )
    return kept


def largest_component(mesh: o3d.geometry.TriangleMesh) -> o3d.geometry.TriangleMesh:
    """A copy of ``mesh`` keeping only its connected component (triangles sharing edges) of largest area."""
    if len(mesh.triangles) == 0:
        raise ValueError("largest_component: the mesh has no triangles")
    cluster_of_triangle, _, cluster_area = mesh.cluster_connected_triangles()
    largest = int(np.argmax(np.asarray(cluster_area)))
    kept = o3d.geometry.TriangleMesh(mesh)
    kept.remove_triangles_by_mask(np.asarray(cluster_of_triangle) != largest)
    kept.remove_unreferenced_vertices()
    return kept


def sample_template(
    mesh: o3d.geometry.TriangleMesh, num_points: int, seed: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """``num_points`` Poisson-disk samples of the surface of ``mesh`` (Yuksel's sample elimination
    from ``POISSON_INIT_FACTOR * num_points`` area-uniform samples), the same for the same ``seed``.

    Returns ``points_m`` (N, 3) in the mesh's frame, ``normals`` (N, 3) unit vectors interpolated
    from the vertex normals, and ``colours`` (N, 3) RGB in [0, 1] interpolated from the vertex
    colours (None when the mesh has none).
    """
    if num_points < 1:
        raise ValueError(f"num_points: expected at least 1, got {num_points}")
    if len(mesh.triangles) == 0:
        raise ValueError("sample_template: the mesh has no triangles")
    surface = o3d.geometry.TriangleMesh(mesh)
    if not surface.has_vertex_normals():
        surface.compute_vertex_normals()
    o3d.utility.random.seed(int(seed))
    samples = surface.sample_points_poisson_disk(int(num_points), init_factor=POISSON_INIT_FACTOR)
    points = np.asarray(samples.points, dtype=np.float64)
    normals = np.asarray(samples.normals, dtype=np.float64)
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)
    colours = np.asarray(samples.colors, dtype=np.float64) if mesh.has_vertex_colors() else None
    return points, normals, colours


def sample_surface_m(mesh: o3d.geometry.TriangleMesh, points_per_m2: float, seed: int) -> np.ndarray:
    """(N, 3) area-uniform random samples of ``mesh``'s surface, N = ceil(area * ``points_per_m2``);
    the same for the same ``seed``."""
    if not points_per_m2 > 0:
        raise ValueError(f"points_per_m2: expected a positive density, got {points_per_m2}")
    count = int(np.ceil(mesh.get_surface_area() * points_per_m2))
    if count == 0:
        raise ValueError("sample_surface_m: the mesh has no area")
    o3d.utility.random.seed(int(seed))
    return np.asarray(mesh.sample_points_uniformly(count).points, dtype=np.float64)


def visible_from_cameras(
    points_world_m: np.ndarray,
    mesh: o3d.geometry.TriangleMesh,
    camera: PinholeCamera,
    T_world_cameras: list[np.ndarray],
    tolerance_m: float,
) -> np.ndarray:
    """(N,) bool: which points on the surface of world-frame ``mesh`` at least one camera sees.

    A point is seen by a camera when it projects inside the image (within half a pixel of its
    border) in front of the camera and the first hit of the ray from the camera centre towards it is
    no nearer than ``tolerance_m`` before it (nothing of ``mesh`` occludes it).
    """
    points = _check_points("points_world_m", points_world_m)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    seen = np.zeros(len(points), dtype=bool)
    for T_world_camera in T_world_cameras:
        centre = np.asarray(T_world_camera, dtype=np.float64)[:3, 3]
        uv, z = project(camera, transform_points(invert_transform(T_world_camera), points))
        with np.errstate(invalid="ignore"):
            inside = (z > 0) & np.all((uv >= -0.5) & (uv < [camera.width - 0.5, camera.height - 0.5]), axis=1)
        offsets = points[inside] - centre
        distance = np.linalg.norm(offsets, axis=1)
        rays = np.concatenate([np.broadcast_to(centre, offsets.shape), offsets / distance[:, None]], axis=1)
        t_hit = scene.cast_rays(o3d.core.Tensor(rays.astype(np.float32)))["t_hit"].numpy()
        seen[np.flatnonzero(inside)[t_hit >= distance - tolerance_m]] = True
    return seen


def template_frame(points_world_m: np.ndarray) -> np.ndarray:
    """``T_world_template`` (4, 4): world axes, origin at the centre of the points' (N, 3) bounding box."""
    points = _check_points("points_world_m", points_world_m)
    if len(points) == 0:
        raise ValueError("points_world_m: expected at least one point, got none")
    return make_transform(np.eye(3), 0.5 * (points.min(axis=0) + points.max(axis=0)))


def chamfer_distance_m(points_a: np.ndarray, points_b: np.ndarray) -> dict[str, float]:
    """The symmetric chamfer distance (module docstring) between (N, 3) and (M, 3) point sets, metres.

    Returns ``{"mean", "p95", "a_to_b_mean", "b_to_a_mean"}``.
    """
    a = _check_points("points_a", points_a)
    b = _check_points("points_b", points_b)
    if len(a) == 0 or len(b) == 0:
        raise ValueError(f"chamfer_distance_m: expected two non-empty point sets, got {len(a)} and {len(b)} points")
    a_to_b, _ = cKDTree(b).query(a)
    b_to_a, _ = cKDTree(a).query(b)
    both = np.concatenate([a_to_b, b_to_a])
    return {
        "mean": float(both.mean()),
        "p95": float(np.percentile(both, 95)),
        "a_to_b_mean": float(a_to_b.mean()),
        "b_to_a_mean": float(b_to_a.mean()),
    }
