# torchvision Mask R-CNN, one class (shoe). weights: null trains from scratch; a path to a local
# torchvision COCO/ImageNet checkpoint fine-tunes from it (nothing is ever downloaded).
# Demo settings, measured on the 2-core CPU (320x240 composites of 1-7 shoes, batch 4, from scratch,
# 160 iterations, warm-up 40, lr 0.02 dropped x0.1 at 130; AP on 100 held-out composites):
#   resnet18_fpn + group_norm:      3.52 s/it, bbox AP50 0.40, segm AP50 0.00
#   mobilenet_v3_fpn + group_norm:  2.29 s/it, bbox AP50 0.55, segm AP50 0.01   <- chosen
#   mobilenet_v3_fpn + batch_norm:  2.34 s/it, bbox AP50 0.33, segm AP50 0.01
# Heads: on a CPU the mask head dominates a training step (it runs on every positive RoI at 14x14,
# whatever the image size; convolution backward was 52 % of a profiled step). torchvision's four
# 256-channel mask convs and 1024-d box head cost about 8x the FLOPs of the 2 x 128 and 256-d heads
# used here; with them a step is 2-3x faster and 300 iterations (lr 0.02, x0.1 at 240) reach the
# same val AP as 640 did with the big heads (bbox AP50 0.14, segm AP50 0.01 on 100 composites).
# From scratch the mask branch still barely learns in this budget: see docs/measurements.md.
# The AP values above were scored before annotation ids were made unique (COCOeval then saw one
# instance per composite), so they are low and only their order means something.
# Runs on the mask branch, scored correctly (300 iterations, lr x0.1 at 225 and 275, 100 val
# composites, segm AP50 at mask threshold 0.5 / 0.3, and the mask loss at the end):
#   these settings:                 0.012 / 0.064, 0.524
#   mask loss weighted x4:          0.015 / 0.096, 0.528
#   AdamW, lr 1e-3:                 0.024 / 0.096, 0.516
# No change lowers the mask loss: none was adopted (one seed each; the gaps are within what a
# second seed might move).
backbone: mobilenet_v3_fpn
norm: group_norm
weights: null
iterations: 1200
batch_size: 4
optimizer: sgd
base_lr: 0.02
momentum: 0.9
weight_decay: 0.0001
lr_steps: [900, 1100]
gamma: 0.1
warmup_iterations: 50
warmup_factor: 0.001
grad_clip_norm: 10.0
min_size: 240
max_size: 320
mask_resolution: 28
mask_head_channels: [128, 128]
box_head_dim: 256
roi_sampling_ratio: 2
rpn_batch_size_per_image: 256
rpn_post_nms_top_n_train: 2000
rpn_post_nms_top_n_test: 100
checkpoint_every: 100
log_every: 10
num_workers: 0
device: auto
seed: 0
