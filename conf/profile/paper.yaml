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
render_clutter_train:
  num_scenes: 0  # the report trained Mask R-CNN on Algorithm 2 composites alone
composite_coco:
  num_train: 10000
  num_val: 2000
maskrcnn:  # the report's Detectron schedule
  backbone: efficientnet_lite2  # ImageNet weights (the report's start); resnet50_fpn takes a local COCO checkpoint
  fpn_channels: 256
  mask_head_channels: [256, 256, 256, 256]  # torchvision's (and Detectron's) heads
  box_head_dim: 1024
  rpn_post_nms_top_n_train: 2000
  rpn_post_nms_top_n_test: 1000
  iterations: 60000
  batch_size: 2
  base_lr: 0.0025
  weight_decay: 0.0001
  lr_steps: [30000, 40000]
  gamma: 0.1
  warmup_iterations: 500
  warmup_factor: 0.3333333
  min_size: 480
  max_size: 640
  checkpoint_every: 2000
  log_every: 20
detection:
  duplicate_mask_iou: 1.0  # Detectron's box NMS alone; the demo's is 0.4
  max_extent_ratio: 0.0  # the report's pipeline has no size check
eval_maskrcnn:
  max_val_images: 2000
descriptors:  # DON's shoe runs: an ImageNet trunk at stride 8, D = 3, 3,500 iterations
  backbone: efficientnet_lite2  # ImageNet weights ship for the Lite variants (DON: ResNet-34, dilated)
  crop_size: 0  # DON's: whole images, no colour augmentation
  colour_jitter_prob: 0.0
  object_coordinates: false  # DON's descriptors alone, learnt without the renderer's ground truth
  val_scenes: 10
  iterations: 3500
  base_lr: 0.0001
  pair_mix: {within_scene: 1.0, different_object: 1.0, synthetic_multi_object: 1.0}
  checkpoint_every: 500
  log_every: 20
eval_descriptors:
  pairs: 200
fuse_template:
  frames: 60
  extra_scenes: []  # the report's one template
registration:
  don:
    observation:
      foreground_distance_m: 0  # DON's descriptors alone hold no object coordinates to tell the background by
