"""DON's pixelwise contrastive loss (Florence, Manuelli and Tedrake 2018, and its code's loss_composer).

Conventions, stated once:

- Descriptor images are (D, H, W) tensors, one image of the network's (B, D, H, W) output; pixels
  are addressed by flat index ``v * W + u`` (int64 tensors, :func:`~shoepose.descriptors.correspondences.flat_index`).
- A pair of index tensors ``(index_a, index_b)``, both (N,), names N pixel pairs: pixel
  ``index_a[i]`` of image A with pixel ``index_b[i]`` of image B.
- Distances are L2 in descriptor space (descriptors are unitless).

The loss of one image pair::

    match_loss     = 1/|M| sum_{matches} ||d_a - d_b||^2                       (0 without matches)
    hinge(i)       = max(0, margin - ||d_a - d_b||)^2                          for each non-match i
    non_match_loss = sum_{non-matches} hinge / #{hard negatives: hinge > 0}    (0 without any)
    loss           = match_loss + non_match_loss

DON's ``scale_by_hard_negatives``: the non-match sum is divided by the number of non-matches that
still violate the margin, not by all of them, so the term does not fade as most non-matches become
easy. Non-matches come in kinds (:data:`NON_MATCH_KINDS`): ``object`` (DON's "masked": on B's
object), ``background`` (on B's background) and ``cross_object`` (DON's "blind" non-matches of its
DIFFERENT_OBJECT pairs: a pixel of one object and a pixel of another). ``non_match_loss`` sums every
kind and divides by every kind's hard negatives together, as DON's within-scene loss does for its
masked and background terms; each kind's own term, divided by its own hard negatives, is reported
as ``<kind>_non_match_loss`` (DON logs these).
"""

from __future__ import annotations

from collections.abc import Mapping

import torch

NON_MATCH_KINDS = ("object", "background", "cross_object")
LOSS_NAMES = ("loss", "match_loss", "non_match_loss") + tuple(f"{kind}_non_match_loss" for kind in NON_MATCH_KINDS)


def _check_descriptors(name: str, descriptors: torch.Tensor) -> None:
    if descriptors.ndim != 3:
        raise ValueError(f"{name}: expected a (D, H, W) descriptor image, got shape {tuple(descriptors.shape)}")


def _check_indices(name: str, index_a: torch.Tensor, index_b: torch.Tensor, size_a: int, size_b: int) -> None:
    if index_a.ndim != 1 or index_a.shape != index_b.shape:
        shapes = f"{tuple(index_a.shape)} and {tuple(index_b.shape)}"
        raise ValueError(f"{name}: expected two (N,) index tensors, got shapes {shapes}")
    if index_a.dtype != torch.int64 or index_b.dtype != torch.int64:
        raise ValueError(f"{name}: expected int64 flat pixel indices, got {index_a.dtype} and {index_b.dtype}")
    if len(index_a) and (index_a.min() < 0 or index_a.max() >= size_a or index_b.min() < 0 or index_b.max() >= size_b):
        raise ValueError(f"{name}: flat pixel indices outside the images ({size_a} and {size_b} pixels)")


def _pair_distances(
    descriptors_a: torch.Tensor, descriptors_b: torch.Tensor, index_a: torch.Tensor, index_b: torch.Tensor
) -> torch.Tensor:
    """(N,) squared L2 distances between the descriptors of N pixel pairs; descriptors (D, H*W)."""
    difference = descriptors_a.index_select(1, index_a) - descriptors_b.index_select(1, index_b)
    return difference.pow(2).sum(0)


def match_loss(
    descriptors_a: torch.Tensor, descriptors_b: torch.Tensor, index_a: torch.Tensor, index_b: torch.Tensor
) -> torch.Tensor:
    """Mean squared L2 descriptor distance of the matches; 0 (still in the graph) without any.

    descriptors: (D, H*W); index_a, index_b: (N,) int64 flat pixel indices.
    """
    return _pair_distances(descriptors_a, descriptors_b, index_a, index_b).sum() / max(len(index_a), 1)


