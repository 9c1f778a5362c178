"""The E-step's Gaussian filter: sums over the observation of the joint kernel of each template vertex.

FilterReg (Gao and Tedrake, CVPR 2019) sums its Gaussian kernel with a permutohedral lattice; here
the kernel is truncated instead: each vertex links to the observation points within ``k``
(``kernel_truncation_std``) standard deviations of it (in space with a pose, in descriptor space
without), each with its exact kernel.

Conventions: template vertices ``p_i`` at the current pose, (M, 3) or K posed templates (K, M, 3),
with descriptors ``g_i`` (M, D); observation points ``u_j`` (N, 3) with descriptors ``f_j`` (N, D);
camera frame (camera at the origin), metres, descriptor units. The joint kernel is
``K_ij = exp(-|g_i - f_j|^2 / (2 sigma_f^2) - |p_i - u_j|^2 / (2 sigma^2))`` (``sigma_f``:
``sigma_descriptor``): the descriptor Gaussian alone with ``sigma = inf``, the spatial one alone
with ``sigma_f = inf``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from scipy.spatial import cKDTree

from shoepose.pose.fitness import observation_tree

_RADIUS_GROUP_RATIO = 1.25  # the truncated E-step searches vertices whose kernels differ by less at once
_GRID_BASE_M = 0.001  # the grids' cells: this times a power of _GRID_CELL_RATIO, metres
_GRID_CELL_RATIO = 1.25  # a grid serves radii down to its cell width over this


class KernelSums(NamedTuple):
    """Sums over observation points of the joint kernel K_ij, for each template vertex i.

    m0: (M,) sum_j K_ij. m1: (M, 3) sum_j K_ij u_j, metres. m2: (M,) sum_j K_ij |u_j|^2, m^2.
    """

    m0: np.ndarray
    m1: np.ndarray
    m2: np.ndarray


class Grid(NamedTuple):
    """The observation's points binned in a hashed grid of cubes ``cell_m`` wide from ``low_m`` (3,)
    metres (a counting sort into a power-of-two table of B buckets, Teschner et al.'s primes): bucket
    b's points are ``points_m[start[b]:start[b + 1]]`` (start (B + 1,)), each with its descriptor
    (N, D) and its cell (N, 3) int64 (two cells may share a bucket)."""

    cell_m: float
    low_m: np.ndarray
    start: np.ndarray
    cells: np.ndarray
    points_m: np.ndarray
    descriptors: np.ndarray


class ObservationIndex(NamedTuple):
    """The observation's points (N, 3) metres and descriptors (N, D), each with its KD-tree, and the
    grids of :func:`observation_grid` made so far, by level (filled as the E-steps ask for them)."""

    points_camera_m: np.ndarray
    descriptors_camera: np.ndarray
    tree_points: cKDTree
    tree_descriptors: cKDTree
    grids: dict[int, Grid]


def index_observation(points_camera_m: np.ndarray, descriptors_camera: np.ndarray) -> ObservationIndex:
    """The :class:`ObservationIndex` of observation points (N, 3) metres with descriptors (N, D)."""
    points_camera_m = np.ascontiguousarray(points_camera_m, dtype=np.float64)
    descriptors_camera = np.ascontiguousarray(descriptors_camera, dtype=np.float64)
    return ObservationIndex(
        points_camera_m, descriptors_camera, observation_tree(points_camera_m), cKDTree(descriptors_camera), {}
    )


def observation_grid(index: ObservationIndex, radius_m: float) -> Grid:
    """The :class:`Grid` of the observation whose cells are at least ``radius_m`` wide, and less than
    ``_GRID_CELL_RATIO`` times wider: ``_GRID_BASE_M`` times a power of that ratio, binned the first
    time it is asked for and kept in ``index.grids``. An EM run's kernel shrinks by a few per cent an
    iteration, so its E-steps mostly share a grid."""
    level = math.ceil(math.log(radius_m / _GRID_BASE_M, _GRID_CELL_RATIO))
    level += _GRID_BASE_M * _GRID_CELL_RATIO**level < radius_m  # rounding
    if level not in index.grids:
        cell_m = _GRID_BASE_M * _GRID_CELL_RATIO**level
        index.grids[level] = Grid(cell_m, *_bin(index.points_camera_m, index.descriptors_camera, cell_m))
    return index.grids[level]


def _sums(i: np.ndarray, j: np.ndarray, K: np.ndarray, points_camera_m: np.ndarray, M: int) -> KernelSums:
    """:class:`KernelSums` of the links (template i, observation j) with kernel values K, each (L,)."""
    u = points_camera_m[j]

    def per_vertex(values: np.ndarray) -> np.ndarray:  # float64 even with no links
        return np.bincount(i, values, M).astype(np.float64, copy=False)

    m1 = np.stack([per_vertex(K * u[:, c]) for c in range(3)], axis=1)
    return KernelSums(per_vertex(K), m1, per_vertex(K * np.einsum("ij,ij->i", u, u)))


def kernel_sums_brute_force(
    points_template_camera_m: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    sigma_m: float,
    sigma_descriptor: float,
) -> KernelSums:
    """The exact :class:`KernelSums` over all M x N pairs (for tests); ``sigma_m = inf``: descriptor kernel only.

    Template vertices at the current pose (M, 3) metres with descriptors (M, D); observation points
    (N, 3) with (N, D).
    """
    d2 = ((descriptors_template[:, None, :] - descriptors_camera[None, :, :]) ** 2).sum(axis=2) / sigma_descriptor**2
    if not np.isinf(sigma_m):
        d2 = d2 + ((points_template_camera_m[:, None, :] - points_camera_m[None, :, :]) ** 2).sum(axis=2) / sigma_m**2
    K = np.exp(-0.5 * d2)
    return KernelSums(K.sum(axis=1), K @ points_camera_m, K @ (points_camera_m * points_camera_m).sum(axis=1))


def kernel_sums_truncated(
    points_template_camera_m: np.ndarray,
    descriptors_template: np.ndarray,
    index: ObservationIndex,
    sigma_m: float | np.ndarray,
    sigma_descriptor: float,
    truncation_std: float,
    normals_camera: np.ndarray | None = None,
) -> KernelSums:
    """:class:`KernelSums` over the links within ``truncation_std`` standard deviations.

    Template vertices at the current pose (M, 3) metres, or K posed templates (K, M, 3) (several
    hypotheses at once), with descriptors (M, D); ``index`` of the observation. ``sigma_m``: the
    spatial kernel's sigma, one for all or (K,), each template's own; links within ``truncation_std``
    times it in space, each with its exact joint kernel; sums (M, ...) or (K, M, ...).
    ``normals_camera`` (as the vertices): their outward normals, for culling: a vertex facing away
    from the camera (``n . p >= 0``, :func:`shoepose.pose.observation.facing_camera`) gets no links.
    ``sigma_m = inf`` (a float): the descriptor kernel alone, vertices (M, 3), links within
    ``truncation_std * sigma_descriptor`` in descriptor space.

    With a pose, the links are found in a hashed grid of the observation (:func:`observation_grid`)
    and summed in compiled code, culling included (:func:`_grid_sums`), one search for the templates
    of each group of kernels (:func:`_radius_groups`); without one, a KD-tree pair search in
    descriptor space. Every dropped link weighs less than ``exp(-k^2 / 2)`` (``k = truncation_std``:
    0.011 at k = 3), so the sums never exceed the exact ones (:func:`kernel_sums_brute_force`).
    Measured at k = 3 (tests/test_registration.py: each vertex with four copies among the
    observation points, half a kernel sigma of noise, and clutter): with a spatial kernel, ``m0``
    within 1 % and the targets ``m1 / m0`` within 0.03 sigma for every vertex; descriptor-only,
    ``m0`` within 5 % and the targets within 5 mm (in a 20 cm box).
    """
    M = len(descriptors_template)
    if np.isscalar(sigma_m) and np.isinf(sigma_m):
        links = cKDTree(descriptors_template).sparse_distance_matrix(
            index.tree_descriptors, truncation_std * sigma_descriptor, output_type="ndarray"
        )
        K = np.exp(-0.5 * (links["v"] / sigma_descriptor) ** 2)
        return _sums(links["i"], links["j"], K, index.points_camera_m, M)
    stacked = np.ndim(points_template_camera_m) == 3

    def runs_of(values: np.ndarray) -> np.ndarray:  # (K, M, 3) float64, contiguous for the compiled search
        return np.ascontiguousarray(np.reshape(values, (-1, M, 3)), dtype=np.float64)

    posed, normals = runs_of(points_template_camera_m), None if normals_camera is None else runs_of(normals_camera)
    sigma_m = np.broadcast_to(np.asarray(sigma_m, dtype=np.float64), (len(posed),))
    descriptors = np.ascontiguousarray(descriptors_template, dtype=np.float64)
    inverse_descriptor_variance = 0.0 if np.isinf(sigma_descriptor) else 1.0 / sigma_descriptor**2

    def group_sums(runs: np.ndarray | slice) -> tuple[np.ndarray, np.ndarray, np.ndarray]:  # in the grid of the widest
        grid = observation_grid(index, truncation_std * float(sigma_m[runs].max()))
        return _grid_sums(
            posed[runs], None if normals is None else normals[runs], descriptors, np.ascontiguousarray(sigma_m[runs]),
            float(truncation_std), inverse_descriptor_variance, grid.cell_m, grid.low_m, grid.start, grid.cells,
            grid.points_m, grid.descriptors,
        )  # fmt: skip

    groups = _radius_groups(sigma_m)
    if len(groups) == 1:  # every template in one group
        sums = KernelSums(*group_sums(groups[0]))
    else:
        sums = KernelSums(np.zeros((len(posed), M)), np.zeros((len(posed), M, 3)), np.zeros((len(posed), M)))
        for runs in groups:
            for total, values in zip(sums, group_sums(runs)):
                total[runs] = values
    return sums if stacked else KernelSums(*(m[0] for m in sums))


@numba.njit(cache=True)
def _cell_hash(cx: int, cy: int, cz: int, mask: int) -> int:
    """The bucket of grid cell (cx, cy, cz) in a table of ``mask + 1`` buckets (Teschner et al.'s primes)."""
    return ((cx * 73856093) ^ (cy * 19349663) ^ (cz * 83492791)) & mask


@numba.njit(cache=True)
def _bin(u, f, cell_m):
    """The :class:`Grid` arrays (after ``cell_m``) of points u (N, 3) metres with descriptors f (N, D)
    in cubes ``cell_m`` wide: low (3,), start (B + 1,), cells (N, 3), the points and descriptors bucket
    by bucket; B, the least power of two at least 2N."""
    N, D = u.shape[0], f.shape[1]
    low = np.full(3, np.inf) if N else np.zeros(3)
    for j in range(N):
        for c in range(3):
            low[c] = min(low[c], u[j, c])
    buckets = 1
    while buckets < 2 * N:
        buckets *= 2
    mask = buckets - 1
    cell_of, bucket_of = np.empty((N, 3), np.int64), np.empty(N, np.int64)
    start = np.zeros(buckets + 1, np.int64)
    for j in range(N):
        for c in range(3):  # u - low >= 0: truncation is the floor
            cell_of[j, c] = int((u[j, c] - low[c]) / cell_m)
        bucket_of[j] = _cell_hash(cell_of[j, 0], cell_of[j, 1], cell_of[j, 2], mask)
        start[bucket_of[j] + 1] += 1
    for b in range(buckets):
        start[b + 1] += start[b]
    cells, u_binned, f_binned = np.empty((N, 3), np.int64), np.empty((N, 3)), np.empty((N, D))
    filled = start[:-1].copy()
    for j in range(N):  # element by element: a row slice is an array view, built anew each time
        k = filled[bucket_of[j]]
        filled[bucket_of[j]] += 1
        for c in range(3):
            cells[k, c], u_binned[k, c] = cell_of[j, c], u[j, c]
        for c in range(D):
            f_binned[k, c] = f[j, c]
    return low, start, cells, u_binned, f_binned


@numba.njit(cache=True)
def _grid_sums(points_m, normals, descriptors, sigma_m, truncation_std, inverse_descriptor_variance, cell_m, low, start,
               cells, u, f):  # fmt: skip
    """m0 (K, M), m1 (K, M, 3), m2 (K, M) of K posed templates' vertices (K, M, 3) metres, with their
    normals (K, M, 3) (None: no culling) and descriptors (M, D), each template at its sigma (K,)
    metres, truncated at ``truncation_std`` sigmas, at most ``cell_m``; over the observation's points
    within each vertex's radius, binned in the :class:`Grid` ``cell_m, low, start, cells, u, f``;
    ``inverse_descriptor_variance`` is 1 / sigma_descriptor^2 (0: geometry alone). A vertex whose
    normal faces away from the camera (``n . p >= 0``) gets no links.

    A vertex's links lie in the 27 cells around its own; of the points in those cells' buckets, only
    those of the cell itself are read (a bucket holds every cell hashed to it), and each one's distance
    is tested exactly. Compiled (numba), culling included: SciPy's KD-tree pair search, which this
    replaced, took about half of an oracle registration's E-step, and numpy's calls around it
    (culling, gathering the vertices that face the camera, scattering their sums back) most of the rest.
    """
    K, M, D, mask = points_m.shape[0], points_m.shape[1], f.shape[1], len(start) - 2
    m0, m1, m2 = np.zeros((K, M)), np.zeros((K, M, 3)), np.zeros((K, M))
    if u.shape[0] == 0:
        return m0, m1, m2
    for r in range(K):
        radius2, inverse_variance = (truncation_std * sigma_m[r]) ** 2, 1.0 / sigma_m[r] ** 2
        for i in range(M):
            px, py, pz = points_m[r, i, 0], points_m[r, i, 1], points_m[r, i, 2]
            if normals is not None and normals[r, i, 0] * px + normals[r, i, 1] * py + normals[r, i, 2] * pz >= 0.0:
                continue
            cx = int(np.floor((px - low[0]) / cell_m))  # floor: a vertex may lie below the points' box
            cy, cz = int(np.floor((py - low[1]) / cell_m)), int(np.floor((pz - low[2]) / cell_m))
            for x in range(cx - 1, cx + 2):
                for y in range(cy - 1, cy + 2):
                    for z in range(cz - 1, cz + 2):
                        b = _cell_hash(x, y, z, mask)
                        for k in range(start[b], start[b + 1]):
                            if cells[k, 0] != x or cells[k, 1] != y or cells[k, 2] != z:
                                continue
                            ux, uy, uz = u[k, 0], u[k, 1], u[k, 2]
                            distance2 = (px - ux) ** 2 + (py - uy) ** 2 + (pz - uz) ** 2
                            if distance2 > radius2:
                                continue
                            descriptor2 = 0.0
                            for c in range(D):
                                descriptor2 += (descriptors[i, c] - f[k, c]) ** 2
                            exponent = distance2 * inverse_variance + descriptor2 * inverse_descriptor_variance
                            K_ij = np.exp(-0.5 * exponent)
                            m0[r, i] += K_ij
                            m1[r, i, 0] += K_ij * ux
                            m1[r, i, 1] += K_ij * uy
                            m1[r, i, 2] += K_ij * uz
                            m2[r, i] += K_ij * (ux * ux + uy * uy + uz * uz)
    return m0, m1, m2


def _radius_groups(sigma_m: np.ndarray) -> list[np.ndarray | slice]:
    """The indices of ``sigma_m`` (K,), the templates' kernels, in groups whose largest sigma is at most
    ``_RADIUS_GROUP_RATIO`` times their smallest (a slice of all of them when that holds for all): the
    grid search of a group, its cells as wide as the group's widest kernel reaches (rounded up by
    :func:`observation_grid`), then reads at most that ratio squared as many points as each vertex's
    own kernel would need on a surface (and up to as much again for the rounding)."""
    if not len(sigma_m):
        return []
    if sigma_m.max() <= _RADIUS_GROUP_RATIO * sigma_m.min():
        return [slice(None)]
    order = np.argsort(sigma_m, kind="stable")
    sorted_sigma = sigma_m[order]
    groups, start = [], 0
    while start < len(order):
        stop = int(np.searchsorted(sorted_sigma, _RADIUS_GROUP_RATIO * sorted_sigma[start], side="right"))
        groups.append(order[start:stop])
        start = stop
    return groups
