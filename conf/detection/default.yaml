# How later stages (eval_maskrcnn, slic_crops, estimate_poses, shoepose predict) use the trained
# Mask R-CNN. Not part of training: changing these reruns those stages, never train_maskrcnn.
score_threshold: 0.5
# The mask probability at which a pixel is the shoe's. Measured on the first 100 training composites
# with the demo model (segm AP50; never tuned on val): 0.6 0.026, 0.5 0.054, 0.4 0.075, 0.3 0.124,
# 0.25 0.125, 0.2 0.112. A from-scratch mask head's probabilities are soft (median 0.39 over the
# pixels it scores above 0.01), so 0.5 cuts most shoes in pieces. The paper profile keeps
# Detectron's 0.5.
mask_threshold: 0.3
# The pose stages (estimate_poses, shoepose predict) keep one detection per shoe: a detection whose
# mask has IoU above this with a better-scoring kept one is dropped (1: keep all). The demo model
# reports most clutter shoes two or three times (657 detections for 257 shoes), and a duplicate
# that registers with a higher fitness but a worse pose takes that shoe's match. Chosen on 30
# validation clutter scenes (render_clutter, seed 5: neither the test nor the training scenes),
# oracle descriptors, multi-link, Mask R-CNN masks, success at (10 deg, 2 cm):
#   1 (off) 0.491, 0.5 0.562, 0.4 0.642, 0.3 0.637, 0.2 0.602 (over the smaller mask: 0.5 0.602)
# Rechecked with DON, Mask R-CNN + SLIC and the ranking score (twenty-eighth session, first 30 of
# those images, shoes at least 30 % visible): 0.4 0.769, 0.6 / 0.8 / 1 0.752 each
# (docs/measurements.md).
duplicate_mask_iou: 0.4
