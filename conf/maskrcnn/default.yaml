# torchvision Mask R-CNN, one class; the alternatives measured are in docs/experiments.md, Instance segmentation.
backbone: efficientnet_lite0  # efficientnet_lite0/1/2 (ImageNet weights ship for these) or resnet50_fpn
norm: frozen_batch_norm  # the backbone's batch norms: frozen_batch_norm, batch_norm or group_norm
weights: imagenet  # imagenet (from the backbone's package), a local checkpoint path, or null (random)
trainable_layers: 3  # backbone stages trained (of 5, from the deepest)
fpn_channels: 128  # channels of the FPN and the heads' input
iterations: 2400
batch_size: 4
optimizer: sgd
base_lr: 0.02
momentum: 0.9
weight_decay: 0.0001
lr_steps: [1800, 2160]
gamma: 0.1
warmup_iterations: 50
warmup_factor: 0.001
grad_clip_norm: 10.0
colour_jitter_prob: 0.8  # share of training images with hue turned, saturation and brightness scaled
min_size: 240
max_size: 320
mask_resolution: 28
mask_head_channels: [128, 128]
box_head_dim: 256
roi_sampling_ratio: 1  # RoIAlign samples per bin side
rpn_batch_size_per_image: 256
rpn_post_nms_top_n_train: 500  # proposals kept per training image after NMS (torchvision: 2000)
rpn_post_nms_top_n_test: 300  # proposals per test image after NMS (torchvision: 1000)
checkpoint_every: 100
log_every: 10
num_workers: 0
device: auto
seed: 0
