"""The combinations of the pose ablation: mask source x descriptor source x registration method.

A light module (config only), so the Snakefile can name every results CSV without importing torch.
"""

from __future__ import annotations

import itertools
from dataclasses import dataclass

from shoepose.config import EstimatePosesConfig


@dataclass(frozen=True)
class Combination:
    """One row of the ablation: where masks and descriptors come from, and how to register."""

    masks: str
    descriptors: str
    method: str

    @property
    def name(self) -> str:
        """The results CSV's stem, ``<method>-<masks>-<descriptors>``."""
        return f"{self.method}-{self.masks}-{self.descriptors}"


def combinations(cfg: EstimatePosesConfig) -> list[Combination]:
    """Every combination of the config's mask sources, descriptor sources and methods, masks outermost."""
    return [
        Combination(m, d, r) for m, d, r in itertools.product(cfg.mask_sources, cfg.descriptor_sources, cfg.methods)
    ]
