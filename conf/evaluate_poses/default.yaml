# Errors against ground truth for every results CSV, and the report's Table III (no initial pose, background left in).
table3_views: 30  # Table III's views, one occluded shoe each
table3_visib_fract_range: [0.3, 0.8]  # visible fraction of a Table III shoe
table3_context_px: 20  # the shoe's visible box grown by this on each side (px)
overlay_images: 4  # images in the overlays figure
seed: 0  # the draw of Table III's views
