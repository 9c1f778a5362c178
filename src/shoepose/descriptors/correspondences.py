"""Pixel correspondences between two views for training Dense Object Nets, from depth and poses alone.

Conventions, stated once:

- Pixels are ``uv`` (N, 2) int64, ``u`` the column and ``v`` the row, pixel centres at integers
  (:mod:`shoepose.geometry.camera`). A flat pixel index is ``v * W + u`` for an image W pixels wide;
  the loss (:mod:`shoepose.descriptors.loss`) takes flat indices.
- Depth is (H, W) z-depth in metres, 0 or NaN = no reading; masks are (H, W) bool.
- ``T_world_camera`` is the (4, 4) camera-to-world transform (OpenCV camera frame, metres).
- A match is a pixel of A and the pixel of B that shows the same surface point: A's pixel is
  back-projected with A's depth, mapped through the two poses and projected into B, rounded to the
  nearest pixel. DON's ``batch_find_pixel_correspondences`` rejects it where it falls outside B,
  where B has no depth there, or where B's surface there is nearer than the point by more than an
  occlusion margin (B sees something else in front of it); so do we. We also reject it where B's
  surface there is farther than the point by more than the margin: at a silhouette the rounded
  pixel can fall on the table or a far part of the shoe behind it, which DON accepts. Measured
  against the renderer's object coordinates on all view pairs of three ci scenes (160x120, margin
  5 mm): with DON's test alone 14% of the matches are more than 7 mm off (up to 11 cm) or not on
  the object at all; with both, 1 in 25,000.
- A non-match is a pixel of A (a match's) and a pixel of B that shows another surface point. DON
  samples them uniformly in B, on B's object mask ("masked") and off it ("background"). A sample
  within :data:`NON_MATCH_EXCLUSION_RADIUS_PX` of the true match is dropped (DON's
  ``create_non_correspondences`` means to move those less than 1 px from it in u and v, the match
  pixel itself; at 2 px we also spare its 12 nearest neighbours, which show nearly the same point
  and which the bilinearly upsampled stride-8 network can hardly tell apart). A sample lands there
  with probability 13 / (pixels of its region), so almost none are dropped.
- Every sampling function draws from the ``numpy.random.Generator`` it is given, nothing else, so
  a sample is a pure function of the generator's state.
"""

from __future__ import annotations

import numpy as np

from shoepose.geometry.camera import PinholeCamera, backproject, project_to_pixels
from shoepose.geometry.transforms import invert_transform, transform_points

# non-match samples this close (pixels, Euclidean) to the true match in B are dropped
NON_MATCH_EXCLUSION_RADIUS_PX = 2.0


def _check_image(name: str, array: np.ndarray, camera: PinholeCamera) -> np.ndarray:
    array = np.asarray(array)
    if array.shape != (camera.height, camera.width):
        expected = (camera.height, camera.width)
        raise ValueError(f"{name}: expected shape {expected} to match the camera, got {array.shape}")
    return array


def _check_uv(name: str, uv: np.ndarray) -> np.ndarray:
    uv = np.asarray(uv)
    if uv.ndim != 2 or uv.shape[1] != 2 or not np.issubdtype(uv.dtype, np.integer):
        raise ValueError(f"{name}: expected an (N, 2) integer pixel array, got {uv.dtype} {uv.shape}")
    return uv.astype(np.int64, copy=False)


def flat_index(uv: np.ndarray, width: int) -> np.ndarray:
    """(N,) int64 flat indices ``v * width + u`` of (N, 2) integer pixels ``uv``."""
    uv = _check_uv("uv", uv)
    return uv[:, 1] * width + uv[:, 0]


def sample_pixels(mask: np.ndarray, num_samples: int, rng: np.random.Generator) -> np.ndarray:
    """(n, 2) int64 pixels drawn uniformly without replacement from the (H, W) bool ``mask``.

    n = min(num_samples, pixels in the mask): every mask pixel once when the mask is smaller.
    """
    mask = np.asarray(mask, dtype=bool)
    if mask.ndim != 2:
        raise ValueError(f"mask: expected an (H, W) array, got shape {mask.shape}")
    v, u = np.nonzero(mask)
    pick = rng.choice(len(u), size=min(num_samples, len(u)), replace=False)
    return np.stack([u[pick], v[pick]], axis=1).astype(np.int64)


