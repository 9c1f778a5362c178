"""The template's fitted scale: multi-link with DON on shoes of other sizes than the template's.

The demo's shoes are 22-32 cm long and its template's shoe 25 cm. ``registration.don.multilink.scale_min``
/ ``scale_max`` let multi-link fit the template's size about the class frame's origin
(:mod:`shoepose.pose.multilink`, "Scale"). This registers the template, with DON's descriptors and
each of ``SCALE_RANGES``, to every shoe at least ``MIN_VISIBLE`` visible in all images of the
validation scenes of ``bench_don_registration`` (true visible masks, one registration per mask,
without the rest of the mask), and measures success at (10 deg, 2 cm) of each shoe's own
registration, overall and per shoe model (with its length over the template shoe's), the median
fitted scale per model and ms per registration; ``scale_vs_length.png`` plots each registration's
fitted scale against its shoe's true length ratio.
Needs ``results/demo/`` (it says so and writes nothing when absent).
Run: ``.venv/bin/python benchmarks/bench_scale.py`` (or ``make bench``); 1.5 minutes on the 2-core VM.
"""

from __future__ import annotations

import statistics
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from bench_don_registration import validation_set  # noqa: E402
from common import DEMO_RESULTS, RESULTS_DIR, demo_run_missing, with_changes, write_result  # noqa: E402
from tqdm import tqdm  # noqa: E402

from shoepose.config import Config, read_config  # noqa: E402
from shoepose.descriptors.network import DenseDescriptorNet, load_descriptor_net  # noqa: E402
from shoepose.evaluation.pose_errors import rotation_error_deg, translation_error_cm  # noqa: E402
from shoepose.evaluation.pose_evaluation import HEADLINE  # noqa: E402
from shoepose.fusion.fuse_template import read_template  # noqa: E402
from shoepose.io.bop import read_bop_scene  # noqa: E402
from shoepose.io.don import GROUND_TRUTH_DIR  # noqa: E402
from shoepose.io.images import read_json, read_yaml  # noqa: E402
from shoepose.pose.pipeline import observer, registration_templates, template_to_model  # noqa: E402
from shoepose.pose.registration import Template, register  # noqa: E402

SCALE_RANGES = ((1.0, 1.0), (0.85, 1.3), (0.9, 1.3), (0.9, 1.2))  # rigid, and ranges about the class's 0.88-1.28
MIN_VISIBLE = 0.3


def shoe_length_ratios() -> dict[int, float]:
    """{obj_id: its length (models_info size_x) over the template shoe's}."""
    info = read_json(DEMO_RESULTS.models_info)
    template = read_template(DEMO_RESULTS.templates_dir)
    scene = DEMO_RESULTS.single_scenes_dir / str(template.metadata["scene"])
    template_obj = int(read_yaml(scene / GROUND_TRUTH_DIR / "object.yaml")["obj_id"])
    return {int(k): v["size_x"] / info[str(template_obj)]["size_x"] for k, v in info.items()}


def register_shoes(scenes_dir: Path, scale_range: tuple[float, float], cfg: Config, network: DenseDescriptorNet,
                   template: Template, T_template_model: np.ndarray) -> list[dict]:  # fmt: skip
    """Per shoe at least ``MIN_VISIBLE`` visible: obj_id, success, fitted scale and ms, with DON's
    settings of ``cfg`` (the demo's) and ``scale_range`` as ``registration.don``'s scale range;
    ``template`` (DON's, of :func:`registration_templates`) and ``T_template_model`` the demo's."""
    scales = {"multilink.scale_min": scale_range[0], "multilink.scale_max": scale_range[1]}
    registration = with_changes(cfg.registration.don, scales)
    scenes = [read_bop_scene(d) for d in sorted(p for p in scenes_dir.iterdir() if p.is_dir())]
    rows = []
    for scene in tqdm(scenes, desc=f"scale {scale_range[0]}-{scale_range[1]}", unit="scene"):
        for im_id, image in scene.images.items():
            rgb, depth_m = scene.rgb(im_id), scene.depth_m(im_id)
            for g, gt in enumerate(image.gts):
                mask = scene.mask_visib(im_id, g)
                if image.gt_info[g]["visib_fract"] < MIN_VISIBLE or not mask.any():
                    continue
                observation = observer(image.camera, depth_m, rgb, None, network, registration)(mask)
                rng = np.random.default_rng([registration.seed, int(scene.scene_dir.name), im_id, g])
                result = register("multilink", template, observation, registration, rng=rng)
                T = result.T_camera_template @ T_template_model
                success = result.status == "ok" and rotation_error_deg(T, gt.T_camera_model) < HEADLINE.deg
                success = success and translation_error_cm(T, gt.T_camera_model) < HEADLINE.cm
                row = {"obj_id": gt.obj_id, "success": success, "scale": result.scale, "ms": 1000 * result.seconds}
                rows.append(row)
    return rows


