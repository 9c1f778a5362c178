# COCO evaluation (pycocotools) of the trained Mask R-CNN on the composite val set and the rendered clutter.
score_threshold: 0.001  # detections scored by COCOeval, at least this score
max_val_images: 300  # composite val images scored, at most
min_visible_pixels: 20  # clutter ground truth with fewer visible pixels left out
overlay_images: 4  # images in the overlays figure
shoe_free_dir: null  # a folder of images without a shoe, each detection there counted as false
