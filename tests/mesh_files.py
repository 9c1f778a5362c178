"""Meshes as users bring them, written by the tests: textured OBJ boxes of quads whose MTL names its
texture with a trailing space, and PLY boxes with vertex colours. Sizes are millimetres."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import open3d as o3d

# the cube's corners (x, y, z in {0, 1}) and its six faces as outward quads
CORNERS = np.array([(x, y, z) for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=float)
QUADS = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]


def framed_texture(size: int = 16, border: int = 3) -> np.ndarray:
    """(size, size, 3) uint8 RGB: a red frame around a blue centre, the same under every flip."""
    image = np.full((size, size, 3), (220, 40, 30), np.uint8)
    image[border:-border, border:-border] = (30, 60, 220)
    return image


def write_textured_box_obj(
    folder: Path, stem: str, size_mm, texture: np.ndarray, corner_uvs=((0, 0), (1, 0), (1, 1), (0, 1))
) -> Path:
    """``folder/stem.obj`` (six quads, each mapping ``corner_uvs`` onto the texture), ``stem.mtl``
    (``map_Kd <stem>.png `` with a trailing space) and ``stem.png``; returns the OBJ's path."""
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f"{stem}.png"), cv2.cvtColor(texture, cv2.COLOR_RGB2BGR))
    (folder / f"{stem}.mtl").write_text(f"newmtl skin\nKd 1 1 1\nmap_Kd {stem}.png \n")
    lines = [f"mtllib {stem}.mtl"]
    lines += [f"v {x} {y} {z}" for x, y, z in CORNERS * np.asarray(size_mm, dtype=float)]
    lines += [f"vt {u} {v}" for u, v in corner_uvs]
    lines.append("usemtl skin")
    lines += ["f " + " ".join(f"{v + 1}/{k + 1}" for k, v in enumerate(quad)) for quad in QUADS]
    path = folder / f"{stem}.obj"
    path.write_text("\n".join(lines) + "\n")
    return path


def write_coloured_box_ply(path: Path, size_mm, colour) -> Path:
    """A closed box (8 vertices, 12 triangles) with one vertex colour (RGB in [0, 1]) as PLY."""
    triangles = [t for a, b, c, d in QUADS for t in ((a, b, c), (a, c, d))]
    mesh = o3d.geometry.TriangleMesh(
        o3d.utility.Vector3dVector(CORNERS * np.asarray(size_mm, dtype=float)), o3d.utility.Vector3iVector(triangles)
    )
    mesh.vertex_colors = o3d.utility.Vector3dVector(np.tile(colour, (8, 1)))
    assert o3d.io.write_triangle_mesh(str(path), mesh)
    return path


def write_box_class(mesh_dir: Path) -> None:
    """The tests' class of boxes: two textured OBJ crates of quads and a PLY box with vertex colours,
    of three different side lengths each (so each has the three half turns as its symmetries)."""
    write_textured_box_obj(mesh_dir, "a_crate", [200, 120, 100], framed_texture())
    write_textured_box_obj(mesh_dir, "b_crate", [260, 150, 90], framed_texture())
    write_coloured_box_ply(mesh_dir / "c_box.ply", [240, 160, 70], (0.2, 0.6, 0.3))


def box_overrides(mesh_dir: Path) -> str:
    """The Hydra overrides of the ci profile on the class of boxes in ``mesh_dir``: every stage, with
    multi-link on two mask sources only (the shoes' DAG tries every combination). A list value is
    quoted, so that Snakemake's YAML reading of ``--config`` keeps it one override."""
    return (
        f"profile=ci,objects.source=mesh_dir,objects.mesh_dir={mesh_dir},objects.mesh_scale_to_m=0.001,"
        'objects.class_name=box,"estimate_poses.mask_sources=[maskrcnn_slic,gt]","estimate_poses.methods=[multilink]"'
    )
