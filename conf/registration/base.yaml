# The registration settings every descriptor source shares; oracle.yaml and don.yaml add their own. Metres, descriptor units.
template_points: 200  # template vertices registered (farthest-point subsampled)
cull_back_faces: true  # only template vertices facing the camera take part
tolerance: 3.0e-4  # an iteration loop stops below this twist norm (rad, m) and sigma change (m)
feature_icp_iterations: 30  # feature ICP's Gauss-Newton iterations, at most
duplicate_distance_m: 0.04  # estimates whose origins lie this close: only the best-scoring kept (m); 0: all kept
seed: 0  # the hypotheses' and the support plane's random draws
observation:
  voxel_size_m: 0.005  # observation voxel (m); 0: no down-sampling
  outlier_neighbours: 20  # neighbours of the statistical outlier removal (0: none)
  outlier_std_ratio: 2.0  # outlier threshold, standard deviations above the mean neighbour distance
  normal_neighbours: 20  # nearest points a normal is estimated from
  min_points: 50  # fewer observation points: status too_few_points
  support_plane_distance_m: 0.01  # the table's pixels within this of its plane dropped (m); 0: kept
  support_plane_min_fraction: 0.2  # share of valid pixels the dominant plane needs to count as the table
  foreground_distance_m: 0  # pixels whose estimated object coordinates lie nearer the background target dropped (m); 0: none
score:
  inlier_distance_m: 0.01  # fitness and coverage: vertices within this of the observation (m)
  free_space_margin_m: 0.01  # a template point this far in front of the depth reading is in free space (m)
  free_space_weight: 2.0  # estimate score (BOP's): fitness - this x the free-space fraction
multilink:
  iterations: 30  # multi-link's EM iterations, at most
  sigma_min_m: 0.004  # spatial kernel width floor (m)
  outlier_weight: 0.8  # CPD's mixture weight of uniform clutter, < 1
  kernel_truncation_std: 3.0  # kernel truncated at this many standard deviations
  point_to_plane: true  # point-to-plane M-step (false: weighted Kabsch)
  point_to_point_weight: 0.3  # point-to-point cost added to the point-to-plane one, relative weight
refine:
  max_distance_m: 0.005  # ICP refinement's link distance (m)
  sigma_init_m: 0.01  # geometric FilterReg's starting spatial kernel width (m)
  iterations: 30  # refinement iterations, at most
turn_check:
  screen_iterations: 3  # iterations each turn is refined before screening (0: every turn in full)
  kept: 8  # turns of best view score refined in full
  free_space_weight: 2.0  # view score: coverage - this x the free-space fraction + ...
  agreement_weight: 1.0  # ... + this x the descriptors' agreement
mask_rest:
  rounds: 2  # rounds of registering the rest of a mask that a pose leaves unexplained
  distance_m: 0.015  # mask pixels farther than this from the posed template form the rest (m)
  min_fraction: 0.3  # the rest is registered when it keeps this share of the first observation's points
