# The root config: one group per stage (registration: one option per descriptor source), then a profile (ci, demo, paper) that sets the sizes (shoepose show-config).
defaults:
  - shoepose_schema
  - objects: default
  - render: default
  - render_single: default
  - render_clutter: default
  - render_clutter_train: default
  - composite_coco: default
  - maskrcnn: default
  - detection: default
  - eval_maskrcnn: default
  - slic: default
  - descriptors: default
  - eval_descriptors: default
  - fuse_template: default
  - registration@registration.oracle: oracle
  - registration@registration.don: don
  - estimate_poses: default
  - evaluate_poses: default
  - tracking: default
  - _self_
  - profile: demo

results_root: results
results_dir: ${results_root}/${profile_name}

hydra:
  job:
    chdir: false
  run:
    dir: ${results_dir}/hydra/${now:%Y-%m-%d_%H-%M-%S}
  sweep:
    dir: ${results_dir}/hydra/multirun/${now:%Y-%m-%d_%H-%M-%S}
    subdir: ${hydra.job.num}
