"""A procedural generator of one class of shoes: closed, coloured triangle meshes in the object frame.

Object frame (docs/architecture.md): origin at the centre of the mesh's axis-aligned bounding box, x from heel
to toe, z up out of the sole, y = z cross x (so +y is the shoe's left side), metres.

Construction. Each shoe is drawn as a :class:`ShoeParams` from the seed, then built in a
construction frame with the same axes but the heel at x = 0, the toe at x = length and the ground
at z = 0, where every part is an approximate signed distance (negative inside, metres):

- the footprint: a plan outline ``|y| <= half_width(x)`` (heel and toe ends shaped by superellipse
  caps: round or square-ish heel, round or pointed toe), turned into a 2D signed distance with a
  Euclidean distance transform;
- the sole: the footprint between a bottom that rises at the toe (toe spring) and a top whose
  thickness falls from heel to forefoot, with a rounded bottom edge;
- the upper: the footprint inset by the sole's overhang, up to a top height that slopes from the heel
  collar down to the toe box, its top edge rounded with a radius that grows towards the toe;
- the ankle opening: an ellipse in plan over the heel half, kept inside the upper by a wall, carved
  from a floor just above the sole up through the top;
- the tongue: a plate leaning back from the front of the opening, standing above the upper.

The distances become an anti-aliased occupancy (clipped to [0, 1] over one voxel) on a voxel grid of
``voxel_size_m`` padded with empty voxels, which is Gaussian-smoothed (sigma one voxel); the 0.5 level
is extracted with marching cubes, so the surface is closed. Degenerate and duplicate faces are
dropped, the faces are oriented outward (positive signed volume), the surface is Taubin-smoothed a
little, coloured per vertex from its position (sole, ankle lining, tongue with lace bands, toe cap,
heel counter and a patterned upper), scaled so its x extent is exactly the drawn length and
re-centred on its bounding box.
"""

from __future__ import annotations

import colorsys
from dataclasses import dataclass

import numpy as np
from scipy import ndimage, sparse
from scipy.interpolate import PchipInterpolator
from skimage.measure import marching_cubes

from shoepose.config import ProceduralShoeConfig
from shoepose.geometry.mesh import ObjectMesh

PATTERNS = ("plain", "stripes", "two_tone", "speckle")
TOE_SHAPES = ("round", "pointed")
HEEL_SHAPES = ("round", "square")

RGB = tuple[float, float, float]

_PAD_VOXELS = 4  # empty voxels around the shape: the smoothed occupancy stays below 0.5 at the border
_PLAN_SUPERSAMPLING = 4  # the footprint's distance transform runs on a grid this much finer
_TAUBIN_ITERATIONS = 4


@dataclass(frozen=True)
class ShoeParams:
    """Everything that makes one shoe of the class; lengths in metres, colours RGB in [0, 1].

    ``heel_width_frac`` and ``waist_width_frac`` are the footprint's width at the heel and at the
    waist (the arch) as fractions of ``width_m`` (its widest, at the ball of the foot). ``toe_box_m``
    is the height of the upper above the sole at the toe; ``sole_overhang_m`` how far the sole sticks
    out beyond the upper; ``collar_dip_m`` how far the collar dips at the ankles; ``tongue_rise_m``
    how far the tongue stands above the upper's top at the front of the ankle opening.
    """

    length_m: float
    width_m: float
    height_m: float
    toe_shape: str
    heel_shape: str
    heel_width_frac: float
    waist_width_frac: float
    sole_heel_m: float
    sole_toe_m: float
    toe_spring_m: float
    sole_overhang_m: float
    toe_box_m: float
    collar_dip_m: float
    tongue_rise_m: float
    lace_period_m: float
    pattern: str
    pattern_seed: int
    sole_rgb: RGB
    upper_rgb: RGB
    accent_rgb: RGB
    toe_cap_rgb: RGB
    heel_rgb: RGB
    tongue_rgb: RGB
    laces_rgb: RGB
    lining_rgb: RGB


