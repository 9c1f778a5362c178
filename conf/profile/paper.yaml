# @package _global_
# The report's sizes: 640x480 images as the DON data; wants a GPU for the training stages.
profile_name: paper
objects:
  num_objects: 40
render:
  camera: {width: 640, height: 480, fx: 525.0, fy: 525.0, cx: 319.5, cy: 239.5}
render_single:
  num_scenes: 60
  views_per_scene: 60
render_clutter:
  num_scenes: 30
