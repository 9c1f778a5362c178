"""Object model files in the BOP convention: triangle meshes in millimetres on disk.

- :func:`write_model_ply` writes binary PLY with vertex positions in millimetres, vertex normals and
  uchar RGB vertex colours, atomically (a temporary name in the same folder, then ``os.replace``).
- :func:`read_model_ply` reads PLY or OBJ and returns an :class:`ObjectMesh` in metres. Colours come
  from the file's vertex colours; failing those, from its texture (an OBJ with a material and texture
  coordinates): each vertex gets the mean of the texels at its triangle corners; failing that, uniform
  mid grey.
- :func:`models_info` gives a model's ``models_info.json`` entry (millimetres).

In memory everything is in metres, in the object frame (see :mod:`shoepose.geometry.mesh`).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import open3d as o3d
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

from shoepose.errors import DataFileError
from shoepose.geometry.mesh import ObjectMesh

MM_PER_M = 1000.0
MESH_SUFFIXES = (".ply", ".obj")
MID_GREY = 0.5


def write_model_ply(mesh: ObjectMesh, path: str | Path) -> None:
    """Write ``mesh`` (metres) to ``path`` as binary PLY in millimetres, with normals and uchar colours."""
    path = Path(path)
    o3d_mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(mesh.vertices_m * MM_PER_M),
        o3d.utility.Vector3iVector(mesh.triangles.astype(np.int32)),
    )
    o3d_mesh.vertex_colors = o3d.utility.Vector3dVector(np.clip(mesh.vertex_colors, 0.0, 1.0))
    o3d_mesh.compute_vertex_normals()
    partial = path.with_name(f".{path.stem}.partial-{os.getpid()}.ply")  # open3d picks the format by suffix
    try:
        written = o3d.io.write_triangle_mesh(
            str(partial), o3d_mesh, write_ascii=False, write_vertex_normals=True, write_vertex_colors=True
        )
        if not written:
            raise OSError(f"{path}: open3d could not write the model")
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def _texture_colours(o3d_mesh: o3d.geometry.TriangleMesh, num_vertices: int) -> np.ndarray | None:
    """Per-vertex RGB (V, 3) averaged over each vertex's triangle corners, or None without a texture.

    open3d stores one UV per triangle corner (3F, 2) and one material (texture) index per triangle,
    and flips OBJ textures vertically when it loads them, so that image row = v * (height - 1);
    corners whose material has no image are left out.
    """
    textures = [np.asarray(image) for image in o3d_mesh.textures]
    uvs = np.asarray(o3d_mesh.triangle_uvs)
    triangles = np.asarray(o3d_mesh.triangles)
    if not any(t.size for t in textures) or len(uvs) != 3 * len(triangles):
        return None
    material_ids = np.asarray(o3d_mesh.triangle_material_ids)
    corner_material = np.repeat(material_ids if len(material_ids) else np.zeros(len(triangles), int), 3)
    corner_vertex = triangles.ravel()
    sums = np.zeros((num_vertices, 3))
    counts = np.zeros(num_vertices)
    for material, texture in enumerate(textures):
        corners = np.flatnonzero(corner_material == material)
        if not texture.size or not len(corners):
            continue
        height, width = texture.shape[:2]
        u, v = uvs[corners].T
        cols = np.clip(np.round(u * (width - 1)), 0, width - 1).astype(int)
        rows = np.clip(np.round(v * (height - 1)), 0, height - 1).astype(int)
        texels = texture.reshape(height, width, -1)[rows, cols, :3].astype(np.float64)
        texels = np.repeat(texels, 3, axis=1) if texels.shape[1] == 1 else texels  # grey images
        scale = np.iinfo(texture.dtype).max if np.issubdtype(texture.dtype, np.integer) else 1.0
        np.add.at(sums, corner_vertex[corners], texels / scale)
        np.add.at(counts, corner_vertex[corners], 1)
    if not counts.any():
        return None
    colours = np.full((num_vertices, 3), MID_GREY)
    seen = counts > 0
    colours[seen] = sums[seen] / counts[seen, None]
    return colours


def read_model_ply(path: str | Path, scale_to_m: float = 0.001) -> ObjectMesh:
    """Read a PLY or OBJ triangle mesh; vertices are multiplied by ``scale_to_m`` to give metres.

    Vertex colours are the file's, else sampled from its texture, else mid grey (see the module
    docstring). Raises :class:`DataFileError` if the file is missing, not PLY/OBJ, unreadable or has
    no triangles.
    """
    path = Path(path)
    expected = "expected a PLY or OBJ triangle mesh"
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DataFileError(path, f"{expected} (suffix .ply or .obj), got suffix {path.suffix!r}")
    if not path.is_file():
        raise DataFileError(path, f"no such file; {expected}")
    o3d_mesh = o3d.io.read_triangle_mesh(str(path))
    vertices = np.asarray(o3d_mesh.vertices, dtype=np.float64) * scale_to_m
    triangles = np.asarray(o3d_mesh.triangles, dtype=np.int64)
    if not len(triangles):
        raise DataFileError(path, f"unreadable or without triangles; {expected}")
    if o3d_mesh.has_vertex_colors():
        colours = np.asarray(o3d_mesh.vertex_colors, dtype=np.float64)
    else:
        colours = _texture_colours(o3d_mesh, len(vertices))
        if colours is None:
            colours = np.full_like(vertices, MID_GREY)
    return ObjectMesh(vertices, triangles, np.clip(colours, 0.0, 1.0))


def models_info(mesh: ObjectMesh) -> dict[str, float]:
    """The BOP ``models_info.json`` entry of ``mesh``, in millimetres.

    ``diameter``: the largest distance between two vertices (found among the convex hull's vertices);
    ``min_x, min_y, min_z``: the bounding box's lower corner; ``size_x, size_y, size_z``: its extent.
    """
    vertices = mesh.vertices_m * MM_PER_M
    extreme = vertices
    if len(vertices) > 4:  # "QJ" joggles the input so that flat meshes have a hull too
        extreme = vertices[ConvexHull(vertices, qhull_options="QJ").vertices]
    low, size = vertices.min(axis=0), np.ptp(vertices, axis=0)
    info = {"diameter": float(pdist(extreme).max()) if len(extreme) > 1 else 0.0}
    info.update({f"min_{axis}": float(value) for axis, value in zip("xyz", low)})
    info.update({f"size_{axis}": float(value) for axis, value in zip("xyz", size)})
    return info
