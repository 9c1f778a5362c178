"""A structured-light depth sensor model applied to exact rendered depth.

Conventions: depth images are (H, W) z-depth in metres with 0 marking a pixel without a reading;
normals are (H, W, 3) unit vectors in the camera frame (OpenCV: x right, y down, z forward).

The model follows Nguyen, Izadi and Lovell, "Modeling Kinect Sensor Noise for Improved 3D
Reconstruction and Tracking", 3DIMPVT 2012: axial noise is Gaussian with a standard deviation that
grows quadratically with depth, sigma(z) = noise_base_m + noise_quadratic_m * (z - 0.4 m)^2 (their
fit is 0.0012 + 0.0019 (z - 0.4)^2 for surfaces seen head-on). Readings are lost where the surface
is seen at a grazing angle, and at random next to depth discontinuities (the projector's pattern
is shadowed or smeared there); the disparity's finite resolution is approximated by rounding the
depth to a fixed step.
"""

from __future__ import annotations

import numpy as np
from scipy import ndimage

from shoepose.config import DepthSensorConfig
from shoepose.geometry.camera import PinholeCamera, camera_rays

REFERENCE_DEPTH_M = 0.4  # depth at which the Nguyen et al. axial noise is smallest


def axial_noise_std_m(depth_m: np.ndarray, cfg: DepthSensorConfig) -> np.ndarray:
    """Standard deviation (same shape as ``depth_m``) of the axial noise at z-depth ``depth_m``, metres."""
    return cfg.noise_base_m + cfg.noise_quadratic_m * (depth_m - REFERENCE_DEPTH_M) ** 2


def depth_edges(depth_m: np.ndarray, jump_m: float) -> np.ndarray:
    """(H, W) bool: pixels whose 3x3 neighbourhood holds a depth differing by more than ``jump_m``.

    Both sides of a discontinuity are marked; a pixel without a reading (0) counts as depth 0, so
    the rim of a surface seen against empty background is an edge too.
    """
    largest = ndimage.maximum_filter(depth_m, size=3, mode="nearest")
    smallest = ndimage.minimum_filter(depth_m, size=3, mode="nearest")
    return (largest - depth_m > jump_m) | (depth_m - smallest > jump_m)


def apply_depth_sensor(
    depth_m: np.ndarray,
    normals_camera: np.ndarray,
    camera: PinholeCamera,
    cfg: DepthSensorConfig,
    rng: np.random.Generator,
) -> np.ndarray:
    """The (H, W) float32 depth in metres the sensor would report for the exact ``depth_m`` (H, W).

    ``normals_camera`` (H, W, 3) are the unit surface normals in the camera frame. With
    ``cfg.enabled`` False the exact depth comes back unchanged (as float32). Otherwise, in order:
    readings are dropped where the angle between the viewing ray and the normal exceeds
    ``cfg.grazing_angle_deg``, dropped with probability ``cfg.edge_dropout_prob`` next to depth
    jumps larger than ``cfg.edge_jump_m``, perturbed by Gaussian axial noise of standard deviation
    :func:`axial_noise_std_m`, and rounded to multiples of ``cfg.quantisation_m`` (when > 0).
    0 marks a pixel without a reading. The random draws depend only on ``rng`` and the image size.
    """
    depth = np.asarray(depth_m, dtype=np.float64)
    shape = (camera.height, camera.width)
    if depth.shape != shape:
        raise ValueError(f"depth_m: expected shape {shape} to match the camera, got {depth.shape}")
    normals_camera = np.asarray(normals_camera)
    if normals_camera.shape != shape + (3,):
        raise ValueError(f"normals_camera: expected shape {shape + (3,)}, got {normals_camera.shape}")
    if not cfg.enabled:
        return depth.astype(np.float32)

    valid = depth > 0
    rays = camera_rays(camera)
    cos_incidence = np.abs(np.sum(rays * normals_camera, axis=-1)) / np.linalg.norm(rays, axis=-1)
    valid &= cos_incidence >= np.cos(np.radians(cfg.grazing_angle_deg))
    valid &= ~(depth_edges(depth, cfg.edge_jump_m) & (rng.random(shape) < cfg.edge_dropout_prob))

    noisy = depth + axial_noise_std_m(depth, cfg) * rng.standard_normal(shape)
    if cfg.quantisation_m > 0:
        noisy = np.round(noisy / cfg.quantisation_m) * cfg.quantisation_m
    return np.where(valid & (noisy > 0), noisy, 0.0).astype(np.float32)
