"""The report's Table III with the oracle's descriptors alone: successes and median ms per registration.

``evaluate_poses`` runs Table III (``shoepose.evaluation.table3``) for each descriptor source, every
registration timed once, and its oracle rows are the ones that reach the report's 29/30. This times
those rows against the report's 13 ms on their own: the same 30 views (``evaluate_poses``'
selection: heavily occluded, background left in, no initial pose), template and settings, each
registration run ``REPEATS`` times and its fastest time kept (other jobs on the machine can only
lengthen it), the methods taking turns on each view. It reads from ``results/demo/`` only what the
oracle rows need: the shoes, the single-shoe scenes (the template's frame), the clutter scenes and
the fused template, whose points do not depend on the descriptor network (say so and write nothing
when one is missing). ``make demo`` makes them; so does, in a few minutes,
``.venv/bin/snakemake --cores 2 results/demo/templates/template.ply results/demo/scenes/clutter``
(add ``--config 'overrides=[profile=demo,descriptors.iterations=5]'`` to skip most of the
descriptor training that ``fuse_template`` waits for).
Run: ``.venv/bin/python benchmarks/bench_table3_oracle.py`` (or ``make bench``); about 15 seconds.
"""

from __future__ import annotations

from common import DEMO_RESULTS, write_result

from shoepose.config import read_config
from shoepose.evaluation.table3 import REPORT_TABLE3, oracle_descriptor_image, run_table3, select_cases
from shoepose.fusion.fuse_template import read_template
from shoepose.pose.pipeline import registration_for_source, registration_templates, template_to_model

REPEATS = 3
NEEDED = (
    DEMO_RESULTS.config_yaml,
    DEMO_RESULTS.models_dir,
    DEMO_RESULTS.single_scenes_dir,
    DEMO_RESULTS.clutter_scenes_dir,
    DEMO_RESULTS.templates_dir,
)


def main() -> None:
    missing = [str(path) for path in NEEDED if not path.exists()]
    if missing:
        print(f"bench_table3_oracle: skipped: missing {', '.join(missing)} (see this script's docstring)")
        return
    cfg = read_config(DEMO_RESULTS.config_yaml)  # the settings the demo run used
    registration = registration_for_source(cfg.registration, "oracle")
    fused = read_template(DEMO_RESULTS.templates_dir)
    T_template_model = template_to_model(fused, DEMO_RESULTS.single_scenes_dir)
    template = registration_templates(fused, T_template_model, cfg.registration)["oracle"]
    cases = select_cases(DEMO_RESULTS.clutter_scenes_dir, cfg.evaluate_poses)
    table = run_table3(cases, oracle_descriptor_image, [template], T_template_model, registration, repeats=REPEATS)
    rows = []
    for method, row in table.items():
        report_successes, report_ms = REPORT_TABLE3[method]
        rows.append({
            "method": method,
            "success": f"{row['successes']}/{row['cases']}",
            "median_ms": round(row["median_ms"], 1),
            "mean_ms": round(row["mean_ms"], 1),
            "report": f"{report_successes}/30 at {report_ms:g} ms",
        })  # fmt: skip
        print(f"{method}: {rows[-1]['success']}, median {rows[-1]['median_ms']} ms (the report: {rows[-1]['report']})")
    setup = {"views": len(cases), "repeats": REPEATS, "template_points": len(template.points_m)}
    print(write_result("table3_oracle", {"setup": setup, "rows": rows}))


if __name__ == "__main__":
    main()
