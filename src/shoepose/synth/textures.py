"""Procedural table-top textures, evaluated at world (x, y) points of the table plane.

Every texture is a vectorised function of the same form::

    texture(xy_m, color_a, color_b, scale_m, seed) -> rgb

with ``xy_m`` (N, 2) world coordinates in metres, ``color_a`` / ``color_b`` (3,) sRGB colours in
[0, 1], ``scale_m`` the texture's characteristic length in metres (plank width, tile size, blob
size) and ``seed`` an int that fixes the pattern. It returns (N, 3) float64 sRGB in [0, 1]; the
same arguments always give the same colours. :data:`TEXTURES` maps each kind's name to its function.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

# Odd 64-bit multipliers that spread lattice coordinates over the hash input.
_STEP_X = np.uint64(0x9E3779B97F4A7C15)
_STEP_Y = np.uint64(0xC2B2AE3D27D4EB4F)


def _check_xy(xy_m: np.ndarray) -> np.ndarray:
    xy = np.asarray(xy_m, dtype=np.float64)
    if xy.ndim != 2 or xy.shape[1] != 2:
        raise ValueError(f"xy_m: expected shape (N, 2), got {xy.shape}")
    return xy


def _mix64(h: np.ndarray) -> np.ndarray:
    """The splitmix64 finaliser of uint64 ``h`` (every input bit affects every output bit), as [0, 1)."""
    # Arrays of uint64 wrap silently on overflow, which is what the hash wants.
    h = h ^ (h >> np.uint64(30))
    h *= np.uint64(0xBF58476D1CE4E5B9)
    h ^= h >> np.uint64(27)
    h *= np.uint64(0x94D049BB133111EB)
    h ^= h >> np.uint64(31)
    return (h >> np.uint64(11)).astype(np.float64) * (1.0 / (1 << 53))


def _lattice_keys(cell: np.ndarray) -> np.ndarray:
    """uint64 keys (N,) of integer-valued float lattice coordinates ``cell`` (N,)."""
    return cell.astype(np.int64).view(np.uint64)


def lattice_hash(ix: np.ndarray, iy: np.ndarray, seed: int) -> np.ndarray:
    """Pseudo-random values in [0, 1) of integer lattice points ``ix``, ``iy`` (same shape)."""
    keys = _lattice_keys(np.asarray(ix)) * _STEP_X ^ _lattice_keys(np.asarray(iy)) * _STEP_Y
    return _mix64(keys ^ np.uint64(seed % (1 << 64)))


def value_noise(xy: np.ndarray, seed: int) -> np.ndarray:
    """Smooth value noise in [0, 1] of (N, 2) points in lattice units (one cell per unit)."""
    cell = np.floor(xy)
    fx, fy = (xy - cell).T
    sx, sy = fx * fx * (3 - 2 * fx), fy * fy * (3 - 2 * fy)
    # lattice_hash of the four corners, sharing the products: (i + 1) * step wraps like i * step + step.
    seed_key = np.uint64(seed % (1 << 64))
    key_x = _lattice_keys(cell[:, 0]) * _STEP_X
    key_x0, key_x1 = key_x ^ seed_key, (key_x + _STEP_X) ^ seed_key
    key_y0 = _lattice_keys(cell[:, 1]) * _STEP_Y
    key_y1 = key_y0 + _STEP_Y
    n00, n10 = _mix64(key_x0 ^ key_y0), _mix64(key_x1 ^ key_y0)
    n01, n11 = _mix64(key_x0 ^ key_y1), _mix64(key_x1 ^ key_y1)
    return (n00 * (1 - sx) + n10 * sx) * (1 - sy) + (n01 * (1 - sx) + n11 * sx) * sy


def fractal_noise(xy: np.ndarray, seed: int, octaves: int = 4) -> np.ndarray:
    """Sum of ``octaves`` value-noise octaves (each twice the frequency, half the amplitude), in [0, 1]."""
    total = np.zeros(len(xy))
    amplitude, norm = 1.0, 0.0
    for octave in range(octaves):
        total += amplitude * value_noise(xy * 2.0**octave, seed + 7919 * octave)
        norm += amplitude
        amplitude *= 0.5
    return total / norm


def _mix(color_a: np.ndarray, color_b: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """(N, 3) colours blended from ``color_a`` (weight 0) to ``color_b`` (weight 1); weight (N,)."""
    a, b = np.asarray(color_a, dtype=np.float64), np.asarray(color_b, dtype=np.float64)
    return np.clip(a + np.clip(weight, 0.0, 1.0)[:, None] * (b - a), 0.0, 1.0)


def plain(xy_m: np.ndarray, color_a, color_b, scale_m: float, seed: int) -> np.ndarray:
    """A uniform ``color_a`` with a faint large-scale shading towards ``color_b`` (a worn surface)."""
    xy = _check_xy(xy_m)
    return _mix(color_a, color_b, 0.15 * fractal_noise(xy / scale_m, seed, octaves=2))


def mottled(xy_m: np.ndarray, color_a, color_b, scale_m: float, seed: int) -> np.ndarray:
    """Blotches of ``color_a`` and ``color_b`` about ``scale_m`` across (fractal value noise)."""
    xy = _check_xy(xy_m)
    noise = fractal_noise(xy / scale_m, seed, octaves=5)
    return _mix(color_a, color_b, (noise - 0.5) * 2.5 + 0.5)


def tiles(xy_m: np.ndarray, color_a, color_b, scale_m: float, seed: int) -> np.ndarray:
    """Square tiles of side ``scale_m`` in a ``color_a`` / ``color_b`` checkerboard, with grout lines.

    Each tile's brightness varies slightly; the grout is a dark grey 4 % of a tile wide.
    """
    xy = _check_xy(xy_m) / scale_m
    cell = np.floor(xy)
    parity = (cell[:, 0] + cell[:, 1]) % 2
    rgb = _mix(color_a, color_b, parity)
    rgb *= 0.9 + 0.1 * lattice_hash(cell[:, 0], cell[:, 1], seed)[:, None]
    distance_to_grout = np.min(np.abs(xy - np.round(xy)), axis=1)
    rgb[distance_to_grout < 0.02] = 0.35
    return np.clip(rgb, 0.0, 1.0)


def wood(xy_m: np.ndarray, color_a, color_b, scale_m: float, seed: int) -> np.ndarray:
    """Planks of width ``scale_m`` along x with growth rings: ``color_a`` wood, ``color_b`` ring lines.

    Each plank is cut from its own log (random ring centre and length offset); rings are distorted
    by value noise and the planks are separated by thin dark joints.
    """
    xy = _check_xy(xy_m)
    plank = np.floor(xy[:, 1] / scale_m)
    zeros = np.zeros_like(plank)
    log_centre_m = (lattice_hash(plank, zeros, seed) - 0.5) * 4 * scale_m
    along_m = xy[:, 0] + 10 * scale_m * lattice_hash(plank, zeros + 1, seed)
    across_m = xy[:, 1] - (plank + 0.5) * scale_m
    wobble = fractal_noise(np.stack([along_m / (4 * scale_m), across_m / scale_m], axis=1), seed + 1, octaves=2)
    radius_m = np.hypot(across_m - log_centre_m, 0.3 * scale_m) + 0.4 * scale_m * wobble
    ring_phase = (radius_m / (0.15 * scale_m)) % 1.0
    ring = np.clip(1.0 - np.abs(ring_phase - 0.5) * 4.0, 0.0, 1.0) ** 2
    fibres = value_noise(np.stack([along_m / (2 * scale_m), across_m / (0.02 * scale_m)], axis=1), seed + 2)
    rgb = _mix(color_a, color_b, 0.7 * ring + 0.3 * fibres)
    joint = np.abs(xy[:, 1] / scale_m - np.round(xy[:, 1] / scale_m)) < 0.01
    rgb[joint] *= 0.5
    return rgb


Texture = Callable[[np.ndarray, np.ndarray, np.ndarray, float, int], np.ndarray]

TEXTURES: dict[str, Texture] = {"wood": wood, "tiles": tiles, "mottled": mottled, "plain": plain}