def _hsv(rng: np.random.Generator, h: tuple[float, float], s: tuple[float, float], v: tuple[float, float]) -> RGB:
    """A colour drawn uniformly in the given hue (wrapping), saturation and value ranges."""
    return colorsys.hsv_to_rgb(rng.uniform(*h) % 1.0, rng.uniform(*s), rng.uniform(*v))


def _contrasting(rng: np.random.Generator, others: list[RGB], min_distance: float) -> RGB:
    """A random colour at least ``min_distance`` (Euclidean, RGB) away from each of ``others``."""
    while True:
        colour = _hsv(rng, (0, 1), (0, 0.9), (0.1, 1))
        if all(np.linalg.norm(np.subtract(colour, other)) >= min_distance for other in others):
            return colour


# (hue, saturation, value) ranges of the kinds of sole: white, black rubber, gum, coloured
_SOLE_HSV_RANGES = (
    ((0, 1), (0, 0.08), (0.85, 0.97)),
    ((0, 1), (0, 0.1), (0.08, 0.2)),
    ((0.07, 0.11), (0.45, 0.7), (0.55, 0.8)),
    ((0, 1), (0.3, 0.9), (0.3, 0.9)),
)


def _draw_colours(rng: np.random.Generator) -> dict[str, RGB]:
    """The ``*_rgb`` fields of :class:`ShoeParams`; the tongue stands out from the upper and its accent."""
    sole = _hsv(rng, *_SOLE_HSV_RANGES[rng.integers(len(_SOLE_HSV_RANGES))])
    upper = _hsv(rng, (0, 1), (0.1, 0.9), (0.25, 0.95))
    hue = colorsys.rgb_to_hsv(*upper)[0]
    accent = _hsv(rng, (hue + 0.25, hue + 0.75), (0.4, 1.0), (0.3, 1.0))
    tongue = _contrasting(rng, [upper, accent], 0.35)
    return {
        "sole_rgb": sole,
        "upper_rgb": upper,
        "accent_rgb": accent,
        "toe_cap_rgb": accent if rng.random() < 0.4 else _contrasting(rng, [upper], 0.2),
        "heel_rgb": accent if rng.random() < 0.4 else _contrasting(rng, [upper], 0.2),
        "tongue_rgb": tongue,
        "laces_rgb": _contrasting(rng, [tongue], 0.45),
        "lining_rgb": _hsv(rng, (0, 1), (0, 0.3), (0.1, 0.3)),
    }


def draw_shoe_params(seed: int, cfg: ProceduralShoeConfig) -> ShoeParams:
    """The shoe for ``seed``: sizes from ``cfg``'s ranges, shapes, colours and pattern (deterministic)."""
    rng = np.random.default_rng(seed)
    length = rng.uniform(*cfg.length_m_range)
    height = length * rng.uniform(*cfg.height_ratio_range)
    sole_heel = height * rng.uniform(0.25, 0.32)
    collar = height - sole_heel
    return ShoeParams(
        length_m=length,
        width_m=length * rng.uniform(*cfg.width_ratio_range),
        height_m=height,
        toe_shape=TOE_SHAPES[rng.integers(len(TOE_SHAPES))],
        heel_shape=HEEL_SHAPES[rng.integers(len(HEEL_SHAPES))],
        heel_width_frac=rng.uniform(0.72, 0.84),
        waist_width_frac=rng.uniform(0.70, 0.80),
        sole_heel_m=sole_heel,
        sole_toe_m=sole_heel * rng.uniform(0.45, 0.7),
        toe_spring_m=length * rng.uniform(0.025, 0.06),
        sole_overhang_m=length * rng.uniform(0.01, 0.02),
        toe_box_m=collar * rng.uniform(0.5, 0.65),
        collar_dip_m=collar * rng.uniform(0.15, 0.3),
        tongue_rise_m=collar * rng.uniform(0.12, 0.25),
        lace_period_m=length * rng.uniform(0.05, 0.07),
        pattern=PATTERNS[rng.integers(len(PATTERNS))],
        pattern_seed=int(rng.integers(2**31)),
        **_draw_colours(rng),
    )


