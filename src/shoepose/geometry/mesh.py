"""Triangle meshes of the object class, in their object frame.

The object frame (docs/architecture.md): origin at the centre of the mesh's axis-aligned bounding box, x from
heel to toe, z up out of the sole, y = z cross x. Vertices are in metres here; model files on disk
follow BOP and store millimetres (see :mod:`shoepose.io.models`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class ObjectMesh:
    """A closed, outward-oriented triangle mesh with per-vertex colour.

    vertices_m: (V, 3) float64, object frame, metres.
    triangles: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
    vertex_colors: (V, 3) float64 RGB in [0, 1].
    """

    vertices_m: np.ndarray
    triangles: np.ndarray
    vertex_colors: np.ndarray

    def __post_init__(self) -> None:
        v, f, c = self.vertices_m, self.triangles, self.vertex_colors
        if v.ndim != 2 or v.shape[1] != 3:
            raise ValueError(f"vertices_m: expected shape (V, 3), got {v.shape}")
        if f.ndim != 2 or f.shape[1] != 3:
            raise ValueError(f"triangles: expected shape (F, 3), got {f.shape}")
        if c.shape != v.shape:
            raise ValueError(f"vertex_colors: expected shape {v.shape} to match vertices_m, got {c.shape}")
        if f.size and (f.min() < 0 or f.max() >= len(v)):
            raise ValueError(f"triangles: indices must lie in [0, {len(v) - 1}], got [{f.min()}, {f.max()}]")

    @property
    def aabb_min_m(self) -> np.ndarray:
        return self.vertices_m.min(axis=0)

    @property
    def aabb_max_m(self) -> np.ndarray:
        return self.vertices_m.max(axis=0)

    def recentred(self) -> ObjectMesh:
        """The same mesh translated so that its bounding-box centre is the origin."""
        centre = 0.5 * (self.aabb_min_m + self.aabb_max_m)
        return ObjectMesh(self.vertices_m - centre, self.triangles, self.vertex_colors)
