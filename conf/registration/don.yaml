# The registration with the network's (DON's) descriptors: base.yaml and these.
defaults:
  - base
  - _self_
observation:
  foreground_distance_m: 0.25  # the network's background pixels left out: coordinates this near its background target (m)
extra_templates: true  # the extra templates of fuse_template.extra_scenes registered too
multilink:
  sigma_descriptor: 0.2  # descriptor kernel width (DON units: its hinge margin is 0.5)
  sigma_init_m: 0.1  # spatial kernel width at the start (m)
  scale_min: 0.9  # template scale lower bound (the demo's shoes: 0.88-1.28 of the template's length)
  scale_max: 1.3  # template scale upper bound
hypotheses:
  minimal_sets: 0  # minimal-set hypotheses besides the descriptor-only pose
  turns: rotation_group  # the descriptor-only pose tried at the 24 rotations of the principal axes
  iterations: 10  # EM iterations per turned hypothesis before ranking
  score: fitness  # hypothesis ranking
  kept: 3  # best-ranked hypotheses run to convergence and refined
  voxel_size_m: 0.015  # voxel of the observation the short runs see (m)
refine:
  enabled: true  # local geometric refinement of each kept pose
  method: filterreg  # geometric FilterReg (multi-link EM on geometry alone)
turn_check:
  turns: length_axis  # turns tried by the turn check: the 7 that keep the length on its line (rotation_group: all 23)
  kept: 3  # turns of best view score after screening refined in full
