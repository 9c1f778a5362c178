"""Multi-link registration: each template vertex pulled towards a Gaussian-weighted mean of observation points.

The report's eqs. (2)-(3), solved as FilterReg (Gao and Tedrake, CVPR 2019) solves a Gaussian
mixture registration: an EM loop whose E-step is a Gaussian filter and whose M-step is a weighted
rigid fit.

Conventions: template vertex ``v_i`` (M, 3) in the template frame with outward normal ``n_i`` and
descriptor ``g_i`` (M, D); observation point ``u_j`` (N, 3) in the camera frame (camera at the
origin) with descriptor ``f_j`` (N, D); metres, descriptor units. The pose is ``T_camera_template``
(4, 4); ``p_i = T v_i``. Pose updates are left perturbations ``T <- exp(xi) @ T``.

E-step. The joint kernel of a template vertex and an observation point is
``K_ij = exp(-|g_i - f_j|^2 / (2 sigma_f^2) - |p_i - u_j|^2 / (2 sigma^2))`` (``sigma_f`` is
``sigma_descriptor``), with sums ``m0_i = sum_j K_ij``, ``m1_i = sum_j K_ij u_j`` (3,) and
``m2_i = sum_j K_ij |u_j|^2``. With ``sigma = inf`` (no pose yet) the kernel is the descriptor
Gaussian alone. The outlier component is CPD's and FilterReg's: a uniform density over the
observation's bounding boxes in space (V_x) and descriptor space (V_f) with mixture weight
``w = outlier_weight``, which in kernel-mass units adds ``c = w / (1 - w) N kappa / V`` to every
normaliser (``kappa``, the kernel's integral: ``(2 pi)^(D / 2) sigma_f^D``, times
``(2 pi)^(3 / 2) sigma^3`` with the spatial part; ``V = V_f``, times ``V_x`` with it). The
posterior of link ij is ``K_ij / (m0_i + c)``, vertex i's target is ``m1_i / m0_i`` and its weight
``lambda_i = m0_i / (m0_i + c)``. With a pose and ``cull_back_faces``, only the vertices facing
the camera (``n_i . p_i < 0`` after rotation) have links: a single view sees no others.

The fast E-step (:func:`kernel_sums_truncated`) is a truncated kernel, FilterReg's permutohedral
lattice replaced by a search for each vertex's links: with a pose, the observation points within
``k sigma`` of it in space (``k`` is ``kernel_truncation_std``), found in a hashed grid of cells at
least as wide as the largest radius (:func:`observation_grid`: binned once per observation and cell
width) and summed in compiled code, back faces culled there too (:func:`_grid_sums`, numba), each
with its exact joint kernel; without one, those within ``k sigma_f`` in descriptor space (a KD-tree
built once per registration).
Every dropped link weighs less than ``exp(-k^2 / 2)`` (0.011 at k = 3). Tolerance against
:func:`kernel_sums_brute_force`, measured at k = 3 on random data where every vertex has four
copies among the observation points (half a kernel sigma of noise) and clutter around them
(tests/test_registration.py): with a spatial kernel, ``m0`` within 1 % and the targets
``m1 / m0`` within 0.03 sigma for every vertex; descriptor-only, ``m0`` within 5 % and the targets
within 5 mm (in a 20 cm box). The truncated sums never exceed the exact ones. A wide kernel (the
hypotheses' 10 cm) links each vertex to most of the observation's points, and its grid has only a
few cells: the search then reads every pair, as fast as the matrix products that summed such
kernels until the twenty-second session.

Runs side by side. The hypotheses' short runs, the kept ones' convergence and the refinements of
:mod:`shoepose.pose.refine` are many EM runs on one observation. :func:`_em` runs them together:
each iteration, one E-step over the vertices of every run still going, each vertex at its own run's
kernel (grouped so that one search serves kernels within ``_RADIUS_GROUP_RATIO`` of each other),
then each run's own M-step, solved for all of them at once. Each run goes exactly as it would alone
(tests/test_registration.py, to 1e-9), and stops on its own: converged, out of iterations, or
with every link lost. With the numpy calls of one iteration shared by up to 24 runs, a DON
registration (24 short runs, 3 kept, 23 turns refined) takes half the time it took run by run.

M-step. Weighted Kabsch, ``min_T sum_i lambda_i |T v_i - m1_i / m0_i|^2`` in closed form; or, with
``point_to_plane``, one Gauss-Newton step on the twist of
``sum_i lambda_i ((n_i . r_i)^2 + point_to_point_weight |r_i|^2)``, ``r_i = T v_i - m1_i / m0_i``
and ``n_i`` rotated by the current pose (the point term keeps the descriptors' pull along the
surface, without which the plane term slides on views of few planes). Then FilterReg's
closed-form variance at the new pose,
``sigma^2 = sum_i sum_j K_ij |p_i - u_j|^2 / (m0_i + c) / (3 sum_i lambda_i)``, kept at or above
``sigma_min_m``. Converged when the update's twist norm (radians and metres) and the change of
sigma (metres) are both below ``tolerance``; at most ``multilink_iterations`` iterations.

Global registration (no initial pose): the descriptor-only E-step's soft links give one initial
pose by weighted Kabsch. ``hypotheses`` more come from minimal sets of three of the best descriptor
nearest-neighbour matches (the quarter of template vertices with the nearest matches), each kept
only when its three template edges, at least a fifth of the template's extent, agree with the
observation's within 10 %. Each of those poses is also tried turned about the template's principal
axes through its centroid, by ``hypothesis_turns`` (:func:`principal_turns`): ``half_turns``, 180 deg
about each axis, for a descriptor that does not tell a shoe's heel from its toe, or its top from its
sole; ``length_axis``, the 8 rotations that keep its length on its line (rolled by quarter turns,
or end for end); ``rotation_group``, the 24 rotations that lay the axes along one another's lines,
for one that does not tell its top from its side either. Each candidate runs ``hypothesis_iterations`` EM
iterations from ``sigma_init_m`` (0: none) and is ranked by ``hypothesis_score``:
``"descriptor"``, over template vertices within ``inlier_distance_m`` of their nearest observation
point, the sum of those pairs' descriptor kernels; ``"fitness"``, the fraction of template
vertices within ``inlier_distance_m`` (:mod:`shoepose.pose.fitness`, geometry alone, for
descriptors too ambiguous to rank poses by). With ``hypothesis_voxel_size_m`` > 0 those short runs
see the observation averaged per voxel of that size (:func:`shoepose.pose.observation.voxel_average`:
from a wide kernel each vertex links to nearly every point, so this is where the time goes); the
hypotheses themselves, their ranking and everything after it see the observation itself. The
``hypotheses_kept`` best go on to convergence on the observation itself (a kept pose that loses
every link there is dropped); :func:`shoepose.pose.registration.register` refines each and keeps
the one of best fitness.

Scale. The shoes of a class differ in size (the demo's are 22-32 cm long, its template 25 cm), and
a rigid template fits a much bigger or smaller shoe only in part. With ``scale_min < scale_max`` the
template's size is a seventh unknown: vertex i sits at ``p_i = T (c + s (v_i - c))``, scaled by
``s`` about ``c`` (the class frame's origin: :attr:`shoepose.pose.registration.Template.centre_m`),
and the point-to-plane M-step's Gauss-Newton step also solves for ``d log s`` (its Jacobian column
is ``p_i - T c``), the result clipped to [``scale_min``, ``scale_max``]. The hypotheses' short runs
keep ``s = 1`` (from a wide kernel a free scale shrinks the template into the middle of the
observation); the kept ones' convergence and geometric refinement estimate it. The Kabsch M-step
keeps it fixed (a configuration with a scale range needs ``point_to_plane``).

Geometry alone. With ``sigma_descriptor = inf`` the descriptor factor leaves the kernel and the
outlier constant (``kappa / V`` is then the spatial part alone): FilterReg's point-set registration,
which :mod:`shoepose.pose.refine` runs as a local refinement.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numba
import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from shoepose.config import HYPOTHESIS_TURNS, RegistrationConfig
from shoepose.geometry.transforms import invert_transform, make_transform, scale_about, transform_points
from shoepose.geometry.twist import transform_to_twist, twist_to_transform
from shoepose.pose.fitness import fitness, observation_tree
from shoepose.pose.observation import voxel_average

_MATCH_FRACTION = 0.25  # minimal sets are drawn from this best fraction of descriptor matches
_MIN_EDGE_FRACTION = 0.2  # a minimal set's edges: at least this fraction of the template's extent
_EDGE_TOLERANCE = 0.1  # relative disagreement allowed between template and observation edge lengths
_DRAWS_PER_HYPOTHESIS = 20  # minimal sets drawn per hypothesis wanted, before giving up
_RADIUS_GROUP_RATIO = 1.25  # the truncated E-step searches vertices whose kernels differ by less at once
_GRID_BASE_M = 0.001  # the grids' cells: this times a power of _GRID_CELL_RATIO, metres
_GRID_CELL_RATIO = 1.25  # a grid serves radii down to its cell width over this


class NoCorrespondences(Exception):
    """Every template vertex is an outlier: the kernel sums vanish against the outlier weight."""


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
    """:class:`KernelSums` over the links within ``truncation_std`` standard deviations (module docstring).

    Template vertices at the current pose (M, 3) metres, or K posed templates (K, M, 3) (several
    hypotheses at once), with descriptors (M, D); ``index`` of the observation. ``sigma_m``: the
    spatial kernel's sigma, one for all or (K,), each template's own; links within ``truncation_std``
    times it in space, each with its exact joint kernel; sums (M, ...) or (K, M, ...).
    ``normals_camera`` (as the vertices): their outward normals, for culling: a vertex facing away
    from the camera (``n . p >= 0``, :func:`shoepose.pose.observation.facing_camera`) gets no links.
    ``sigma_m = inf`` (a float): the descriptor kernel alone, vertices (M, 3), links within
    ``truncation_std * sigma_descriptor`` in descriptor space.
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


