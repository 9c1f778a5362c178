# The template registered to each instance's observation: feature ICP (the report's baseline) or
# multi-link (FilterReg-style EM), optionally then point-to-plane ICP. "Measured" below means
# benchmarks/bench_registration.py (benchmarks/results/registration.json): 30 single views of a
# shoe, 40 % cut away, 30 % clutter, descriptors = normalised object coordinates + 0.03 noise, no
# initial pose; "harder": 60 % cut away, 50 % clutter. Times: 2 shared CPU cores, best of 3.
# Observation: 5 mm voxels keep ~1500 points of a shoe seen from 0.6 m.
voxel_size_m: 0.005
outlier_neighbours: 20
outlier_std_ratio: 2.0
normal_neighbours: 20
min_points: 50
# The support plane (geometry/support_plane.py): the table the shoes rest on, the dominant plane of
# the frame's depth, its pixels within support_plane_distance_m dropped before any mask is observed
# (0: kept). A mask that bleeds onto the table then brings none of the table's points. A frame whose
# dominant plane holds less than support_plane_min_fraction of its valid pixels keeps them all.
support_plane_distance_m: 0.01
support_plane_min_fraction: 0.2
# Measured: 200 vertices 30/30 at 11.4 ms, 0.69 deg median error; 300: 30/30 at 12.8 ms, 0.67 deg.
template_points: 200
# Fitness counts template vertices within 1 cm (two voxels) of the observation (the BOP score).
inlier_distance_m: 0.01
# Twist norm (rad and m) and sigma change (m) below which an iteration loop stops.
tolerance: 3.0e-4
# Gauss-Newton on wrong matches converges linearly: 30 iterations end within 1.5 deg of its optimum.
feature_icp_iterations: 30
multilink_iterations: 30
# Descriptor units (of the [0, 1] coordinates above, noise 0.03). Measured (separate runs): 0.025
# 30/30 at 7.6 ms, 0.69 deg; 0.05 30/30 at 10.4 ms, 0.81 deg; 0.1 30/30 at 14.2 ms, 0.96 deg; other
# shoes of the class 25/30, 21/30, 21/30. Must follow the descriptors' scale and noise. With the demo's
# DON (benchmarks/bench_don_registration.py, 30 clutter images, true masks, success at 10 deg / 2 cm):
# 0.025 0.044, 0.1 0.088, 0.4 0.158, 0.4 with refine 0.211; kept at 0.025 for the oracle rows.
sigma_descriptor: 0.025
# The chosen hypothesis starts within a few degrees. Measured (sigma_descriptor 0.05): 6 mm median
# 9 EM iterations, 1 cm 10, same errors.
sigma_init_m: 0.006
sigma_min_m: 0.004
# CPD's w, the mixture weight of uniform clutter. Measured (harder, sigma_descriptor 0.05): 0.1 and
# 0.3 26/30, 0.5 29/30 at 1.7 deg median error, 0.8 29/30 at 1.6 deg, 0.95 29/30 at 1.4 deg.
outlier_weight: 0.8
# k = 3: each dropped link weighs < 0.011 (tolerance: pose/multilink.py). Measured: 3.5 also 30/30,
# 0.68 deg, 12.0 ms (3: 11.4).
kernel_truncation_std: 3.0
# Measured: point-to-point (Kabsch) 30/30 at 0.80 deg, 1.7 mm; point-to-plane + 0.3 point-to-point
# 0.69 deg, 1.0 mm; pure point-to-plane (weight 0) 0.76 deg, 1.2 mm, but on the tests' instances it
# slid to 9 mm off and ran all 30 iterations on flat views; 0.3 never did.
point_to_plane: true
point_to_point_weight: 0.3
# A single view sees only the vertices facing the camera. Measured: without culling 0.98 deg, 1.4 mm.
cull_back_faces: true
# Minimal-set hypotheses, scored as drawn. Measured (a second draw, best of 5 runs): 8 hypotheses
# 30/30 at 10.2 ms, none 30/30 at 9.3 ms; harder: 8 30/30 at 8.2 ms, 4 29/30, none 28/30 at 10.6 ms
# (30/30 at 11.3 ms with sigma_init_m 0.02); on the benchmark's own draw 29/30 with or without.
# 2 EM iterations per hypothesis: 30/30 at 28 ms.
hypotheses: 8
# Each hypothesis also tried turned about the template's principal axes: none; half_turns (180 deg
# about each, for descriptors that confuse heel and toe, or top and sole); rotation_group (the 24
# rotations that lay the axes along one another's lines). The oracle's descriptors need none: see don.
hypothesis_turns: none
hypothesis_iterations: 0
# How the hypotheses are ranked: descriptor (the descriptor kernels of the pairs within
# inlier_distance_m) or fitness (the fraction of vertices within it, geometry alone).
hypothesis_score: descriptor
# How many of the best-ranked hypotheses go on to convergence (and refinement); the one of best
# fitness is returned.
hypotheses_kept: 1
# The hypotheses' short EM runs on the observation averaged per voxel of this size (0: the
# observation itself); the kept ones go on with the observation itself.
hypothesis_voxel_size_m: 0
# The template's scale about the class frame's origin, a seventh unknown of multi-link's point-to-plane
# M-step (and of geometric refinement), kept within [scale_min, scale_max]; both 1: rigid. The
# oracle's descriptors are the instance's own object coordinates, which already carry its size.
scale_min: 1.0
scale_max: 1.0
# The settings above that differ for the network's descriptors (DON units: its hinge margin, 0.5,
# sets their scale). Measured with the demo's crop DON, success at 10 deg / 2 cm, true masks /
# Mask R-CNN + SLIC. The sixth and seventh sessions' numbers are on the first 30 clutter test
# images (114 shoes), among the 62 that estimate_poses scores; the ninth session's on validation
# scenes rendered for it (benchmarks/bench_don_registration.py renders them too).
don:
  # Measured, hypotheses as drawn and ranked by descriptor (the sixth session's search): sigma_descriptor
  # 0.05 0.298 / 0.105, 0.1 0.333 / 0.140, 0.2 0.272 / 0.105, 0.4 0.219 / 0.079, 0.8 0.184 / 0.061;
  # 0.4 with refine 0.237 / 0.105; Table III 0/30 at every width. A fifth of the true-mask failures
  # were shoes turned round (heel and toe, or top and sole, swapped): the hypothesis the descriptors
  # ranked best was, and EM from it does not turn a shoe back. The search below (seventh session):
  # each hypothesis also turned about the template's three principal axes, run to convergence from
  # a wide spatial kernel, ranked by fitness: 0.623 / 0.246, Table III 5/30, about 0.5 s per
  # registration. Each choice undone in turn (benchmarks/results/don_registration.json): without
  # the turns, from sigma_init_m 0.006, ranked by descriptor, sigma_descriptor 0.4 or 0.8: all lower
  # on Mask R-CNN + SLIC (0.4 is higher with true masks, 0.667, but 0/30 on Table III).
  # The search below (ninth session), chosen on 30 validation clutter scenes (render_clutter with
  # seed 5: neither the test scenes nor training scenes), success at 10 deg / 2 cm of all 226 shoes
  # with true masks / Mask R-CNN + SLIC: the seventh session's search 0.491 / 0.358, this 0.633 /
  # 0.447. Why: a /tmp diagnosis of the seventh session's search, true masks, found EM at this
  # kernel ending within 10 deg / 2 cm of the truth for only 67 % of the shoes when started *at*
  # the true pose (the descriptors' bias pulls it off), and among the failures many shoes rolled
  # 60-90 deg about their long axis, which no half-turn reaches. So: the descriptor-only pose (the
  # minimal sets added nothing once it is turned), tried at each of the 24 rotations that lay the
  # template's axes along one another's lines, 10 EM iterations each, ranked by fitness; the 3 best
  # run to convergence, each refined by geometric FilterReg from 1 cm (from the true pose it keeps
  # 98.5 % within 10 deg / 2 cm, point-to-plane ICP at 5 mm 88 %), and the best fitness returned.
  # Also measured (true masks): 6 kept 0.637; hypotheses from sigma_init_m 5 cm 0.615, 3 cm 0.597.
  # About 1.4 s per registration with true masks, 1.8 s with Mask R-CNN + SLIC (0.23 / 0.75 s
  # before); 0.36 / 0.58 s on the test scenes since the short runs see a 1.5 cm observation
  # (hypothesis_voxel_size_m, below). benchmarks/bench_don_registration.py undoes the choices one
  # at a time.
  sigma_descriptor: 0.1
  sigma_init_m: 0.1
  hypotheses: 0
  # length_axis (8 turns that keep the length on its line) here as well as in the turn check
  # (seventeenth session, Predictor, validation, shoes at least 30 % visible): true masks 0.778,
  # whole image 0.424, against 0.842 / 0.448 with the rotation group here and length_axis there.
  hypothesis_turns: rotation_group
  hypothesis_iterations: 10
  hypothesis_score: fitness
  hypotheses_kept: 3
  # The 24 short runs on the observation averaged per 1.5 cm voxel (tenth session, the same 226
  # validation shoes, true masks / Mask R-CNN + SLIC, median ms per registration): 0 (the 5 mm
  # observation itself) 0.633 / 0.447 at 1,028 / 1,638 ms; 1 cm 0.633 / 0.438 at 450 / 696 ms;
  # 1.5 cm 0.633 / 0.438 at 316 / 487 ms; 2 cm (true masks) 0.619 at 309 ms; 3 cm 0.642 at 257 ms
  # (1, 2 and 3 cm with the descriptor-only pose also from the averaged observation; two runs at a
  # time on the 2 cores).
  hypothesis_voxel_size_m: 0.015
  # The template's scale (pose/multilink.py, "Scale"): the demo's shoes are 22-32 cm long
  # (objects.procedural.length_m_range) and its template's shoe 25 cm, so 0.88-1.28 of it. Measured
  # (thirteenth session, /tmp prototype: register() on the 203 validation shoes at least 30 % visible,
  # true masks, success at 10 deg / 2 cm): rigid 0.690; 0.85-1.3 estimated in every EM run 0.709 (the
  # hypotheses' short runs from the 10 cm kernel shrink it), only in geometric refinement 0.744, in the
  # kept hypotheses' convergence and refinement 0.754; the same with 0.9-1.3 0.764 (the small shoes'
  # estimates sit at the lower bound: biased low by about 5 %). By shoe, rigid -> 0.9-1.3: the 32 cm
  # shoe 0.10 -> 0.70 (median scale 1.26, true 1.26), the 30 cm shoe 0.44 -> 0.61; the template's own
  # shoe 1.00 -> 1.00.
  scale_min: 0.9
  scale_max: 1.3
  refine: true
  refine_method: filterreg
  # The turn check (sixteenth session). With true masks on the 203 validation shoes at least 30 %
  # visible, 51 of DON's poses failed, 26 of them turned by 170-180 deg (heel for toe, upside down,
  # or on the side with the ends swapped): every shoe but the template's own failed at 6-52 %, the
  # template's shoe at 0 % (22/22). Fitness cannot tell: the truth, refined, had the higher fitness in
  # only 19 of the 51 (median 0.335 against the wrong pose's 0.365). The free-space fraction can: it
  # was lower at the truth in 50 of the 51 (median 0.035 against 0.13). A /tmp prototype of this
  # check on those 203 shoes, each registered as below and its pose tried at the 23 other turns of
  # the rotation group, each refined: 152 -> 170 successes with free_space_weight 2 (1: 162, 3: 167,
  # 4: 164); fitness alone 140, coverage alone 161; half_turns (3 turns) 160; the turns scored
  # unrefined 152 (none won). Each turn's refinement took 87 ms (median) on this slow VM: about 2 s
  # more per registration. Cheaper checks (seventeenth session; validation true masks / whole image,
  # then test scenes true masks / whole image, Predictor, shoes at least 30 % visible; the rotation
  # group 0.837 / 0.463, 0.806 / 0.403):
  # - length_axis, the 7 turns that keep the shoe's length on its line (quarter turns about it, or
  #   end for end): on the 203 validation shoes with true masks they were the only turns that ever
  #   won. 0.842 / 0.448, 0.810 / 0.363; 0.59 s per check against 1.95 s (the prototype); Table
  #   III 9/30 at 2,940 ms against 4,779 (each beside another job).
  # - the turns refined on the observation averaged per 1 cm voxel for 10 iterations, the winner
  #   again on the observation itself (a /tmp prototype, not in the code): 0.828 / 0.453, 0.810 /
  #   0.383 at 0.62 s (1.5 cm: 164 of 203 at 0.56 s; 1.5 cm and 5 iterations: 161 at 0.32 s).
  # Kept: the rotation group, best on the whole image, where several shoes share the observation.
  # registration.don.turn_check=length_axis takes a third of the time.
  turn_check: rotation_group
  # The extra templates (fuse_template.extra_scenes) tried too, for DON's descriptors (twenty-sixth
  # session; a /tmp prototype, the demo's models, first 30 validation images, 117 shoes at least
  # 30 % visible, success at 10 deg / 2 cm, median ms per registration; one template -> with shoes
  # 2 and 11 as well): true masks 0.812 -> 0.838 (183 -> 577 ms), Mask R-CNN + SLIC 0.650 -> 0.718
  # (199 -> 619 ms); with shoe 2 alone 0.829 and 0.701. Any of the three right (an upper bound):
  # 0.872 with true masks.
  extra_templates: true
