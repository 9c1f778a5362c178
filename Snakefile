# The shoepose pipeline. Settings come from Hydra, composed here from the overrides:
#   snakemake --cores 2 --config 'overrides=[profile=ci,render_single.num_scenes=3]'
# Each rule gets its own settings as params, so changing a setting reruns exactly the stages
# that use it (and those downstream); its script composes the same config from the same overrides.
# The resolved config is written to results/<profile>/config.yaml.
from pathlib import Path

from shoepose.config import as_dict, compose, to_yaml
from shoepose.io.bop_results import scales_path
from shoepose.io.images import atomic_write_text
from shoepose.paths import ResultPaths
from shoepose.pose.combinations import combinations
from shoepose.synth.objects import mesh_dir_files, mesh_dir_stamps
from shoepose.workflow import overrides_of, prepare_job_environment

CFG = compose(overrides_of(config))
P = ResultPaths(Path(CFG.results_dir))
prepare_job_environment(Path(workflow.basedir))

if not P.config_yaml.exists() or P.config_yaml.read_text() != to_yaml(CFG):
    atomic_write_text(P.config_yaml, to_yaml(CFG))


include: "workflow/rules/objects.smk"
include: "workflow/rules/render_single.smk"
include: "workflow/rules/render_clutter.smk"
include: "workflow/rules/render_clutter_train.smk"
include: "workflow/rules/composite_coco.smk"
include: "workflow/rules/maskrcnn.smk"
include: "workflow/rules/slic.smk"
include: "workflow/rules/descriptors.smk"
include: "workflow/rules/fuse_template.smk"
include: "workflow/rules/poses.smk"
include: "workflow/rules/report.smk"


rule all:
    default_target: True
    input:
        rules.report.output,
