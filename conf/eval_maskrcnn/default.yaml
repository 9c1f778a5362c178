# COCO evaluation (pycocotools) of the trained Mask R-CNN on the composite val set and on the
# rendered clutter scenes (ground-truth instances with fewer visible pixels are left out).
score_threshold: 0.05
max_val_images: 300
min_visible_pixels: 20
overlay_images: 4
shoe_free_dir: null  # a folder of images without a shoe, each detection there counted as false