def non_match_hinge(
    descriptors_a: torch.Tensor,
    descriptors_b: torch.Tensor,
    index_a: torch.Tensor,
    index_b: torch.Tensor,
    margin: float,
) -> tuple[torch.Tensor, int]:
    """(sum over the non-matches of max(0, margin - ||d_a - d_b||)^2, number of them with a positive hinge).

    descriptors: (D, H*W); index_a, index_b: (N,) int64 flat pixel indices. The distance is the
    square root of the squared distance floored at 1e-12, so identical descriptors give gradient 0
    (as DON's ``norm`` does) rather than NaN.
    """
    distances = _pair_distances(descriptors_a, descriptors_b, index_a, index_b).clamp_min(1e-12).sqrt()
    hinge = (margin - distances).clamp_min(0).pow(2)
    return hinge.sum(), int((hinge > 0).sum())


def pixelwise_contrastive_loss(
    descriptors_a: torch.Tensor,
    descriptors_b: torch.Tensor,
    matches: tuple[torch.Tensor, torch.Tensor],
    non_matches: Mapping[str, tuple[torch.Tensor, torch.Tensor]],
    margin: float,
) -> dict[str, torch.Tensor]:
    """The loss of one image pair (module docstring) and its terms.

    descriptors_a, descriptors_b: (D, H_a, W_a) and (D, H_b, W_b) descriptor images.
    matches: (index_a, index_b), each (N,) int64 flat pixel indices (may be empty).
    non_matches: kind -> (index_a, index_b), kinds from :data:`NON_MATCH_KINDS`; a kind left out
    has no non-matches. margin: the hinge margin (descriptor units), DON's ``M_masked`` /
    ``M_background`` (both 0.5 in its shoe runs).
    Returns 0-d tensors: ``loss``, ``match_loss``, ``non_match_loss``, ``<kind>_non_match_loss``
    for each kind, ``hard_negative_fraction`` (hard negatives over all non-matches, 0 without any)
    and the counts ``matches``, ``non_matches`` and ``hard_negatives``. Every loss term stays in
    the autograd graph even when it has no pixels (its gradient is then 0).
    """
    _check_descriptors("descriptors_a", descriptors_a)
    _check_descriptors("descriptors_b", descriptors_b)
    if descriptors_a.shape[0] != descriptors_b.shape[0]:
        shapes = f"{tuple(descriptors_a.shape)} and {tuple(descriptors_b.shape)}"
        raise ValueError(f"descriptors_a, descriptors_b: expected equal D, got shapes {shapes}")
    unknown = set(non_matches) - set(NON_MATCH_KINDS)
    if unknown:
        raise ValueError(f"non_matches: unknown kinds {sorted(unknown)}, expected some of {list(NON_MATCH_KINDS)}")
    flat_a, flat_b = descriptors_a.flatten(1), descriptors_b.flatten(1)
    _check_indices("matches", *matches, flat_a.shape[1], flat_b.shape[1])
    result = {"match_loss": match_loss(flat_a, flat_b, *matches)}
    total, hard, count = flat_a.new_zeros(()), 0, 0
    empty = torch.zeros(0, dtype=torch.int64, device=flat_a.device)
    for kind in NON_MATCH_KINDS:
        index_a, index_b = non_matches.get(kind, (empty, empty))
        _check_indices(f"non_matches[{kind!r}]", index_a, index_b, flat_a.shape[1], flat_b.shape[1])
        kind_sum, kind_hard = non_match_hinge(flat_a, flat_b, index_a, index_b, margin)
        result[f"{kind}_non_match_loss"] = kind_sum / max(kind_hard, 1)
        total, hard, count = total + kind_sum, hard + kind_hard, count + len(index_a)
    result["non_match_loss"] = total / max(hard, 1)
    result["loss"] = result["match_loss"] + result["non_match_loss"]
    result["hard_negative_fraction"] = flat_a.new_tensor(hard / count if count else 0.0)
    result["matches"] = flat_a.new_tensor(float(len(matches[0])))
    result["non_matches"] = flat_a.new_tensor(float(count))
    result["hard_negatives"] = flat_a.new_tensor(float(hard))
    return result