# The report's final local refinement, off for the oracle's descriptors: it uses geometry alone and
# the clutter pulls it. Measured (point-to-plane ICP) with / without: 30/30 both, 1.77 / 0.69 deg
# median error; harder 27/30 / 29/30; other shoes of the class 17/30 / 23/30; feature ICP 3/30 /
# 0/30. On for DON's (above). icp: point-to-plane ICP, links up to refine_max_distance_m;
# filterreg: multi-link EM on geometry alone from refine_sigma_init_m.
refine: false
refine_method: icp
refine_max_distance_m: 0.005
refine_sigma_init_m: 0.01
refine_iterations: 30
# The turn check (pose/turn_check.py): a global registration given the frame's depth also tries the
# pose it returns (its kept pose of best fitness) turned by turn_check's rotations about the
# template's principal axes (none: no check), each refined, and returns the one of best coverage
# (the fraction of observation points within inlier_distance_m of the posed template) -
# free_space_weight x free-space fraction (the template points more than free_space_margin_m in
# front of the depth reading at their pixel) + agreement_weight x the descriptors' agreement
# (below). The oracle's descriptors know which end is which: none. For DON's, see don.
turn_check: none
# Screening the turns (twenty-fifth session; DON's check, the oracle's has none): with more turns
# than turn_check_kept, each is refined for turn_check_screen_iterations (0: none screened) and only
# the turn_check_kept of best view score in full. A wrong turn drifts on through its whole budget:
# on Table III's views the rotation group's 23 refinements ran 29 of their 30 iterations on
# average, 137 of a DON registration's 346 ms. Measured
# (the demo's models, first 30 validation images, shoes at least 30 % visible, 117; success at
# 10 deg / 2 cm, median ms per registration; every turn refined in full -> screened 3 / kept 8):
# true masks 0.812 -> 0.812 (277 -> 183 ms), Mask R-CNN + SLIC 0.632 -> 0.650 (236 -> 199 ms), the
# whole image 0.385 -> 0.393 (477 -> 313 ms); Table III 14/30 -> 16/30 (334 -> 329 ms); all 59
# validation images (203 shoes): the whole image 0.414 -> 0.414, Mask R-CNN + SLIC 0.660 -> 0.670.
# Kept 5: true masks 0.803 (191 ms), Table III 15/30 (291 ms). On the test scenes (the DAG,
# docs/measurements.md): estimate_poses 10 min 16 s -> 5 min 32 s, the whole image with DON 0.407 ->
# 0.367 (p = 0.064), Mask R-CNN + SLIC 0.629 -> 0.617, true masks 0.798 -> 0.802, Table III 14/30
# -> 16/30.
turn_check_screen_iterations: 3
turn_check_kept: 8
free_space_margin_m: 0.01
free_space_weight: 2.0
# The descriptors' agreement in the view score (thirtieth session; pose/turn_check.py): coverage
# with each observation point weighted by exp(-|d - d_v|^2 / (2 sigma_descriptor^2)), d its
# descriptor, d_v that of the posed template vertex nearest it. Many of DON's failures are poses
# turned round by more than 120 deg (on the test scenes, of the shoes at least 30 % visible, 22 of
# the 63 failures with Mask R-CNN + SLIC, 16 of them with the shoe's length reversed, which the
# coordinate channels can tell; 21 of the 34 with true masks). Chosen on the validation scenes (a
# /tmp prototype, the twenty-ninth session's models, all 59 images, 203 shoes at least 30 % visible,
# 10 deg / 2 cm; weight 0 -> 1 / 2 / 3): true masks 0.872 -> 0.892 / 0.872 / 0.842, Mask R-CNN +
# SLIC 0.749 -> 0.754 / 0.764 / 0.759, Table III 12/30 -> 13 / 13 / 15 (feature ICP 6 -> 7 / 7 / 8).
# Weight 1: the best mean of the two masked rows, and with true masks 4 shoes gained, none lost.
# Only DON's registrations run the check or pick among templates; the oracle's use neither.
agreement_weight: 1.0
# The score an image's estimates are ranked by (the BOP score, pose/turn_check.py estimate_score):
# the fitness less score_free_space_weight x the free-space fraction above (0: the fitness alone).
# BOP counts an image's n best-scoring estimates, n its shoes, and with Mask R-CNN's masks many are
# registrations of a mask over two shoes, or of a fragment, at a pose that sticks out of its shoe:
# their fitness can pass a right pose's. Chosen in the twenty-seventh session (a /tmp prototype,
# the demo's models, first 30 validation images, 117 shoes at least 30 % visible, success at 10 deg
# / 2 cm; weight 0 -> 1 / 2 / 3): DON with Mask R-CNN + SLIC 0.718 -> 0.752 / 0.769 / 0.769; at
# weight 2, DON with true masks 0.838 -> 0.838 and the whole image 0.556 -> 0.556, the oracle with
# Mask R-CNN + SLIC 0.906 -> 0.915. Kept: 2, the turn check's own weight.
score_free_space_weight: 2.0
# The rest of a mask (pose/mask_rest.py): the demo's Mask R-CNN gives touching shoes one mask (74
# of its 257 detections on the validation clutter scenes cover more than half of two shoes), and
# one registration finds one of them. After each registration, the mask's pixels farther than
# mask_rest_distance_m from the posed template (all its points) are registered again when their
# observation keeps mask_rest_min_fraction of the first's points, for mask_rest_rounds rounds.
# Chosen on the 30 validation clutter scenes (render_clutter seed 5, 203 shoes at least 30 %
# visible), Mask R-CNN + SLIC, multi-link, success at 10 deg / 2 cm (a /tmp prototype, twelfth
# session). DON: no rest 0.453; 1.5 cm, fraction 0.3: 0.502 (175 more registrations); 1.5 cm, 0.5:
# 0.498 (93 more). Oracle, no rest 0.709; distance 1 / 1.5 / 2 cm, each at fraction 0.2 / 0.3 / 0.5:
# 0.714 / 0.709 / 0.729, 0.724 / 0.729 / 0.744, 0.729 / 0.729 / 0.739. A second round (the rest's
# rest; a prototype that kept the first observation's points and descriptors instead of observing
# the rest's pixels anew, Mask R-CNN + SLIC with DON, Mask R-CNN with the oracle): DON 0.488 ->
# 0.483, oracle 0.744 -> 0.759. Kept: 1.5 cm (1.5 inlier distances) and 0.3, DON's best; the rest of
# a mask over two shoes is the smaller shoe's share of it, below 0.5 unless the first pose took the
# smaller one. Rounds, once duplicates are dropped and the table taken out (fourteenth session, the
# 59 validation images, Predictor): 1 -> 2 takes the oracle 0.916 -> 0.941 and leaves DON at 0.596
# (a rest that finds its shoe again is now dropped as a duplicate instead of taking another's place);
# on the test scenes (fifteenth session, Predictor, 248 shoes) the whole image 0.214 -> 0.282 with DON
# and 0.419 -> 0.565 with the oracle, true masks unchanged (0.754 DON, 0.996 oracle).
mask_rest_rounds: 2
mask_rest_distance_m: 0.015
mask_rest_min_fraction: 0.3
# Duplicates (pose/duplicates.py): an estimate whose object-frame origin lies within
# duplicate_distance_m of a better-scoring estimate's in the same image is a second estimate of that
# shoe and is dropped (0: all kept). On the validation scenes' ground truth no two shoes' origins lie
# closer than 7.1 cm (5th percentile 8.7 cm), while half of Mask R-CNN + SLIC's estimates (oracle
# descriptors) lie within 3 cm of a better one and 0.6 % at 3-5 cm.
duplicate_distance_m: 0.04
# The extra templates of fuse_template.extra_scenes registered too, the pose of best view score kept
# (the turn check's score): off for the oracle's descriptors, which fit every shoe (see don).
extra_templates: false
seed: 0
