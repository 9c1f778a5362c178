"""SLIC refinement (Algorithm 1) time per instance: at 100x100 (the report's way) and at native size.

Instances: the crops of ``results/demo/slic/crops.npz`` when ``make demo`` has made them, else
synthetic blobs on a textured background at 60x90 and 200x300 pixels. With the demo crops it also
measures avgLoss for SLIC's compactness and sigma (the choice of the defaults in conf/slic/) at the
demo's k* (from its ``search.json``) and at the report's k* = 324.
Run: ``.venv/bin/python benchmarks/bench_slic.py`` (or ``make bench``).
"""

from __future__ import annotations

import dataclasses
import itertools
import time

import numpy as np
from common import DEMO_RESULTS, write_result

from shoepose.config import compose
from shoepose.io.images import read_json
from shoepose.segmentation.slic import refine_mask, slic_kwargs
from shoepose.segmentation.slic_crops import native_crop, read_crops
from shoepose.segmentation.slic_search import average_loss, sample_indices

CROPS = DEMO_RESULTS.slic_crops
REPORT_K_STAR = 324
REPEATS = 40


def synthetic(height: int, width: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    v, u = np.mgrid[:height, :width]
    mask = ((u - width / 2) / (0.35 * width)) ** 2 + ((v - height / 2) / (0.3 * height)) ** 2 < 1
    rgb = rng.integers(60, 120, (height, width, 3)).astype(np.uint8)
    rgb[mask] = (200, 60, 40)
    return rgb, mask


def ms_per_instance(instances: list[tuple[np.ndarray, np.ndarray]], k: int, kwargs: dict) -> float:
    start = time.perf_counter()
    for rgb, mask in instances:
        refine_mask(rgb, mask, k, **kwargs)
    return 1000 * (time.perf_counter() - start) / len(instances)


def main() -> None:
    slic = compose(["profile=demo"]).slic
    kwargs = slic_kwargs(slic)
    rng = np.random.default_rng(0)
    if CROPS.is_file() and len(read_crops(CROPS)["rgb"]):
        crops = read_crops(CROPS)
        n = min(REPEATS, len(crops["rgb"]))
        sets = {
            "100x100 (demo crops)": [(crops["rgb"][i], crops["pred"][i]) for i in range(n)],
            "native (demo crops)": [native_crop(crops, i)[::2] for i in range(n)],
        }
    else:
        sets = {
            "100x100 (synthetic)": [synthetic(100, 100, rng) for _ in range(REPEATS)],
            "native 60x90 (synthetic)": [synthetic(60, 90, rng) for _ in range(REPEATS)],
            "native 200x300 (synthetic)": [synthetic(200, 300, rng) for _ in range(REPEATS)],
        }
    rows = []
    for name, instances in sets.items():
        ms = ms_per_instance(instances, slic.n_segments, kwargs)
        rows.append({"instances": name, "k": slic.n_segments, "ms_per_instance": round(ms, 2)})
        print(f"{name}, k = {slic.n_segments}: {ms:.1f} ms per instance")
    settings = []
    if CROPS.is_file() and len(read_crops(CROPS)["rgb"]):
        indices = sample_indices(len(crops["rgb"]), slic.sample_size, slic.seed)
        k_star = read_json(DEMO_RESULTS.slic_search).get("k_star") if DEMO_RESULTS.slic_search.is_file() else None
        ks = sorted({k for k in (k_star, REPORT_K_STAR) if k})
        for k, compactness, sigma in itertools.product(ks, (5.0, 10.0, 20.0), (0.0, 1.0)):
            loss = average_loss(crops, k, dataclasses.replace(slic, compactness=compactness, sigma=sigma), indices)
            settings.append({"k": k, "compactness": compactness, "sigma": sigma, "avg_loss": round(loss, 4)})
            print(f"k = {k}, compactness {compactness}, sigma {sigma}: avgLoss {loss:.3f}")
    print("wrote", write_result("slic", {"rows": rows, "settings": settings}))


if __name__ == "__main__":
    main()
