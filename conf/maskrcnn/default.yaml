# torchvision Mask R-CNN, one class (shoe). weights: null trains from scratch; a path to a local
# torchvision COCO/ImageNet checkpoint fine-tunes from it (nothing is ever downloaded).
backbone: resnet18_fpn
norm: group_norm
weights: null
iterations: 1500
batch_size: 4
base_lr: 0.02
momentum: 0.9
weight_decay: 0.0001
lr_steps: [1100, 1350]
gamma: 0.1
warmup_iterations: 200
warmup_factor: 0.001
grad_clip_norm: 10.0
min_size: 240
max_size: 320
mask_resolution: 28
roi_sampling_ratio: 2
rpn_batch_size_per_image: 256
rpn_post_nms_top_n_train: 2000
checkpoint_every: 100
log_every: 10
num_workers: 0
device: auto
seed: 0
score_threshold: 0.5
mask_threshold: 0.5
