# The template registered to each instance: feature ICP or multi-link (FilterReg-style EM); metres, descriptor units.
voxel_size_m: 0.005  # observation voxel (m); 0: no down-sampling
outlier_neighbours: 20  # neighbours of the statistical outlier removal (0: none)
outlier_std_ratio: 2.0  # outlier threshold, standard deviations above the mean neighbour distance
normal_neighbours: 20  # nearest points a normal is estimated from
min_points: 50  # fewer observation points: status too_few_points
support_plane_distance_m: 0.01  # the table's pixels within this of its plane dropped (m); 0: kept
support_plane_min_fraction: 0.2  # share of valid pixels the dominant plane needs to count as the table
template_points: 200  # template vertices registered (farthest-point subsampled)
inlier_distance_m: 0.01  # fitness and coverage: vertices within this of the observation (m)
tolerance: 3.0e-4  # an iteration loop stops below this twist norm (rad, m) and sigma change (m)
feature_icp_iterations: 30  # feature ICP's Gauss-Newton iterations, at most
multilink_iterations: 30  # multi-link's EM iterations, at most
sigma_descriptor: 0.025  # descriptor kernel width (descriptor units), the oracle's
sigma_init_m: 0.006  # spatial kernel width at the start (m)
sigma_min_m: 0.004  # spatial kernel width floor (m)
outlier_weight: 0.8  # CPD's mixture weight of uniform clutter, < 1
kernel_truncation_std: 3.0  # kernel truncated at this many standard deviations
point_to_plane: true  # point-to-plane M-step (false: weighted Kabsch)
point_to_point_weight: 0.3  # point-to-point cost added to the point-to-plane one, relative weight
cull_back_faces: true  # only template vertices facing the camera take part
hypotheses: 8  # minimal-set pose hypotheses besides the descriptor-only one
hypothesis_turns: none  # each hypothesis also tried turned: none, half_turns, length_axis or rotation_group
hypothesis_iterations: 0  # EM iterations per hypothesis before ranking (0: scored as drawn)
hypothesis_score: descriptor  # hypothesis ranking: descriptor (kernels within inlier_distance_m) or fitness
hypotheses_kept: 1  # best-ranked hypotheses run to convergence and refined
hypothesis_voxel_size_m: 0  # voxel of the observation the short runs see (m); 0: the observation itself
scale_min: 1.0  # template scale lower bound about the class frame's origin (both 1: rigid)
scale_max: 1.0  # template scale upper bound
# The settings that differ for the network's (DON's) descriptors; the oracle's are those above.
don:
  sigma_descriptor: 0.1  # descriptor kernel width (DON units: its hinge margin is 0.5)
  sigma_init_m: 0.1  # spatial kernel width at the start (m)
  hypotheses: 0  # minimal-set hypotheses besides the descriptor-only pose
  hypothesis_turns: rotation_group  # the descriptor-only pose tried at the 24 rotations of the principal axes
  hypothesis_iterations: 10  # EM iterations per turned hypothesis before ranking
  hypothesis_score: fitness  # hypothesis ranking
  hypotheses_kept: 3  # best-ranked hypotheses run to convergence and refined
  hypothesis_voxel_size_m: 0.015  # voxel of the observation the short runs see (m)
  scale_min: 0.9  # template scale lower bound (the demo's shoes: 0.88-1.28 of the template's length)
  scale_max: 1.3  # template scale upper bound
  refine: true  # local geometric refinement of each kept pose
  refine_method: filterreg  # geometric FilterReg (multi-link EM on geometry alone)
  turn_check: rotation_group  # turns tried by the turn check (length_axis: 7 turns, a third of the time)
  extra_templates: true  # the extra templates of fuse_template.extra_scenes registered too
refine: false  # local geometric refinement after either method
refine_method: icp  # icp (point-to-plane ICP) or filterreg (multi-link EM on geometry alone)
refine_max_distance_m: 0.005  # ICP refinement's link distance (m)
refine_sigma_init_m: 0.01  # geometric FilterReg's starting spatial kernel width (m)
refine_iterations: 30  # refinement iterations, at most
turn_check: none  # the turn check's rotations about the template's principal axes (none: no check)
turn_check_screen_iterations: 3  # iterations each turn is refined before screening (0: every turn in full)
turn_check_kept: 8  # turns of best view score refined in full
free_space_margin_m: 0.01  # a template point this far in front of the depth reading is in free space (m)
free_space_weight: 2.0  # view score: coverage - this x the free-space fraction + ...
agreement_weight: 1.0  # ... + this x the descriptors' agreement
score_free_space_weight: 2.0  # estimate score (BOP's): fitness - this x the free-space fraction
mask_rest_rounds: 2  # rounds of registering the rest of a mask that a pose leaves unexplained
mask_rest_distance_m: 0.015  # mask pixels farther than this from the posed template form the rest (m)
mask_rest_min_fraction: 0.3  # the rest is registered when it keeps this share of the first observation's points
duplicate_distance_m: 0.04  # estimates whose origins lie this close: only the best-scoring kept (m); 0: all kept
extra_templates: false  # the extra templates registered too (the oracle's descriptors fit every shoe)
seed: 0  # the hypotheses' random draws
