"""Descriptor colouring of the template: each point gets the mean DON descriptor of the views that see it.

Conventions: points are (N, 3) world-frame metres; cameras use the OpenCV frame with pixel centres
at integer (u, v); poses are ``T_world_camera`` (4, 4); depth images are (H, W) z-depth in metres,
0 = no reading; descriptor images are (H, W, D) float, registered to the depth (as
:func:`shoepose.descriptors.network.compute_descriptors` returns them for the RGB image).

Sampling is nearest-pixel: a point projecting to (u, v) reads pixel ``(floor(u + 0.5), floor(v + 0.5))``
of the view's depth and descriptor images (no interpolation, so a descriptor is never a blend
across an object's silhouette). The point is visible in that view when it lies in front of the
camera, the pixel is inside the image, the depth there is positive and ``|depth - z| <=
visibility_margin_m``, z being the point's depth in that camera: a point hidden behind a nearer
surface, or where the sensor has no reading, is ignored in that view. Its descriptor is the mean over
the views where it is visible; a point visible in no view gets a row of NaN.
"""

from __future__ import annotations

import numpy as np

from shoepose.geometry.camera import PinholeCamera, project
from shoepose.geometry.transforms import invert_transform, transform_points


def _check_views(
    camera: PinholeCamera,
    depths_m: list[np.ndarray],
    T_world_cameras: list[np.ndarray],
    descriptor_images: list[np.ndarray],
) -> int:
    """The descriptor dimension D, after checking that the lists agree in length and shape."""
    if len(depths_m) == 0:
        raise ValueError("depths_m: expected at least one view, got none")
    for name, values in (("T_world_cameras", T_world_cameras), ("descriptor_images", descriptor_images)):
        if len(values) != len(depths_m):
            raise ValueError(f"{name}: expected {len(depths_m)} entries, one per depth image, got {len(values)}")
    size = (camera.height, camera.width)
    first = np.shape(descriptor_images[0])
    if len(first) != 3 or first[:2] != size:
        raise ValueError(
            f"descriptor_images[0]: expected shape ({size[0]}, {size[1]}, D) to match the camera, got {first}"
        )
    dim = first[2]
    for k in range(len(depths_m)):
        if np.shape(depths_m[k]) != size:
            raise ValueError(f"depths_m[{k}]: expected shape {size} to match the camera, got {np.shape(depths_m[k])}")
        if np.shape(T_world_cameras[k]) != (4, 4):
            raise ValueError(f"T_world_cameras[{k}]: expected shape (4, 4), got {np.shape(T_world_cameras[k])}")
        if np.shape(descriptor_images[k]) != size + (dim,):
            raise ValueError(
                f"descriptor_images[{k}]: expected shape {size + (dim,)} like descriptor_images[0], "
                f"got {np.shape(descriptor_images[k])}"
            )
    return int(dim)


def colour_vertices(
    points_world_m: np.ndarray,
    camera: PinholeCamera,
    depths_m: list[np.ndarray],
    T_world_cameras: list[np.ndarray],
    descriptor_images: list[np.ndarray],
    visibility_margin_m: float,
) -> tuple[np.ndarray, np.ndarray]:
    """The mean descriptor of each point over the views that see it (module docstring).

    points_world_m: (N, 3) metres. depths_m, T_world_cameras, descriptor_images: one (H, W),
    (4, 4) and (H, W, D) entry per view. visibility_margin_m: metres, > 0.

    Returns ``descriptors`` (N, D) float32 (NaN rows for points no view sees) and ``views_seen``
    (N,) int64, the number of views each point is visible in. A view whose descriptor image is NaN
    at a point's pixel (outside a crop network's box) does not see it.
    """
    points = np.asarray(points_world_m, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3:
        raise ValueError(f"points_world_m: expected shape (N, 3), got {points.shape}")
    if not visibility_margin_m > 0:
        raise ValueError(f"visibility_margin_m: expected a positive distance, got {visibility_margin_m}")
    dim = _check_views(camera, depths_m, T_world_cameras, descriptor_images)
    total = np.zeros((len(points), dim), dtype=np.float64)
    views_seen = np.zeros(len(points), dtype=np.int64)
    for depth, T_world_camera, descriptors in zip(depths_m, T_world_cameras, descriptor_images):
        uv, z = project(camera, transform_points(invert_transform(T_world_camera), points))
        with np.errstate(invalid="ignore"):
            pixel = np.floor(uv + 0.5)
            inside = (z > 0) & np.all((pixel >= 0) & (pixel < [camera.width, camera.height]), axis=1)
        index = np.flatnonzero(inside)
        u, v = pixel[index, 0].astype(np.int64), pixel[index, 1].astype(np.int64)
        measured = np.asarray(depth, dtype=np.float64)[v, u]
        sampled = np.asarray(descriptors, dtype=np.float64)[v, u]
        described = np.isfinite(sampled).all(axis=1)  # NaN: outside a crop network's box
        visible = (measured > 0) & (np.abs(measured - z[index]) <= visibility_margin_m) & described
        index = index[visible]
        total[index] += sampled[visible]
        views_seen[index] += 1
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = total / views_seen[:, None]
    return mean.astype(np.float32), views_seen
