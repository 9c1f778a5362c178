"""Triangle meshes of the object class, in their object frame.

The object frame (docs/architecture.md): origin at the centre of the mesh's axis-aligned bounding box, x from
heel to toe, z up out of the sole, y = z cross x. Vertices are in metres here; model files on disk
follow BOP and store millimetres (see :mod:`shoepose.io.models`).

A textured mesh also has a texture image and texture coordinates per triangle corner: ``u`` runs
left to right and ``v`` bottom to top of the image (OBJ's convention), both repeating outside
[0, 1]. Its vertex colours are then the mean of the texture over each vertex's corners, for the
consumers that want one colour per vertex.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import cv2
import numpy as np

REMAP_ROW = 1024


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """(N, 3) float64 sRGB in [0, 1]: the (Ht, Wt, 3) uint8 ``texture`` sampled bilinearly at (N, 2)
    texture coordinates ``uv`` (module docstring), repeating outside [0, 1]."""
    height, width = texture.shape[:2]
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    columns = (uv[:, 0] % 1.0) * width - 0.5  # texel centres at (i + 0.5) / width
    rows = (1.0 - uv[:, 1] % 1.0) * height - 0.5
    # cv2.remap takes maps of under 32767 rows: lay the N points out in rows of REMAP_ROW
    padded = -len(uv) % REMAP_ROW
    maps = [np.pad(a, (0, padded)).astype(np.float32).reshape(-1, REMAP_ROW) for a in (columns, rows)]
    texels = cv2.remap(texture, maps[0], maps[1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP)
    return texels.reshape(-1, 3)[: len(uv)].astype(np.float64) / 255.0


@dataclass(frozen=True)
class ObjectMesh:
    """A closed, outward-oriented triangle mesh with per-vertex colour and an optional texture.

    vertices_m: (V, 3) float64, object frame, metres.
    triangles: (F, 3) int64 vertex indices, counter-clockwise seen from outside.
    vertex_colors: (V, 3) float64 sRGB in [0, 1].
    texture: None, or (Ht, Wt, 3) uint8 sRGB, row 0 at the top.
    triangle_uvs: None, or (F, 3, 2) float64 texture coordinates of each triangle's corners; given
        exactly when ``texture`` is.
    """

    vertices_m: np.ndarray
    triangles: np.ndarray
    vertex_colors: np.ndarray
    texture: np.ndarray | None = None
    triangle_uvs: np.ndarray | None = None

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
        if (self.texture is None) != (self.triangle_uvs is None):
            raise ValueError("texture, triangle_uvs: expected both or neither")
        if self.texture is not None:
            t, uv = self.texture, self.triangle_uvs
            if t.dtype != np.uint8 or t.ndim != 3 or t.shape[2] != 3 or not t.size:
                raise ValueError(f"texture: expected a non-empty (Ht, Wt, 3) uint8 image, got {t.dtype} {t.shape}")
            if uv.shape != (len(f), 3, 2):
                raise ValueError(f"triangle_uvs: expected shape ({len(f)}, 3, 2), got {uv.shape}")

    @property
    def textured(self) -> bool:
        return self.texture is not None

    def surface_colors(self, triangle_index: np.ndarray, weights: np.ndarray) -> np.ndarray:
        """(K, 3) float64 sRGB in [0, 1] at K surface points, each given by its triangle (K,) and the
        barycentric weights (K, 3) of that triangle's corners: sampled from the texture where there is
        one, else interpolated from the vertex colours."""
        weights = np.asarray(weights, dtype=np.float64)
        if self.texture is None:
            return np.einsum("kc,kcd->kd", weights, self.vertex_colors[self.triangles[triangle_index]])
        uv = np.einsum("kc,kcd->kd", weights, self.triangle_uvs[triangle_index])
        return sample_texture(self.texture, uv)

    @property
    def aabb_min_m(self) -> np.ndarray:
        return self.vertices_m.min(axis=0)

    @property
    def aabb_max_m(self) -> np.ndarray:
        return self.vertices_m.max(axis=0)

    def recentred(self) -> ObjectMesh:
        """The same mesh translated so that its bounding-box centre is the origin."""
        centre = 0.5 * (self.aabb_min_m + self.aabb_max_m)
        return dataclasses.replace(self, vertices_m=self.vertices_m - centre)
