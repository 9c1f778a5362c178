"""Object model files in the BOP convention: triangle meshes in millimetres on disk.

- :func:`write_model_ply` writes binary PLY with vertex positions in millimetres, vertex normals and
  uchar RGB vertex colours, atomically (a temporary name in the same folder, then ``os.replace``).
  A textured mesh also gets ``<stem>_texture.npz`` beside it (:func:`texture_path`): its texture
  image and the texture coordinates of each triangle's corners, which the renderer samples per pixel.
- :func:`read_model` reads a PLY or OBJ mesh (with trimesh: polygons are triangulated, MTL lines
  are read whitespace-trimmed) and returns an :class:`ObjectMesh` in metres. Colours come from the
  file's vertex colours, else its face colours, else its texture (texture coordinates and an image,
  kept on the mesh), else uniform mid grey. A mesh with texture coordinates has its vertices merged
  where they share a position (the file splits them at texture seams), so that it stays closed.
- :func:`models_info` gives a model's ``models_info.json`` entry (millimetres).

In memory everything is in metres, in the object frame (see :mod:`shoepose.geometry.mesh`).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

import numpy as np
import open3d as o3d
import trimesh
from scipy.spatial import ConvexHull
from scipy.spatial.distance import pdist

from shoepose.errors import DataFileError
from shoepose.geometry.mesh import ObjectMesh, sample_texture

MM_PER_M = 1000.0
MESH_SUFFIXES = (".ply", ".obj")
MID_GREY = 0.5
# a model's largest extent, metres: outside these it is in another unit than objects.mesh_scale_to_m says
MODEL_EXTENT_RANGE_M = (0.001, 10.0)


def texture_path(model_path: str | Path) -> Path:
    """``<stem>_texture.npz`` beside the model file ``model_path``: the texture of a textured model."""
    model_path = Path(model_path)
    return model_path.with_name(f"{model_path.stem}_texture.npz")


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
        if mesh.textured:
            _write_texture(mesh, texture_path(path))
        os.replace(partial, path)
    finally:
        partial.unlink(missing_ok=True)


def _write_texture(mesh: ObjectMesh, path: Path) -> None:
    """``mesh``'s texture (uint8) and per-corner texture coordinates (float32) as ``path`` (npz), atomically."""
    with tempfile.NamedTemporaryFile(dir=path.parent, prefix=f".{path.stem}.", suffix=".npz", delete=False) as f:
        partial = Path(f.name)
        np.savez_compressed(f, texture=mesh.texture, triangle_uvs=mesh.triangle_uvs.astype(np.float32))
    os.replace(partial, path)


def _vertex_means(triangles: np.ndarray, corner_colours: np.ndarray, num_vertices: int) -> np.ndarray:
    """(V, 3) per-vertex sRGB in [0, 1]: the mean of ``corner_colours`` (F * 3, 3), one per triangle
    corner in ``triangles`` order, over each vertex's corners (mid grey for a vertex of no triangle)."""
    sums = np.zeros((num_vertices, 3))
    np.add.at(sums, triangles.ravel(), corner_colours)
    counts = np.bincount(triangles.ravel(), minlength=num_vertices)
    colours = np.full((num_vertices, 3), MID_GREY)
    colours[counts > 0] = sums[counts > 0] / counts[counts > 0, None]
    return colours


def _missing_mtl_textures(obj_path: Path) -> list[Path]:
    """The MTL files an OBJ names (``mtllib``) and the textures they name (``map_Kd``, its last word)
    that are not there."""
    missing = []
    for line in obj_path.read_text(errors="replace").splitlines():
        if not line.startswith("mtllib"):
            continue
        mtl_path = obj_path.parent / line[len("mtllib") :].strip()
        if not mtl_path.is_file():
            missing.append(mtl_path)
            continue
        for mtl_line in mtl_path.read_text(errors="replace").splitlines():
            words = mtl_line.split()
            if words and words[0].lower() == "map_kd" and len(words) > 1:
                if not (mtl_path.parent / words[-1]).is_file():
                    missing.append(mtl_path.parent / words[-1])
    return missing


