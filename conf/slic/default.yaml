# Algorithm 1 (every superpixel touching the predicted mask joins it whole) and the search for its
# k against L = (weight_missing * missing + extra) / ground-truth pixels: a grid of grid_points ks
# over grid_range, then secant-slope descent in window from descent_starts (the report: 30 ks over
# [0, 1000], descent in [250, 550] from 330 and 333). k = 0 means no refinement.
n_segments: 324
# compactness 5 and no smoothing: the lowest avgLoss on the demo crops at k = 34 and at k = 324 of
# compactness 5, 10, 20 x sigma 0, 1 (benchmarks/bench_slic.py; results/slic.json there)
compactness: 5.0
sigma: 0.0
colour_space: lab
max_num_iter: 10
mode: resize100
crop_size: 100
weight_missing: 25.0
max_crop_images: 300
sample_size: 500
seed: 0
grid_points: 30
grid_range: [0, 1000]
window: [250, 550]
window_from_grid: false
descent_starts: [330, 333]
eta0: 20000.0
eta_decay: 0.95
max_iterations: 25
examples: 4