def find_matches(
    camera_a: PinholeCamera,
    depth_a_m: np.ndarray,
    T_world_camera_a: np.ndarray,
    mask_a: np.ndarray,
    camera_b: PinholeCamera,
    depth_b_m: np.ndarray,
    T_world_camera_b: np.ndarray,
    num_samples: int,
    occlusion_margin_m: float,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray]:
    """Matches of up to ``num_samples`` pixels of A's mask in image B.

    The pixels are drawn uniformly without replacement (:func:`sample_pixels`) from ``mask_a``
    (H_a, W_a) bool where ``depth_a_m`` (H_a, W_a) has a reading; each is kept when its point,
    projected into B and rounded, lies inside B, where ``depth_b_m`` (H_b, W_b) has a reading that
    differs from the point's depth in B by at most ``occlusion_margin_m`` (metres): not hidden
    behind a nearer surface, nor fallen off a silhouette onto a farther one.
    Returns ``uv_a``, ``uv_b``: (N, 2) int64, N <= num_samples, row i of each showing one point.
    """
    depth_a = _check_image("depth_a_m", depth_a_m, camera_a).astype(np.float64)
    depth_b = _check_image("depth_b_m", depth_b_m, camera_b).astype(np.float64)
    mask_a = _check_image("mask_a", mask_a, camera_a).astype(bool)
    if num_samples < 0:
        raise ValueError(f"num_samples: expected >= 0, got {num_samples}")
    with np.errstate(invalid="ignore"):
        valid_a = mask_a & np.isfinite(depth_a) & (depth_a > 0)
    uv_a = sample_pixels(valid_a, num_samples, rng)
    points_a = backproject(camera_a, uv_a, depth_a[uv_a[:, 1], uv_a[:, 0]])
    T_b_a = invert_transform(T_world_camera_b) @ np.asarray(T_world_camera_a, dtype=np.float64)
    uv_b, z_b, inside = project_to_pixels(camera_b, transform_points(T_b_a, points_a))
    uv_a, uv_b, z_b = uv_a[inside], uv_b[inside], z_b[inside]
    seen_b = depth_b[uv_b[:, 1], uv_b[:, 0]]
    with np.errstate(invalid="ignore"):
        visible = np.isfinite(seen_b) & (seen_b > 0) & (np.abs(seen_b - z_b) <= occlusion_margin_m)
    return uv_a[visible], uv_b[visible]


