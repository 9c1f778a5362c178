# Errors against ground truth for every results CSV, and the global-registration benchmark (the
# report's Table III: 30 views of one heavily occluded shoe each, background left in, no initial pose).
table3_views: 30
table3_visib_fract_range: [0.3, 0.8]
table3_context_px: 20
overlay_images: 4
seed: 0
