# A cluster through snakemake-executor-plugin-slurm (pinned in pyproject.toml):
#   snakemake --profile workflow/profiles/slurm --config 'overrides=[profile=paper]'
# Each rule is one sbatch job. Account and partition are the cluster's defaults unless you add
# them, e.g. --default-resources slurm_account=ACCOUNT slurm_partition=PARTITION; the training
# rules ask for a GPU through their own resources: gpu=1.
executor: slurm
jobs: 20
latency-wait: 60
rerun-incomplete: true
show-failed-logs: true
default-resources:
  mem_mb: 8000
  runtime: 60
  cpus_per_task: 4
set-resources:
  train_maskrcnn:
    mem_mb: 32000
    runtime: 2880
    cpus_per_task: 8
  train_descriptors:
    mem_mb: 24000
    runtime: 720
    cpus_per_task: 8
  estimate_poses:
    mem_mb: 16000
    runtime: 240
    cpus_per_task: 8
set-threads:
  train_maskrcnn: 8
  train_descriptors: 8
  estimate_poses: 8
