# Algorithm 1 (SLIC superpixels enlarge each mask) and the search for its k against L = (weight_missing m + e) / n.
n_segments: 324  # k, SLIC's number of superpixels, when no search result exists (0: no refinement)
compactness: 5.0  # SLIC's colour-space compactness
sigma: 0.0  # Gaussian pre-smoothing width (px); 0: none
colour_space: lab  # colour space SLIC clusters in
max_num_iter: 10  # SLIC's k-means iterations
mode: resize100  # resize100 (each crop refined at crop_size, the report's way) or native
crop_size: 100  # side of the resized crops (px)
weight_missing: 25.0  # weight of a missing pixel against an extra one in the loss
max_crop_images: 300  # val composites the crops are taken from, at most
sample_size: 500  # crops the loss is averaged over
seed: 0  # the crop sample's draw
grid_points: 30  # ks of the grid
grid_range: [0, 1000]  # the grid's k range
window: [250, 550]  # the descent's k range
window_from_grid: false  # centre a window of the same width on the grid's best k instead
descent_starts: [330, 333]  # the secant descent's two starting ks
eta0: 20000.0  # the descent's initial step size (k per unit of loss slope)
eta_decay: 0.95  # step size factor per iteration
max_iterations: 25  # descent iterations, at most
examples: 4  # crops drawn in the examples figure
