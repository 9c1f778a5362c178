# The registration with the oracle's descriptors (the renderer's object coordinates): base.yaml and these.
defaults:
  - base
  - _self_
extra_templates: false  # the extra templates registered too (the oracle's descriptors fit every shoe)
multilink:
  sigma_descriptor: 0.025  # descriptor kernel width (descriptor units: object coordinates / 0.3 m)
  sigma_init_m: 0.006  # spatial kernel width at the start (m)
  scale_min: 1.0  # template scale lower bound about the class frame's origin (both 1: rigid)
  scale_max: 1.0  # template scale upper bound
hypotheses:
  minimal_sets: 8  # minimal-set pose hypotheses besides the descriptor-only one
  turns: none  # each hypothesis also tried turned: none, half_turns, length_axis or rotation_group
  iterations: 0  # EM iterations per hypothesis before ranking (0: scored as drawn)
  score: descriptor  # hypothesis ranking: descriptor (kernels within score.inlier_distance_m) or fitness
  kept: 1  # best-ranked hypotheses run to convergence and refined
  voxel_size_m: 0  # voxel of the observation the short runs see (m); 0: the observation itself
refine:
  enabled: false  # local geometric refinement of each kept pose
  method: icp  # icp (point-to-plane ICP) or filterreg (multi-link EM on geometry alone)
turn_check:
  turns: none  # the turn check's rotations about the template's principal axes (none: no check)
