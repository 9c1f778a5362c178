"""The object-coordinate term of descriptor training (``descriptors.object_coordinates``).

Conventions, stated once:

- Object coordinates are the class frame's, in metres: every shoe model shares one object frame
  (:mod:`shoepose.synth.shoes`), so a coordinate names the same part of every shoe, up to its size.
  Target images are (H, W, 3) float32, NaN where the pixel shows no object (the renderer's
  ``processed/ground_truth/NNNNNN_object_coords.png``, :func:`~shoepose.io.images.read_object_coords`).
- The network's coordinate channels are its last :data:`~shoepose.descriptors.network.COORDINATE_CHANNELS`,
  a (3, H, W) tensor in units of ``unit_m``: a value c estimates c * ``unit_m`` metres.

The loss of one image::

    object     = mean over object pixels of  sum_xyz smooth_l1(c * unit_m - target_m; beta = SMOOTH_L1_BETA_M)
    background = the same over background pixels, against BACKGROUND_COORDINATES_M
    loss       = object + BACKGROUND_WEIGHT * background          (metres; a term without pixels is 0, in the graph)

Why: DON's contrastive descriptors are learnt within one scene at a time, so nothing ties a heel of
one shoe to the heel of another; the class template needs exactly that. The coordinate channels
are told it. The background target, 60 cm above the class origin and more than 40 cm from every point
of a shoe in coordinate space, keeps a table or wall from borrowing a shoe's coordinates, and so
tells the pose stage which pixels are background
(:func:`~shoepose.descriptors.network.foreground_pixels`).
"""

from __future__ import annotations

import torch
from torch.nn import functional as F

BACKGROUND_COORDINATES_M = (0.0, 0.0, 0.6)
SMOOTH_L1_BETA_M = 0.006
BACKGROUND_WEIGHT = 0.5


def object_coordinate_loss(coordinates: torch.Tensor, target_m: torch.Tensor, unit_m: float) -> torch.Tensor:
    """The loss of one image (module docstring), a 0-d tensor in metres.

    coordinates: (3, H, W) network output in units of ``unit_m``; target_m: (H, W, 3) object
    coordinates in metres, NaN on background pixels (a pixel is background when any of its three is NaN).
    """
    if coordinates.ndim != 3 or coordinates.shape[0] != 3:
        raise ValueError(f"coordinates: expected a (3, H, W) tensor, got shape {tuple(coordinates.shape)}")
    if target_m.shape != coordinates.shape[1:] + (3,):
        raise ValueError(f"target_m: expected shape {tuple(coordinates.shape[1:]) + (3,)}, got {tuple(target_m.shape)}")
    predicted_m = coordinates.permute(1, 2, 0) * unit_m
    on_object = torch.isfinite(target_m).all(dim=-1)
    background = predicted_m.new_tensor(BACKGROUND_COORDINATES_M).expand_as(predicted_m)
    target = torch.where(on_object[..., None], torch.nan_to_num(target_m), background)
    per_pixel = F.smooth_l1_loss(predicted_m, target, beta=SMOOTH_L1_BETA_M, reduction="none").sum(dim=-1)
    objects = int(on_object.sum())
    object_term = per_pixel[on_object].sum() / max(objects, 1)
    background_term = per_pixel[~on_object].sum() / max(on_object.numel() - objects, 1)
    return object_term + BACKGROUND_WEIGHT * background_term
