# How later stages (eval_maskrcnn, slic_crops, estimate_poses, shoepose predict) use the trained Mask R-CNN.
score_threshold: 0.5  # a detection scoring at or below this is dropped
mask_threshold: 0.5  # mask probability at which a pixel is the shoe's (Detectron's)
duplicate_mask_iou: 0.4  # the pose stages drop a detection whose mask overlaps a better one's more than this
max_extent_ratio: 3.0  # the pose stages drop a detection whose mask spans more than this x the class template's length in depth (0: no check)
