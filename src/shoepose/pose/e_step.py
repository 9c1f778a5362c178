"""The E-step of multi-link EM: each template vertex's target and inlier weight, against uniform outliers.

The kernel sums of :mod:`shoepose.pose.kernel_sums` against the uniform outlier component of CPD
(Myronenko and Song, 2010) and FilterReg (Gao and Tedrake, CVPR 2019); :class:`Problem` holds the
template and the indexed observation they need.

Conventions: template vertices ``v_i`` (M, 3) in the template frame with outward unit normals
(M, 3) and descriptors (M, D); observation points (N, 3) in the camera frame with descriptors
(N, D); metres, descriptor units. K posed templates: (K, M, 3) in the camera frame, sums
(K, M, ...), one outlier constant ``c`` each (K,).
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from shoepose.config import RegistrationConfig
from shoepose.geometry.transforms import scale_about
from shoepose.pose.kernel_sums import KernelSums, ObservationIndex, index_observation, kernel_sums_truncated


class Problem(NamedTuple):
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

    def at_scale(self, scale: float) -> Problem:
        """The problem with the template scaled by ``scale`` about its centre."""
        return (
            self
            if scale == 1.0
            else self._replace(points_template_m=scale_about(self.points_template_m, self.centre_template_m, scale))
        )


def make_problem(
    points_template_m: np.ndarray,
    normals_template: np.ndarray,
    descriptors_template: np.ndarray,
    points_camera_m: np.ndarray,
    descriptors_camera: np.ndarray,
    centre_template_m: np.ndarray,
    cfg: RegistrationConfig,
) -> Problem:
    """The :class:`Problem` of a template (M, 3), (M, 3), (M, D) scaled about ``centre_template_m``
    (3,) and observation points (N, 3) metres with descriptors (N, D)."""
    index = index_observation(points_camera_m, descriptors_camera)
    return Problem(
        points_template_m, normals_template, descriptors_template, np.asarray(centre_template_m, dtype=np.float64),
        index, float(np.prod(np.maximum(_box_sides(index.points_camera_m), cfg.multilink.sigma_min_m))),
        float(np.prod(np.maximum(_box_sides(index.descriptors_camera), cfg.multilink.sigma_descriptor))),
    )  # fmt: skip


def _box_sides(values: np.ndarray) -> np.ndarray:
    """The sides (D,) of the bounding box of values (N, D), taken over the rows of the transpose: numpy
    reduces an (N, 3) array along its first axis 15 times slower (259 against 15 us at 3,700 points)."""
    return np.ptp(np.ascontiguousarray(values.T), axis=1)


def outlier_constant(problem: Problem, sigma_m: float | np.ndarray, cfg: RegistrationConfig) -> float | np.ndarray:
    """CPD's uniform component in kernel-mass units at the spatial kernel ``sigma_m`` (a float, inf:
    descriptors alone; or (K,), one c each).

    A uniform density over the observation's bounding boxes in space (``V_x``) and descriptor space
    (``V_f``) with mixture weight ``w = cfg.multilink.outlier_weight`` adds ``c = w / (1 - w) N kappa / V`` to
    every normaliser: ``kappa``, the kernel's integral, is ``(2 pi)^(D / 2) sigma_f^D``, times
    ``(2 pi)^(3 / 2) sigma^3`` with the spatial part; ``V = V_f``, times ``V_x`` with it. With
    ``sigma_descriptor = inf`` (geometry alone: FilterReg's point-set registration) the descriptor
    factor leaves both the kernel and ``c``.
    """
    D = problem.descriptors_template.shape[1]
    ratio = 1.0  # geometry alone (sigma_descriptor = inf): no descriptor factor in the kernel or in c
    if not np.isinf(cfg.multilink.sigma_descriptor):
        ratio = (2.0 * np.pi) ** (D / 2) * cfg.multilink.sigma_descriptor**D / problem.volume_descriptor
    if not (np.isscalar(sigma_m) and np.isinf(sigma_m)):
        ratio = ratio * (2.0 * np.pi) ** 1.5 * np.asarray(sigma_m) ** 3 / problem.volume_m3
    w = cfg.multilink.outlier_weight
    return w / (1.0 - w) * len(problem.index.points_camera_m) * ratio


def descriptor_e_step(problem: Problem, cfg: RegistrationConfig) -> tuple[KernelSums, float]:
    """The kernel sums of the descriptor kernel alone (no pose yet) and c."""
    sums = kernel_sums_truncated(
        problem.points_template_m, problem.descriptors_template, problem.index,
        np.inf, cfg.multilink.sigma_descriptor, cfg.multilink.kernel_truncation_std,
    )  # fmt: skip
    return sums, outlier_constant(problem, np.inf, cfg)


def posed_e_step(
    problem: Problem, posed_m: np.ndarray, normals_camera: np.ndarray, sigma_m: np.ndarray, cfg: RegistrationConfig
) -> tuple[KernelSums, np.ndarray]:
    """The kernel sums, each (K, M, ...), of K posed templates (K, M, 3) metres with rotated normals
    (K, M, 3), each at its own ``sigma_m`` (K,), in one truncated sum; and c (K,).

    With ``cfg.cull_back_faces``, only the vertices facing the camera (``n_i . p_i < 0``) have links:
    a single view sees no others.
    """
    sums = kernel_sums_truncated(
        posed_m, problem.descriptors_template, problem.index, sigma_m, cfg.multilink.sigma_descriptor,
        cfg.multilink.kernel_truncation_std, normals_camera if cfg.cull_back_faces else None,
    )  # fmt: skip
    return sums, outlier_constant(problem, sigma_m, cfg)


def targets_and_weights(sums: KernelSums, c: float | np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Each vertex's target ``m1 / m0`` (..., M, 3) (0 where m0 = 0) and its inlier weight ``m0 / (m0 + c)``
    (..., M), for sums (..., M, ...) and c, a float or (...,): the posterior of link ij is
    ``K_ij / (m0_i + c)``."""
    m0 = sums.m0
    targets = np.divide(sums.m1, m0[..., None], out=np.zeros_like(sums.m1), where=m0[..., None] > 0)
    return targets, m0 / (m0 + np.asarray(c)[..., None])


def unlinked(weights: np.ndarray) -> np.ndarray:
    """Which of the (...) templates, with inlier weights (..., M), have no vertex linked: all outliers."""
    return weights.sum(axis=-1) <= 1e-9