def _welded(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The vertices with repeated positions merged (first occurrence kept, in order) and the
    triangles re-indexed to them."""
    _, first, inverse = np.unique(vertices, axis=0, return_index=True, return_inverse=True)
    order = np.argsort(first)
    new_index = np.empty(len(order), dtype=np.int64)
    new_index[order] = np.arange(len(order))
    return vertices[first[order]], new_index[inverse.ravel()][triangles]


def _read_trimesh(path: Path, expected: str) -> trimesh.Trimesh:
    if path.suffix.lower() == ".obj":
        missing = _missing_mtl_textures(path)
        if missing:
            raise DataFileError(path, f"names {missing[0]}, which is not there; {expected} with its MTL and textures")
    try:
        loaded = trimesh.load(str(path), force="mesh", process=False)
    except Exception as error:  # trimesh raises many kinds on a bad file
        raise DataFileError(path, f"unreadable ({error}); {expected}") from None
    if not isinstance(loaded, trimesh.Trimesh) or not len(loaded.faces):
        raise DataFileError(path, f"has no faces; {expected}")
    return loaded


def read_model(path: str | Path, scale_to_m: float = 0.001) -> ObjectMesh:
    """Read a PLY or OBJ mesh; vertices are multiplied by ``scale_to_m`` to give metres.

    Colours and texture as the module docstring says; a model written by :func:`write_model_ply`
    gets its texture back from :func:`texture_path`. Raises :class:`DataFileError` naming the file
    if it is missing, not PLY/OBJ, unreadable, without faces, with non-finite vertices, names a
    material or texture file that is not there, or spans less than 1 mm or more than 10 m.
    """
    path = Path(path)
    expected = "expected a PLY or OBJ mesh"
    if path.suffix.lower() not in MESH_SUFFIXES:
        raise DataFileError(path, f"{expected} (suffix .ply or .obj), got suffix {path.suffix!r}")
    if not path.is_file():
        raise DataFileError(path, f"no such file; {expected}")
    loaded = _read_trimesh(path, expected)
    vertices = np.asarray(loaded.vertices, dtype=np.float64) * scale_to_m
    triangles = np.asarray(loaded.faces, dtype=np.int64)
    if not np.isfinite(vertices).all():
        raise DataFileError(
            path, f"has {int(np.sum(~np.isfinite(vertices).all(axis=1)))} non-finite vertices; {expected}"
        )
    extent = float(np.ptp(vertices[np.unique(triangles)], axis=0).max())
    low, high = MODEL_EXTENT_RANGE_M
    if not low <= extent <= high:
        raise DataFileError(
            path,
            f"spans {extent:.3g} m at scale {scale_to_m:g}; expected {low:g}-{high:g} m "
            "(set objects.mesh_scale_to_m to the factor from the file's unit to metres)",
        )
    texture = triangle_uvs = None
    visual = loaded.visual
    if visual.kind == "vertex":
        colours = np.asarray(visual.vertex_colors, dtype=np.float64)[:, :3] / 255.0
    elif visual.kind == "face":
        face_colours = np.asarray(visual.face_colors, dtype=np.float64)[:, :3] / 255.0
        colours = _vertex_means(triangles, np.repeat(face_colours, 3, axis=0), len(vertices))
    elif isinstance(visual, trimesh.visual.TextureVisuals) and visual.uv is not None:
        image = getattr(visual.material, "image", None)
        if image is None:
            raise DataFileError(path, f"has texture coordinates but no texture image could be loaded; {expected}")
        texture = np.asarray(image.convert("RGB"), dtype=np.uint8)
        triangle_uvs = np.asarray(visual.uv, dtype=np.float64)[triangles]
        vertices, triangles = _welded(vertices, triangles)
        colours = _vertex_means(triangles, sample_texture(texture, triangle_uvs.reshape(-1, 2)), len(vertices))
    else:
        colours = np.full_like(vertices, MID_GREY)
    side = texture_path(path)
    if texture is None and side.is_file():
        try:
            with np.load(side) as stored:
                texture, triangle_uvs = stored["texture"], stored["triangle_uvs"].astype(np.float64)
        except (OSError, ValueError, KeyError) as error:
            raise DataFileError(side, f"unreadable ({error}); expected the texture of {path.name}") from None
    try:
        return ObjectMesh(vertices, triangles, np.clip(colours, 0.0, 1.0), texture, triangle_uvs)
    except ValueError as error:
        raise DataFileError(path, f"{error}; {expected}") from None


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