def _round_intersection(a: np.ndarray, b: np.ndarray, radius: np.ndarray | float) -> np.ndarray:
    """Signed distance of the intersection of two regions, its edge rounded with ``radius``."""
    corner = np.hypot(np.maximum(a + radius, 0.0), np.maximum(b + radius, 0.0))
    return np.minimum(-radius, np.maximum(a, b)) + corner


class _ShoeShape:
    """The parts of one shoe as functions of construction-frame position (metres, ground at z = 0)."""

    def __init__(self, p: ShoeParams, voxel_size_m: float) -> None:
        self.p = p
        L, half = p.length_m, 0.5 * p.width_m
        self.width_profile = PchipInterpolator(
            [0.0, 0.15, 0.42, 0.68, 0.82, 1.0],
            [p.heel_width_frac, p.heel_width_frac, p.waist_width_frac, 1.0, 0.96, 0.85],
        )
        if p.heel_shape == "round":
            self.heel_cap = (p.heel_width_frac * half, 2.0)  # (cap length, superellipse exponent)
        else:
            self.heel_cap = (0.45 * p.heel_width_frac * half, 3.5)
        self.toe_cap = (0.15 * L, 2.3) if p.toe_shape == "round" else (0.26 * L, 1.25)
        self.opening_front_m = 0.40 * L
        self.opening_centre_m = 0.235 * L
        self.wall_m = max(0.007, 2.5 * voxel_size_m)  # thick enough to survive smoothing
        self.floor_m = max(0.005, 1.5 * voxel_size_m)
        collar = p.height_m - p.sole_heel_m
        self.upper_height = PchipInterpolator(
            [0.0, self.opening_front_m / L, 0.78, 1.0], [collar, 0.88 * collar, p.toe_box_m, 0.92 * p.toe_box_m]
        )
        self.fillet_frac = PchipInterpolator([0.0, 0.4, 0.75, 1.0], [0.3, 0.45, 0.8, 0.85])
        self.tongue_top_m = float(self.upper_top(np.array(self.opening_front_m))) + p.tongue_rise_m
        self.top_m = max(float(self.upper_top(np.linspace(0.0, L, 256)).max()), self.tongue_top_m)
        self._plan_grid(voxel_size_m / _PLAN_SUPERSAMPLING)

    # ---------------------------------------------------------------- functions of x (heel -> toe)

    def half_width(self, x: np.ndarray) -> np.ndarray:
        """Half-width of the sole's footprint at ``x`` (zero outside [0, length])."""
        L = self.p.length_m
        mid = 0.5 * self.p.width_m * self.width_profile(np.clip(x / L, 0.0, 1.0))
        (heel_len, heel_exp), (toe_len, toe_exp) = self.heel_cap, self.toe_cap
        s_heel = np.clip((heel_len - x) / heel_len, 0.0, 1.0)
        s_toe = np.clip((x - (L - toe_len)) / toe_len, 0.0, 1.0)
        caps = (1 - s_heel**heel_exp) ** (1 / heel_exp) * (1 - s_toe**toe_exp) ** (1 / toe_exp)
        return np.where((x >= 0) & (x <= L), mid * caps, 0.0)

    def sole_bottom(self, x: np.ndarray) -> np.ndarray:
        """Height of the sole's underside: zero under the heel, rising quadratically at the toe."""
        s = np.clip((x / self.p.length_m - 0.62) / 0.38, 0.0, 1.0)
        return self.p.toe_spring_m * s**2

    def sole_top(self, x: np.ndarray) -> np.ndarray:
        """Height of the sole's top: its thickness falls smoothly from heel to forefoot."""
        s = np.clip((x / self.p.length_m - 0.25) / 0.4, 0.0, 1.0)
        blend = s * s * (3 - 2 * s)
        return self.sole_bottom(x) + self.p.sole_heel_m + (self.p.sole_toe_m - self.p.sole_heel_m) * blend

    def upper_top(self, x: np.ndarray) -> np.ndarray:
        """Height of the top of the upper: the heel collar sloping down over the laces to the toe box."""
        return self.sole_top(x) + self.upper_height(np.clip(x / self.p.length_m, 0.0, 1.0))

    def fillet(self, x: np.ndarray) -> np.ndarray:
        """Radius of the upper's rounded top edge: small at the collar, a dome over the toe."""
        u = np.clip(x / self.p.length_m, 0.0, 1.0)
        reach = np.minimum(0.45 * self.p.width_m - self.p.sole_overhang_m, self.upper_height(u))
        return self.fillet_frac(u) * reach

    # ---------------------------------------------------------------- functions of (x, y)

    def collar_top(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """:meth:`upper_top` lowered at the sides of the ankle opening (a smooth dip, deepest at its middle)."""
        back = self.opening_centre_m - 0.7 * (self.opening_front_m - self.opening_centre_m)
        s = np.clip((x - back) / (self.opening_front_m - back), 0.0, 1.0)
        side = np.clip(np.abs(y) / (0.5 * self.p.width_m), 0.0, 1.0)
        return self.upper_top(x) - self.p.collar_dip_m * np.sin(np.pi * s) ** 2 * side**2

    def _plan_grid(self, step: float) -> None:
        """The footprint's signed distance on a fine (x, y) grid, for :meth:`plan_distance`."""
        margin = 2 * _PAD_VOXELS * step * _PLAN_SUPERSAMPLING
        self.plan_origin = np.array([-margin, -0.5 * self.p.width_m - margin])
        self.plan_step = step
        xs = self.plan_origin[0] + step * np.arange(int(np.ceil((self.p.length_m + 2 * margin) / step)) + 1)
        ys = self.plan_origin[1] + step * np.arange(int(np.ceil((self.p.width_m + 2 * margin) / step)) + 1)
        inside = np.abs(ys)[None, :] <= self.half_width(xs)[:, None]
        outside_distance = ndimage.distance_transform_edt(~inside) * step
        inside_distance = ndimage.distance_transform_edt(inside) * step
        self.plan_sdf = np.where(inside, 0.5 * step - inside_distance, outside_distance - 0.5 * step)

    def plan_distance(self, x: np.ndarray, y: np.ndarray) -> np.ndarray:
        """Signed distance (m) in plan to the sole's footprint outline; ``x``, ``y`` broadcast together."""
        x, y = np.broadcast_arrays(x, y)
        coords = np.stack([(x - self.plan_origin[0]) / self.plan_step, (y - self.plan_origin[1]) / self.plan_step])
        return ndimage.map_coordinates(self.plan_sdf, coords.reshape(2, -1), order=1, mode="nearest").reshape(x.shape)

    def opening_distance(self, x: np.ndarray, y: np.ndarray, plan: np.ndarray) -> np.ndarray:
        """Signed distance (approximate) in plan to the ankle opening, which keeps a wall inside the upper."""
        semi_x = self.opening_front_m - self.opening_centre_m
        semi_y = 0.4 * self.p.width_m * self.p.heel_width_frac
        ellipse = (np.hypot((x - self.opening_centre_m) / semi_x, y / semi_y) - 1.0) * min(semi_x, semi_y)
        return np.maximum(ellipse, plan + self.p.sole_overhang_m + self.wall_m)

    # ---------------------------------------------------------------- the solid

    def distance(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Approximate signed distance (m) to the shoe's surface; ``x``, ``y``, ``z`` broadcast together."""
        plan = self.plan_distance(x, y)
        sole = np.maximum(_round_intersection(plan, self.sole_bottom(x) - z, 0.004), z - self.sole_top(x))
        upper = np.maximum(
            _round_intersection(plan + self.p.sole_overhang_m, z - self.collar_top(x, y), self.fillet(x)),
            0.5 * (self.sole_bottom(x) + self.sole_top(x)) - z,
        )
        cavity = np.maximum(self.opening_distance(x, y, plan), self.sole_top(x) + self.floor_m - z)
        return np.minimum(np.maximum(np.minimum(sole, upper), -cavity), self.tongue_distance(x, y, z))

    def tongue_distance(self, x: np.ndarray, y: np.ndarray, z: np.ndarray) -> np.ndarray:
        """Signed distance (approximate) to the tongue: a plate of wall thickness, leaning back 25 degrees."""
        base = self.tongue_top_m - self.p.tongue_rise_m
        across = x - (self.opening_front_m - 0.5 * self.wall_m) + np.tan(np.radians(25.0)) * (z - base)
        half_width = 0.35 * self.p.heel_width_frac * self.p.width_m
        side_and_top = _round_intersection(np.abs(y) - half_width, z - self.tongue_top_m, 0.6 * half_width)
        plate = np.maximum(np.abs(across) - 0.5 * self.wall_m, self.sole_top(x) + self.floor_m - z)
        return np.maximum(plate, side_and_top)


# --------------------------------------------------------------------------- colours


def _lattice_noise(seed: int, points: np.ndarray, cell_m: float) -> np.ndarray:
    """Value noise in [0, 1] at ``points`` (N, 3): random values on a lattice of ``cell_m``, trilinear."""
    lo = points.min(axis=0)
    cells = np.ceil((points.max(axis=0) - lo) / cell_m).astype(int) + 2
    lattice = np.random.default_rng(seed).random(tuple(cells))
    return ndimage.map_coordinates(lattice, ((points - lo) / cell_m).T, order=1, mode="nearest")


def _vertex_colours(shape: _ShoeShape, points: np.ndarray, voxel_size_m: float) -> np.ndarray:
    """RGB (N, 3) in [0, 1] for surface ``points`` (N, 3) in the construction frame.

    Parts, the later painted over the earlier: the upper in the shoe's pattern, the heel counter, the
    toe cap, the laces area (a top strip over the front half: tongue colour with lace bands across
    x), the lining (inside the ankle opening), the tongue and the sole (below the sole's top).
    """
    p = shape.p
    L = p.length_m
    x, y, z = points.T
    sole_top = shape.sole_top(x)
    rise = np.clip((z - sole_top) / shape.upper_height(np.clip(x / L, 0, 1)), 0.0, 1.0)  # 0 at sole, 1 on top
    half = shape.half_width(x)
    tolerance = 0.35 * voxel_size_m

    colours = np.empty((len(points), 3))
    pattern_colour = np.broadcast_to(np.array(p.upper_rgb), colours.shape)
    if p.pattern == "stripes":
        band = ((x + 0.7 * z) / (0.09 * L)) % 1.0 < 0.3
        pattern_colour = np.where(band[:, None], p.accent_rgb, pattern_colour)
    elif p.pattern == "two_tone":
        panel = rise < 0.3 + 0.35 * (1 - x / L)
        pattern_colour = np.where(panel[:, None], p.accent_rgb, pattern_colour)
    elif p.pattern == "speckle":
        dots = _lattice_noise(p.pattern_seed, points, 0.006) > 0.75
        pattern_colour = np.where(dots[:, None], p.accent_rgb, pattern_colour)
    colours[:] = pattern_colour

    heel_counter = x < L * (0.2 - 0.08 * rise)
    toe_cap = x > L * (0.83 + 0.3 * (y / p.width_m) ** 2)
    lace_start, lace_end = shape.opening_front_m - 0.02 * L, 0.74 * L
    laces_area = (x > lace_start) & (x < lace_end) & (np.abs(y) < 0.42 * half) & (rise > 0.6)
    lace_band = laces_area & (((x - lace_start) / p.lace_period_m) % 1.0 < 0.35) & (np.abs(y) < 0.34 * half)
    lining = shape.opening_distance(x, y, shape.plan_distance(x, y)) < tolerance
    tongue = shape.tongue_distance(x, y, z) < tolerance
    sole = z < sole_top + tolerance
    for part, rgb in (
        (heel_counter, p.heel_rgb),
        (toe_cap, p.toe_cap_rgb),
        (laces_area, p.tongue_rgb),
        (lace_band, p.laces_rgb),
        (lining, p.lining_rgb),
        (tongue, p.tongue_rgb),
        (sole, p.sole_rgb),
    ):
        colours[part] = rgb
    return colours


# --------------------------------------------------------------------------- the mesh


def _surface(shape: _ShoeShape, voxel_size_m: float) -> tuple[np.ndarray, np.ndarray]:
    """Marching-cubes surface of the smoothed occupancy: vertices (V, 3) m, triangles (F, 3)."""
    p = shape.p
    pad = _PAD_VOXELS * voxel_size_m
    bounds = ((0.0, p.length_m), (-0.5 * p.width_m, 0.5 * p.width_m), (0.0, shape.top_m))
    axes = [np.arange(lo - pad, hi + pad + voxel_size_m, voxel_size_m) for lo, hi in bounds]
    x, y, z = np.meshgrid(*axes, indexing="ij", sparse=True)
    occupancy = np.clip(0.5 - shape.distance(x, y, z) / voxel_size_m, 0.0, 1.0)
    occupancy = ndimage.gaussian_filter(occupancy, sigma=1.0)
    occupancy = np.pad(occupancy, 1)  # an empty border, so that the surface is closed whatever the shape
    vertices, triangles, _, _ = marching_cubes(occupancy, 0.5, spacing=(voxel_size_m,) * 3, allow_degenerate=False)
    return vertices + [a[0] - voxel_size_m for a in axes], triangles.astype(np.int64)


def _cleaned(vertices: np.ndarray, triangles: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Drop faces with a repeated vertex and repeated faces, then unused vertices."""
    t = triangles
    t = t[(t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 2] != t[:, 0])]
    _, first = np.unique(np.sort(t, axis=1), axis=0, return_index=True)
    t = t[np.sort(first)]
    used, t = np.unique(t, return_inverse=True)
    return vertices[used], t.reshape(-1, 3)


def signed_volume(vertices: np.ndarray, triangles: np.ndarray) -> float:
    """Volume (m^3) enclosed by a closed mesh: positive when its faces are CCW seen from outside."""
    a, b, c = (vertices[triangles[:, i]] for i in range(3))
    return float(np.einsum("ij,ij->", a, np.cross(b, c)) / 6.0)


def _taubin(vertices: np.ndarray, triangles: np.ndarray, iterations: int) -> np.ndarray:
    """Taubin lambda|mu smoothing with uniform weights (shrinks far less than Laplacian smoothing)."""
    n = len(vertices)
    rows = triangles.ravel()
    cols = np.roll(triangles, -1, axis=1).ravel()
    adjacency = sparse.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n, n)).tocsr()
    adjacency = ((adjacency + adjacency.T) > 0).astype(np.float64)
    mean_of_neighbours = sparse.diags(1.0 / np.asarray(adjacency.sum(axis=1)).ravel()) @ adjacency
    for _ in range(iterations):
        for factor in (0.5, -0.53):
            vertices = vertices + factor * (mean_of_neighbours @ vertices - vertices)
    return vertices


def build_shoe(params: ShoeParams, voxel_size_m: float) -> ObjectMesh:
    """The closed, outward-oriented, coloured mesh of ``params`` in the object frame (metres)."""
    if voxel_size_m <= 0:
        raise ValueError(f"voxel_size_m: expected > 0, got {voxel_size_m}")
    shape = _ShoeShape(params, voxel_size_m)
    vertices, triangles = _cleaned(*_surface(shape, voxel_size_m))
    if signed_volume(vertices, triangles) < 0:
        triangles = triangles[:, ::-1].copy()
    vertices = _taubin(vertices, triangles, _TAUBIN_ITERATIONS)
    colours = _vertex_colours(shape, vertices, voxel_size_m)
    vertices = vertices * (params.length_m / np.ptp(vertices[:, 0]))
    return ObjectMesh(vertices, triangles, colours).recentred()


def generate_shoe(seed: int, cfg: ProceduralShoeConfig) -> ObjectMesh:
    """The shoe for ``seed`` (deterministic): :func:`draw_shoe_params` then :func:`build_shoe`."""
    return build_shoe(draw_shoe_params(seed, cfg), cfg.voxel_size_m)