def weighted_kabsch(points_template_m: np.ndarray, targets_camera_m: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """``T_camera_template`` (..., 4, 4) minimising ``sum_i w_i |T v_i - u_i|^2`` over rigid transforms.

    Points (..., M, 3) and targets (..., M, 3) metres, weights (..., M) >= 0 with a positive sum;
    leading dimensions are independent problems (Umeyama's closed form without scale: SVD of the
    weighted cross-covariance, reflection removed).
    """
    w = weights / weights.sum(axis=-1, keepdims=True)
    centre_template = (w[..., None, :] @ points_template_m)[..., 0, :]
    centre_camera = (w[..., None, :] @ targets_camera_m)[..., 0, :]
    H = np.swapaxes(points_template_m - centre_template[..., None, :], -1, -2) @ (
        w[..., None] * (targets_camera_m - centre_camera[..., None, :])
    )
    U, _, Vt = np.linalg.svd(H)
    V, Ut = np.swapaxes(Vt, -1, -2), np.swapaxes(U, -1, -2)
    sign = np.sign(np.linalg.det(V @ Ut))
    D = np.zeros_like(H)
    D[..., 0, 0], D[..., 1, 1], D[..., 2, 2] = 1.0, 1.0, np.where(sign == 0.0, 1.0, sign)
    R = V @ D @ Ut
    T = np.zeros((*H.shape[:-2], 4, 4))
    T[..., :3, :3] = R
    T[..., :3, 3] = centre_camera - (R @ centre_template[..., None])[..., 0]
    T[..., 3, 3] = 1.0
    return T


def point_to_plane_step(
    points_camera_m: np.ndarray,
    normals_camera: np.ndarray,
    targets_camera_m: np.ndarray,
    weights: np.ndarray,
    point_weight: float,
    scale_lever_m: np.ndarray | None = None,
) -> np.ndarray:
    """The Gauss-Newton twist (6,) or (K, 6) for ``sum_i w_i ((n_i . r_i)^2 + point_weight |r_i|^2)`` at
    ``xi = 0``, ``r_i = exp(xi) p_i - u_i``; with ``scale_lever_m``, the twist and the change of log scale
    (7,) or (K, 7).

    The template's vertices at the current pose ``p_i`` and their normals there ``n_i``, the targets
    ``u_i`` (each (M, 3) or (K, M, 3), camera frame, metres) and the weights (M,) or (K, M): K independent
    problems. A plane residual's Jacobian is the row ``[p_i x n_i, n_i]`` and a point residual's the
    rows ``[-hat(p_i), I]``. The point-to-point term keeps the descriptors' pull along the surface,
    which the plane term alone ignores (it slides on a view of few planes). ``scale_lever_m`` (as the
    points): ``dp_i / d log s``, the vertex's offset from the scaling centre rotated into the camera
    frame, when the template's scale is a seventh unknown (module docstring): a seventh column of
    both Jacobians. Least squares, so a degenerate set gets the minimum-norm step.
    """
    weights = np.ascontiguousarray(weights, dtype=np.float64)
    if weights.ndim not in (1, 2) or np.shape(points_camera_m) != (*weights.shape, 3):
        raise ValueError(f"points_camera_m: expected shape {(*weights.shape, 3)} to match weights, "
                         f"got {np.shape(points_camera_m)}")  # fmt: skip
    K, M = (1, *weights.shape) if weights.ndim == 1 else weights.shape

    def stacked(array: np.ndarray) -> np.ndarray:
        return np.ascontiguousarray(np.reshape(array, (K, M, 3)), dtype=np.float64)

    steps = _point_to_plane_steps(
        stacked(points_camera_m), stacked(normals_camera), stacked(targets_camera_m), weights.reshape(K, M),
        float(point_weight), None if scale_lever_m is None else stacked(scale_lever_m),
    )  # fmt: skip
    return steps[0] if weights.ndim == 1 else steps


@numba.njit(cache=True)
def _point_to_plane_steps(p, n, targets, w, point_weight, lever):
    """The steps (K, U) of :func:`point_to_plane_step`'s K problems: posed vertices p, rotated normals n
    and targets (K, M, 3) metres, weights w (K, M), the point term's weight, and the scale levers
    (K, M, 3) or None; U = 6 unknowns, 7 with the levers (compiled: numpy's calls on the small
    stacks of one EM iteration cost far more than the arithmetic).

    Each vertex of positive weight adds ``w_i (J_plane^T J_plane + point_weight J_point^T J_point)``
    to ``A`` and ``w_i (J_plane^T (n_i . r_i) + point_weight J_point^T r_i)`` to ``b``. ``A`` is
    symmetric positive semi-definite: the step ``-A^+ b`` takes its pseudo-inverse from the
    eigendecomposition, eigenvalues below numpy.linalg.lstsq's cut-off (eps x U x the largest) dropped.
    """
    K, M = w.shape
    U = 6 if lever is None else 7
    A, b, steps = np.zeros((K, U, U)), np.zeros((K, U)), np.zeros((K, U))
    J_plane, J_point, r = np.zeros(U), np.zeros((3, U)), np.zeros(3)
    for k in range(K):
        for i in range(M):
            weight = w[k, i]
            if weight == 0.0:
                continue
            px, py, pz = p[k, i, 0], p[k, i, 1], p[k, i, 2]
            nx, ny, nz = n[k, i, 0], n[k, i, 1], n[k, i, 2]
            for c in range(3):
                r[c] = p[k, i, c] - targets[k, i, c]
            J_plane[0], J_plane[1], J_plane[2] = py * nz - pz * ny, pz * nx - px * nz, px * ny - py * nx
            J_plane[3], J_plane[4], J_plane[5] = nx, ny, nz
            # [-hat(p), I]: rows x, y, z
            J_point[0, 0], J_point[0, 1], J_point[0, 2], J_point[0, 3] = 0.0, pz, -py, 1.0
            J_point[1, 0], J_point[1, 1], J_point[1, 2], J_point[1, 4] = -pz, 0.0, px, 1.0
            J_point[2, 0], J_point[2, 1], J_point[2, 2], J_point[2, 5] = py, -px, 0.0, 1.0
            if lever is not None:
                J_plane[6] = nx * lever[k, i, 0] + ny * lever[k, i, 1] + nz * lever[k, i, 2]
                for c in range(3):
                    J_point[c, 6] = lever[k, i, c]
            r_plane = nx * r[0] + ny * r[1] + nz * r[2]
            for a in range(U):
                b[k, a] += weight * (J_plane[a] * r_plane + point_weight * (
                    J_point[0, a] * r[0] + J_point[1, a] * r[1] + J_point[2, a] * r[2]
                ))
                for c in range(a, U):
                    A[k, a, c] += weight * (J_plane[a] * J_plane[c] + point_weight * (
                        J_point[0, a] * J_point[0, c] + J_point[1, a] * J_point[1, c] + J_point[2, a] * J_point[2, c]
                    ))
        for a in range(U):
            for c in range(a):
                A[k, a, c] = A[k, c, a]
        eigenvalues, V = np.linalg.eigh(A[k])
        cut = np.finfo(np.float64).eps * U * eigenvalues[U - 1]
        for e in range(U):
            if eigenvalues[e] > cut:
                along = 0.0
                for a in range(U):
                    along += V[a, e] * b[k, a]
                for a in range(U):
                    steps[k, a] -= V[a, e] * along / eigenvalues[e]
    return steps


class _Problem(NamedTuple):
    """One registration: the template, the indexed observation, and the volumes (m^3, descriptor
    units^D) of the observation's bounding boxes in space and in descriptor space, where the
    outlier component is uniform (a side shorter than its kernel's sigma counts as that sigma)."""

    points_template_m: np.ndarray
    normals_template: np.ndarray
    descriptors_template: np.ndarray
    centre_template_m: np.ndarray
    index: ObservationIndex
    volume_m3: float
    volume_descriptor: float

    def at_scale(self, scale: float) -> "_Problem":
        """The problem with the template scaled by ``scale`` about its centre."""
        return self if scale == 1.0 else self._replace(
            points_template_m=scale_about(self.points_template_m, self.centre_template_m, scale)
        )


def _problem(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    centre_template_m: np.ndarray,
    cfg: RegistrationConfig,
) -> _Problem:
    """The :class:`_Problem` of a template (M, 3), (M, 3), (M, D) scaled about ``centre_template_m``
    (3,) and observation points (N, 3) metres with descriptors (N, D)."""
    index = index_observation(points_camera_m, descriptors_camera)
    return _Problem(
        points_template_m, normals_template, descriptors_template, np.asarray(centre_template_m, dtype=np.float64),
        index, float(np.prod(np.maximum(_box_sides(index.points_camera_m), cfg.sigma_min_m))),
        float(np.prod(np.maximum(_box_sides(index.descriptors_camera), cfg.sigma_descriptor))),
    )  # fmt: skip


def _box_sides(values: np.ndarray) -> np.ndarray:
    """The sides (D,) of the bounding box of values (N, D), taken over the rows of the transpose: numpy
    reduces an (N, 3) array along its first axis 15 times slower (259 against 15 us at 3,700 points)."""
    return np.ptp(np.ascontiguousarray(values.T), axis=1)


def _outlier_constant(problem: _Problem, sigma_m: float | np.ndarray, cfg: RegistrationConfig) -> float | np.ndarray:
    """CPD's uniform component in kernel-mass units, ``c = w / (1 - w) N kappa / V`` (module docstring),
    at the spatial kernel ``sigma_m`` (a float, inf: descriptors alone; or (K,), one c each)."""
    D = problem.descriptors_template.shape[1]
    ratio = 1.0  # geometry alone (sigma_descriptor = inf): no descriptor factor in the kernel or in c
    if not np.isinf(cfg.sigma_descriptor):
        ratio = (2.0 * np.pi) ** (D / 2) * cfg.sigma_descriptor**D / problem.volume_descriptor
    if not (np.isscalar(sigma_m) and np.isinf(sigma_m)):
        ratio = ratio * (2.0 * np.pi) ** 1.5 * np.asarray(sigma_m) ** 3 / problem.volume_m3
    w = cfg.outlier_weight
    return w / (1.0 - w) * len(problem.index.points_camera_m) * ratio


def _descriptor_e_step(problem: _Problem, cfg: RegistrationConfig) -> tuple[KernelSums, float]:
    """The kernel sums of the descriptor kernel alone (no pose yet) and c."""
    sums = kernel_sums_truncated(
        problem.points_template_m, problem.descriptors_template, problem.index,
        np.inf, cfg.sigma_descriptor, cfg.kernel_truncation_std,
    )  # fmt: skip
    return sums, _outlier_constant(problem, np.inf, cfg)


def _posed(problem: _Problem, T: np.ndarray, scale: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """For K poses (K, 4, 4) of the template at scales (K,): its vertices scaled about its centre, in the
    template frame (K, M, 3), the same posed in the camera frame (K, M, 3), and their normals rotated (K, M, 3)."""
    centre = problem.centre_template_m
    scaled = centre + scale[:, None, None] * (problem.points_template_m - centre)
    R_transposed = np.swapaxes(T[:, :3, :3], 1, 2)
    return scaled, scaled @ R_transposed + T[:, None, :3, 3], problem.normals_template @ R_transposed


def _e_step(
    problem: _Problem, posed_m: np.ndarray, normals_camera: np.ndarray, sigma_m: np.ndarray, cfg: RegistrationConfig
) -> tuple[KernelSums, np.ndarray]:
    """The kernel sums, each (K, M, ...), of K posed templates (K, M, 3) metres with rotated normals
    (K, M, 3), each at its own ``sigma_m`` (K,), in one truncated sum; and c (K,).

    With ``cfg.cull_back_faces``, vertices facing away from the camera get no links.
    """
    sums = kernel_sums_truncated(
        posed_m, problem.descriptors_template, problem.index, sigma_m, cfg.sigma_descriptor,
        cfg.kernel_truncation_std, normals_camera if cfg.cull_back_faces else None,
    )  # fmt: skip
    return sums, _outlier_constant(problem, sigma_m, cfg)


def _targets_and_weights(sums: KernelSums, outlier_constant: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's target ``m1 / m0`` (..., M, 3) (0 where m0 = 0) and its inlier weight ``m0 / (m0 + c)``
    (..., M), for sums (..., M, ...) and c, a float or (...,)."""
    m0 = sums.m0
    targets = np.divide(sums.m1, m0[..., None], out=np.zeros_like(sums.m1), where=m0[..., None] > 0)
    return targets, m0 / (m0 + np.asarray(outlier_constant)[..., None])


def _unlinked(weights: np.ndarray) -> np.ndarray:
    """Which of the (...) templates, with inlier weights (..., M), have no vertex linked: all outliers."""
    return weights.sum(axis=-1) <= 1e-9


def _variance_m2(posed_m: np.ndarray, sums: KernelSums, outlier_constant: np.ndarray) -> np.ndarray:
    """FilterReg's closed-form sigma^2 (K,) m^2 of the links ``sums`` (K, M, ...) with the K templates
    posed at (K, M, 3) metres, c (K,)."""
    m0, c = sums.m0, outlier_constant[:, None]
    # sum_j K_ij |p_i - u_j|^2 = m0_i |p_i|^2 - 2 p_i . m1_i + m2_i
    spread = (
        m0 * np.einsum("kmi,kmi->km", posed_m, posed_m) - 2.0 * np.einsum("kmi,kmi->km", posed_m, sums.m1) + sums.m2
    )
    inlier_mass = (m0 / (m0 + c)).sum(axis=1)
    return (np.maximum(spread, 0.0) / (m0 + c)).sum(axis=1) / (3.0 * inlier_mass)


class _Runs(NamedTuple):
    """P EM runs: poses (P, 4, 4), sigmas (P,) metres, template scales (P,), iterations run (P,) and
    which lost every link (P,) bool (those runs' other entries are where they stood)."""

    T: np.ndarray
    sigma_m: np.ndarray
    scale: np.ndarray
    iterations: np.ndarray
    lost: np.ndarray


def _em(
    problem: _Problem,
    T: np.ndarray,
    sigma_m: np.ndarray,
    iterations: int | np.ndarray,
    cfg: RegistrationConfig,
    scale: np.ndarray,
    estimate_scale: bool = True,
) -> _Runs:
    """EM runs from P poses ``T`` (P, 4, 4), each with its ``sigma_m`` (P,), iteration budget
    (``iterations``, one for all or (P,)) and template ``scale`` (P,), side by side: each iteration
    does one E-step for every run still going (:func:`_e_step`) and each run's own M-step.

    The scale is an unknown (kept within [``cfg.scale_min``, ``cfg.scale_max``]) when
    ``estimate_scale`` and the range is not empty, else fixed. A run stops when both its update's
    norm (the twist and the change of log scale) and its change of sigma (metres) are below
    ``cfg.tolerance``, when its budget is spent, or when it loses every link (:attr:`_Runs.lost`).
    Each run goes exactly as it would alone.
    """
    estimate_scale = estimate_scale and cfg.scale_min < cfg.scale_max
    T, sigma_m, scale = (np.array(values, dtype=np.float64) for values in (T, sigma_m, scale))
    budget = np.broadcast_to(iterations, (len(T),))
    done, lost = np.zeros(len(T), dtype=int), np.zeros(len(T), dtype=bool)
    going = np.flatnonzero(budget > 0)
    scaled, posed, normals = _posed(problem, T[going], scale[going])  # the runs still going, as they stand
    while len(going):
        sums, c = _e_step(problem, posed, normals, sigma_m[going], cfg)
        targets, weights = _targets_and_weights(sums, c)
        unlinked = _unlinked(weights)
        lost[going[unlinked]] = True
        if unlinked.any():
            keep = ~unlinked
            going, scaled, posed, normals = going[keep], scaled[keep], posed[keep], normals[keep]
            targets, weights, c = targets[keep], weights[keep], c[keep]
            sums = KernelSums(*(m[keep] for m in sums))
            if not len(going):
                break
        T_old, scale_old = T[going], scale[going]
        scale_new = scale_old
        if cfg.point_to_plane:
            lever = None
            if estimate_scale:
                lever = (scaled - problem.centre_template_m) @ np.swapaxes(T_old[:, :3, :3], 1, 2)
            step = point_to_plane_step(posed, normals, targets, weights, cfg.point_to_point_weight, lever)
            T_new = twist_to_transform(step[:, :6]) @ T_old
            if estimate_scale:
                scale_new = np.clip(scale_old * np.exp(step[:, 6]), cfg.scale_min, cfg.scale_max)
            twist_norm = np.linalg.norm(step[:, :6], axis=1)
        else:
            T_new = weighted_kabsch(scaled, targets, weights)
            twist_norm = np.array([
                np.linalg.norm(transform_to_twist(new @ invert_transform(old))) for new, old in zip(T_new, T_old)
            ])  # fmt: skip
        change = np.hypot(twist_norm, np.log(scale_new / scale_old))
        scaled, posed, normals = _posed(problem, T_new, scale_new)
        sigma_new = np.maximum(np.sqrt(_variance_m2(posed, sums, c)), cfg.sigma_min_m)
        converged = (change < cfg.tolerance) & (np.abs(sigma_new - sigma_m[going]) < cfg.tolerance)
        T[going], sigma_m[going], scale[going] = T_new, sigma_new, scale_new
        done[going] += 1
        still = ~converged & (done[going] < budget[going])
        going, scaled, posed, normals = going[still], scaled[still], posed[still], normals[still]
    return _Runs(T, sigma_m, scale, done, lost)


def _descriptor_fitness(
    problem: _Problem, poses: list[np.ndarray], scales: list[float], cfg: RegistrationConfig
) -> np.ndarray:
    """The hypotheses' scores (P,) at ``poses`` (P of (4, 4)) and template ``scales`` (P): over
    template vertices within ``cfg.inlier_distance_m`` of their nearest observation point, the sum
    of the descriptor kernels of those nearest pairs (one KD-tree query for all poses)."""
    points = np.concatenate([transform_points(T, problem.at_scale(s).points_template_m) for T, s in zip(poses, scales)])
    distances, nearest = problem.index.tree_points.query(points, distance_upper_bound=cfg.inlier_distance_m)
    near = np.isfinite(distances)
    descriptors_template = np.tile(problem.descriptors_template, (len(poses), 1))
    difference = descriptors_template[near] - problem.index.descriptors_camera[nearest[near]]
    kernel = np.zeros(len(points))
    kernel[near] = np.exp(-0.5 * np.einsum("ij,ij->i", difference, difference) / cfg.sigma_descriptor**2)
    return kernel.reshape(len(poses), -1).sum(axis=1)


def _hypothesis_scores(
    problem: _Problem, poses: list[np.ndarray], scales: list[float], cfg: RegistrationConfig
) -> np.ndarray:
    """The scores (P,) of poses (P of (4, 4)) at template ``scales`` (P) by ``cfg.hypothesis_score``
    (module docstring)."""
    if cfg.hypothesis_score == "descriptor":
        return _descriptor_fitness(problem, poses, scales, cfg)
    tree = problem.index.tree_points
    return np.array([
        fitness(problem.at_scale(s).points_template_m, T, tree, cfg.inlier_distance_m) for T, s in zip(poses, scales)
    ])


def _principal_frame(points_template_m: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The centroid (3,) of template vertices (M, 3) metres and their principal axes (3, 3) as rows,
    largest spread first, made right-handed."""
    centre = points_template_m.mean(axis=0)
    _, _, axes = np.linalg.svd(points_template_m - centre, full_matrices=False)
    axes[2] *= np.sign(np.linalg.det(axes))
    return centre, axes


def principal_turns(points_template_m: np.ndarray, turns: str) -> list[np.ndarray]:
    """The rigid transforms (4, 4) of the template frame that turn the template vertices (M, 3) metres
    about their centroid by the rotations of ``turns``, the identity first.

    ``"none"``: the identity alone. ``"half_turns"``: also 180 deg about each principal axis (largest
    spread first). ``"rotation_group"``: the 24 rotations that map the principal axes onto
    themselves or their opposites (the rotation group of a cube aligned with them): every way of
    laying a shoe's length, width and height along one another's lines. ``"length_axis"``: the 8 of
    those that keep the first axis (a shoe's length) on its line: rolled about it by quarter turns,
    each also end for end (the half-turns about the other two axes and the two diagonals between them).
    """
    if turns not in HYPOTHESIS_TURNS:
        raise ValueError(f"turns: expected one of {', '.join(HYPOTHESIS_TURNS)}, got {turns!r}")
    centre, axes = _principal_frame(points_template_m)
    if turns == "none":
        rotations_principal = np.eye(3)[None]
    elif turns == "half_turns":
        rotations_principal = np.stack([np.eye(3), *(2.0 * np.outer(e, e) - np.eye(3) for e in np.eye(3))])
    else:
        group = Rotation.create_group("O").as_matrix()
        rotations_principal = group[np.argsort([np.linalg.norm(R - np.eye(3)) for R in group], kind="stable")]
        if turns == "length_axis":
            rotations_principal = rotations_principal[np.isclose(np.abs(rotations_principal[:, 0, 0]), 1.0)]
    rotations = axes.T @ rotations_principal @ axes  # each (3, 3): from the principal frame to the template's
    return [make_transform(R, centre - R @ centre) for R in rotations]


def _minimal_set_poses(problem: _Problem, count: int, rng: np.random.Generator) -> list[np.ndarray]:
    """Up to ``count`` poses ``T_camera_template`` solved from three descriptor matches each (module docstring)."""
    v, u = problem.points_template_m, problem.index.points_camera_m
    distances, nearest = problem.index.tree_descriptors.query(problem.descriptors_template)
    best = np.argsort(distances)[: max(3, int(_MATCH_FRACTION * len(v)))]
    draws = _DRAWS_PER_HYPOTHESIS * count
    sets = best[rng.random((draws, len(best))).argsort(axis=1)[:, :3]]  # (draws, 3), distinct per row
    a, b = v[sets], u[nearest[sets]]  # (draws, 3, 3)
    edges_a = np.linalg.norm(a - np.roll(a, 1, axis=1), axis=2)
    edges_b = np.linalg.norm(b - np.roll(b, 1, axis=1), axis=2)
    extent = np.linalg.norm(np.ptp(v, axis=0))
    valid = (edges_a.min(axis=1) >= _MIN_EDGE_FRACTION * extent) & (
        np.abs(edges_a - edges_b) <= _EDGE_TOLERANCE * edges_a
    ).all(axis=1)
    chosen = np.flatnonzero(valid)[:count]
    return list(weighted_kabsch(a[chosen], b[chosen], np.ones((len(chosen), 3))))


def multilink(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    T_init: np.ndarray | None,
    cfg: RegistrationConfig,
    rng: np.random.Generator,
    centre_template_m: np.ndarray | None = None,
    scale_init: np.ndarray | None = None,
) -> list[tuple[np.ndarray, int, float] | None]:
    """Poses ``T_camera_template`` (4, 4) by multi-link EM, each with the EM iterations on its path and
    the template's scale about ``centre_template_m`` (3,; None: the vertices' centroid).

    Template vertices (M, 3) metres, outward unit normals (M, 3), descriptors (M, D); observation
    points (N, 3) metres, descriptors (N, D). With ``T_init`` (P, 4, 4): local EM from each start at
    its ``scale_init`` (P,; None: 1), side by side, one entry per start, None for a start that lost
    every link. Without: global registration from descriptor-only links and ``cfg.hypotheses``
    minimal-set hypotheses (module docstring), drawn with ``rng``, each from scale 1; the
    ``cfg.hypotheses_kept`` best-ranked hypotheses, each run to convergence, best first (none is
    None). The scale stays fixed unless ``cfg.scale_min < cfg.scale_max``. ``cfg.sigma_descriptor =
    inf``: geometry alone (the descriptors are ignored; local only). Raises
    :class:`NoCorrespondences` when a global registration keeps no pose.
    """
    centre = points_template_m.mean(axis=0) if centre_template_m is None else centre_template_m
    template = (points_template_m, normals_template, descriptors_template)
    problem = _problem(*template, points_camera_m, descriptors_camera, centre, cfg)
    if T_init is not None:
        T_start = np.asarray(T_init, dtype=np.float64)
        if T_start.ndim != 3 or T_start.shape[1:] != (4, 4):
            raise ValueError(f"T_init: expected shape (P, 4, 4), got {T_start.shape}")
        starts = len(T_start)
        scales = np.ones(starts) if scale_init is None else np.asarray(scale_init, dtype=np.float64)
        runs = _em(problem, T_start, np.full(starts, cfg.sigma_init_m), cfg.multilink_iterations, cfg, scales)
        return [
            None if runs.lost[k] else (runs.T[k], int(runs.iterations[k]), float(runs.scale[k])) for k in range(starts)
        ]
    if np.isinf(cfg.sigma_descriptor):
        raise ValueError("sigma_descriptor: global registration needs a finite descriptor kernel, got inf")
    sums, outlier_constant = _descriptor_e_step(problem, cfg)
    targets, weights = _targets_and_weights(sums, outlier_constant)
    if _unlinked(weights):
        message = f"all {len(weights)} template vertices are outliers (max kernel sum {sums.m0.max():.3g})"
        raise NoCorrespondences(message)
    candidates = [weighted_kabsch(points_template_m, targets, weights)]
    candidates += _minimal_set_poses(problem, cfg.hypotheses, rng) if cfg.hypotheses > 0 else []
    search = problem
    if cfg.hypothesis_voxel_size_m > 0:
        coarse = voxel_average(points_camera_m, descriptors_camera, cfg.hypothesis_voxel_size_m)
        search = _problem(*template, *coarse, centre, cfg)
    turns = principal_turns(points_template_m, cfg.hypothesis_turns)
    candidates = np.stack([T @ turn for T in candidates for turn in turns])
    short = min(cfg.hypothesis_iterations, cfg.multilink_iterations)
    count = len(candidates)
    runs = _em(search, candidates, np.full(count, cfg.sigma_init_m), short, cfg, np.ones(count), estimate_scale=False)
    reached = np.flatnonzero(~runs.lost)  # a far-off hypothesis: no vertex links within the kernel
    if not len(reached):
        raise NoCorrespondences(f"none of the {count} initial poses has a template vertex with links")
    scores = _hypothesis_scores(problem, list(runs.T[reached]), list(runs.scale[reached]), cfg)
    best = reached[np.argsort(-scores, kind="stable")[: cfg.hypotheses_kept]]
    done = runs.iterations[best]
    # on the coarse observation, or not converged within the short run: on to convergence on the observation
    goes_on = (search is not problem) | ~((0 < done) & (done < short))
    final = _em(
        problem, runs.T[best], runs.sigma_m[best], np.where(goes_on, cfg.multilink_iterations - done, 0), cfg,
        runs.scale[best],
    )  # fmt: skip
    kept = [  # a lost one drifted out of reach of every observation point
        (final.T[k], int(done[k] + final.iterations[k]), float(final.scale[k]))
        for k in range(len(best))
        if not final.lost[k]
    ]
    if not kept:
        raise NoCorrespondences(f"each of the {len(best)} kept poses lost every link")
    return kept
