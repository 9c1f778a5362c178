# Snakemake's default profile for one workstation (picked up automatically; CLI flags win).
# The training rules of later stages declare resources: gpu=1, so two never share a GPU:
# give the number of GPUs with --resources gpu=N.
cores: all
rerun-incomplete: true
show-failed-logs: true
resources:
  - gpu=1
