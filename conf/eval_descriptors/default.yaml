# Best-match errors on the held-out single-shoe scenes (descriptors.val_scenes), within a scene
# (ground truth from depth and poses, as DON) and across two different shoes (ground truth: the
# pixel of nearest object-frame coordinate, which the renderer writes).
pairs: 40
matches_per_pair: 100
max_cross_instance_distance_m: 0.01
figure_views: 4
seed: 0
# Another descriptor model file scored on the same pairs, its CDFs drawn dashed beside (null: none).
baseline_model: null
