# @package _global_
# Seconds per stage: what the tests run.
profile_name: ci
objects:
  num_objects: 3
  procedural:
    voxel_size_m: 0.004
render:
  camera: {width: 160, height: 120, fx: 131.25, fy: 131.25, cx: 79.5, cy: 59.5}
render_single:
  num_scenes: 3
  views_per_scene: 4
render_clutter:
  num_scenes: 2
  objects_range: [2, 4]
  views_range: [1, 2]
render_clutter_train:
  num_scenes: 2
composite_coco:
  num_train: 8
  num_val: 4
  photo_negatives: 2
maskrcnn:
  iterations: 4
  batch_size: 2
  lr_steps: [3]
  warmup_iterations: 2
  min_size: 120
  max_size: 160
  checkpoint_every: 2
  log_every: 1
eval_maskrcnn:
  max_val_images: 4
  overlay_images: 2
slic:
  max_crop_images: 4
  sample_size: 20
  grid_points: 6
  max_iterations: 3
  examples: 2
descriptors:
  val_scenes: 1
  pair_mix: {within_scene: 1.0, different_object: 1.0, synthetic_multi_object: 1.0}  # every single-shoe kind runs; clutter pairs have tests of their own
  iterations: 4
  crop_size: 64
  matches_per_pair: 300
  non_matches_per_match: 10
  checkpoint_every: 2
  log_every: 1
eval_descriptors:
  pairs: 2
  matches_per_pair: 30
  figure_views: 2
fuse_template:
  frames: 4
  voxel_size_m: 0.004
  sdf_trunc_m: 0.016
  num_points: 300
  extra_scenes: []  # one single-shoe scene