def sample_non_matches(
    uv_b: np.ndarray,
    mask_b: np.ndarray,
    non_matches_per_match: int,
    background_fraction: float,
    rng: np.random.Generator,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Non-match pixels in B for each match, on B's object mask and on its background.

    uv_b: (N, 2) int64 the matches' pixels in B; mask_b: (H, W) bool B's object mask. Each match
    gets ``round(non_matches_per_match * background_fraction)`` samples drawn uniformly (with
    replacement) from the background ``~mask_b`` and the rest from ``mask_b``; samples within
    :data:`NON_MATCH_EXCLUSION_RADIUS_PX` of the match are dropped, and a region with no pixel gets
    none. Returns ``{"object": (rows, flat_b), "background": (rows, flat_b)}``: ``rows`` (K,) int64
    the match (row of ``uv_b``, and so of ``uv_a``) each non-match belongs to, ascending, and
    ``flat_b`` (K,) int64 the flat index in B of the non-matching pixel.
    """
    uv_b = _check_uv("uv_b", uv_b)
    mask_b = np.asarray(mask_b, dtype=bool)
    if mask_b.ndim != 2:
        raise ValueError(f"mask_b: expected an (H, W) array, got shape {mask_b.shape}")
    if non_matches_per_match < 0 or not 0 <= background_fraction <= 1:
        raise ValueError(
            f"non_matches_per_match, background_fraction: expected >= 0 and in [0, 1], "
            f"got {non_matches_per_match} and {background_fraction}"
        )
    width = mask_b.shape[1]
    num_background = round(non_matches_per_match * background_fraction)
    counts = {"object": non_matches_per_match - num_background, "background": num_background}
    regions = {"object": np.flatnonzero(mask_b), "background": np.flatnonzero(~mask_b)}
    result = {}
    for kind, pixels in regions.items():
        per_match = counts[kind] if len(pixels) else 0
        rows = np.repeat(np.arange(len(uv_b), dtype=np.int64), per_match)
        flat_b = pixels[rng.integers(len(pixels), size=len(rows))] if per_match else np.zeros(0, np.int64)
        v, u = np.divmod(flat_b, width)
        far = (u - uv_b[rows, 0]) ** 2 + (v - uv_b[rows, 1]) ** 2 > NON_MATCH_EXCLUSION_RADIUS_PX**2
        result[kind] = (rows[far], flat_b[far].astype(np.int64))
    return result


def sample_cross_object_pairs(
    mask_a: np.ndarray, mask_b: np.ndarray, num_samples: int, rng: np.random.Generator
) -> tuple[np.ndarray, np.ndarray]:
    """Non-matches between two different objects: (num_samples,) int64 flat indices into A and B.

    Pixel i of A's (H_a, W_a) bool mask and pixel i of B's (H_b, W_b) bool mask, each drawn
    uniformly with replacement, make non-match i (DON's "blind" non-matches of its
    DIFFERENT_OBJECT pairs): every point of one object differs from every point of the other.
    Empty arrays when either mask is empty.
    """
    if np.ndim(mask_a) != 2 or np.ndim(mask_b) != 2:
        shapes = f"{np.shape(mask_a)} and {np.shape(mask_b)}"
        raise ValueError(f"mask_a, mask_b: expected (H, W) arrays, got shapes {shapes}")
    flat_a, flat_b = np.flatnonzero(mask_a), np.flatnonzero(mask_b)
    if not len(flat_a) or not len(flat_b) or num_samples <= 0:
        return np.zeros(0, np.int64), np.zeros(0, np.int64)
    return (
        flat_a[rng.integers(len(flat_a), size=num_samples)].astype(np.int64),
        flat_b[rng.integers(len(flat_b), size=num_samples)].astype(np.int64),
    )


def camera_motion_m(T_world_camera_a: np.ndarray, T_world_camera_b: np.ndarray) -> float:
    """Distance in metres between the centres of two cameras given as (4, 4) ``T_world_camera``."""
    a, b = np.asarray(T_world_camera_a, dtype=np.float64), np.asarray(T_world_camera_b, dtype=np.float64)
    if a.shape != (4, 4) or b.shape != (4, 4):
        raise ValueError(f"T_world_camera_a, T_world_camera_b: expected shape (4, 4), got {a.shape} and {b.shape}")
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]))


def pick_frame_pair(
    T_world_cameras: np.ndarray, min_camera_motion_m: float, rng: np.random.Generator
) -> tuple[int, int]:
    """Rows (i, j), i != j, of two cameras at least ``min_camera_motion_m`` apart (DON's pose check).

    T_world_cameras: (N, 4, 4). ``i`` is uniform over the cameras that have such a partner and ``j``
    uniform over i's partners. ValueError, giving the largest camera motion, when no pair is that
    far apart.
    """
    T = np.asarray(T_world_cameras, dtype=np.float64)
    if T.ndim != 3 or T.shape[1:] != (4, 4):
        raise ValueError(f"T_world_cameras: expected shape (N, 4, 4), got {T.shape}")
    centres = T[:, :3, 3]
    largest = 0.0
    for i in rng.permutation(len(centres)):  # the first camera with a partner, in a random order
        distances = np.linalg.norm(centres - centres[i], axis=1)
        partners = np.flatnonzero(distances >= min_camera_motion_m)
        partners = partners[partners != i]
        if len(partners):
            return int(i), int(partners[rng.integers(len(partners))])
        largest = max(largest, float(distances.max()))
    raise ValueError(
        f"no two of the {len(centres)} cameras are {min_camera_motion_m} m or more apart "
        f"(largest motion {largest:.3f} m)"
    )
