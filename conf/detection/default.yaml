# How later stages (eval_maskrcnn, slic_crops, estimate_poses, shoepose predict) use the trained
# Mask R-CNN. Not part of training: changing these reruns those stages, never train_maskrcnn.
score_threshold: 0.5
# The mask probability at which a pixel is the shoe's. Measured on the first 100 training composites
# with the demo model (segm AP50; never tuned on val): 0.6 0.026, 0.5 0.054, 0.4 0.075, 0.3 0.124,
# 0.25 0.125, 0.2 0.112. A from-scratch mask head's probabilities are soft (median 0.39 over the
# pixels it scores above 0.01), so 0.5 cuts most shoes in pieces. The paper profile keeps
# Detectron's 0.5.
mask_threshold: 0.3