def summary(rows: list[dict], ratios: dict[int, float]) -> dict:
    per_shoe = {}
    for obj_id in sorted({r["obj_id"] for r in rows}):
        mine = [r for r in rows if r["obj_id"] == obj_id]
        per_shoe[str(obj_id)] = {
            "length_ratio": round(ratios[obj_id], 3), "instances": len(mine),
            "success_10deg_2cm": round(float(np.mean([r["success"] for r in mine])), 3),
            "median_scale": round(float(np.nanmedian([r["scale"] for r in mine])), 3),
        }  # fmt: skip
    return {
        "instances": len(rows),
        "success_10deg_2cm": round(float(np.mean([r["success"] for r in rows])), 3),
        "ms_per_registration": round(statistics.median(r["ms"] for r in rows), 1),
        "per_shoe": per_shoe,
    }


def scale_figure(results: dict[tuple[float, float], list[dict]], ratios: dict[int, float], path: Path) -> None:
    fitted = {k: v for k, v in results.items() if k[0] < k[1]}
    fig, axes = plt.subplots(1, len(fitted), figsize=(4.5 * len(fitted), 4.2), squeeze=False)
    for ax, (scale_range, rows) in zip(axes[0], fitted.items()):
        for success, colour, label in ((True, "tab:green", "within 10 deg / 2 cm"), (False, "tab:red", "not")):
            chosen = [r for r in rows if r["success"] == success]
            jitter = np.random.default_rng(0).uniform(-0.005, 0.005, len(chosen))
            ax.scatter([ratios[r["obj_id"]] + j for r, j in zip(chosen, jitter)], [r["scale"] for r in chosen],
                       s=9, alpha=0.6, c=colour, label=label)  # fmt: skip
        ax.plot([0.85, 1.32], [0.85, 1.32], "k--", lw=0.8)
        ax.axhspan(*scale_range, color="grey", alpha=0.1)
        title = f"scale range {scale_range[0]}-{scale_range[1]}"
        ax.set(xlabel="shoe length / template shoe's", ylabel="fitted scale", title=title)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    if demo_run_missing("bench_scale"):
        return
    ratios = shoe_length_ratios()
    cfg = read_config(DEMO_RESULTS.config_yaml)
    network = load_descriptor_net(DEMO_RESULTS.descriptors_model, expected_cfg=cfg.descriptors)
    fused = read_template(DEMO_RESULTS.templates_dir)
    T_template_model = template_to_model(fused, DEMO_RESULTS.single_scenes_dir)
    template = registration_templates(fused, T_template_model, cfg.registration)["don"]
    with validation_set() as (scenes_dir, _, _):
        results = {
            scale_range: register_shoes(scenes_dir, scale_range, cfg, network, template, T_template_model)
            for scale_range in SCALE_RANGES
        }
    rows = [{"scale_min": lo, "scale_max": hi, **summary(r, ratios)} for (lo, hi), r in results.items()]
    for row in rows:
        print({k: v for k, v in row.items() if k != "per_shoe"}, flush=True)
    scale_figure(results, ratios, RESULTS_DIR / "scale_vs_length.png")
    print(write_result("scale", {"min_visible": MIN_VISIBLE, "masks": "gt", "method": "multilink", "rows": rows}))


if __name__ == "__main__":
    main()
