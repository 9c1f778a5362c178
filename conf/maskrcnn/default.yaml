# torchvision Mask R-CNN, one class (shoe). weights: null trains from scratch; a path to a local
# torchvision COCO/ImageNet checkpoint fine-tunes from it (nothing is ever downloaded).
# Demo settings, measured on the 2-core CPU (320x240 composites of 1-7 shoes, batch 4, from scratch,
# 160 iterations, warm-up 40, lr 0.02 dropped x0.1 at 130; AP on 100 held-out composites):
#   resnet18_fpn + group_norm:      3.52 s/it, bbox AP50 0.40, segm AP50 0.00
#   mobilenet_v3_fpn + group_norm:  2.29 s/it, bbox AP50 0.55, segm AP50 0.01   <- chosen
#   mobilenet_v3_fpn + batch_norm:  2.34 s/it, bbox AP50 0.33, segm AP50 0.01
# 640 iterations x 2.3 s = about 25 minutes. The mask branch had barely started learning at 160
# iterations; the demo's segm AP targets (AP50 0.85, AP 0.55) were not verified at 640.
backbone: mobilenet_v3_fpn
norm: group_norm
weights: null
iterations: 640
batch_size: 4
base_lr: 0.02
momentum: 0.9
weight_decay: 0.0001
lr_steps: [480, 580]
gamma: 0.1
warmup_iterations: 50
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
