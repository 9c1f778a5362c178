# The class template: TSDF fusion of one single-shoe scene (the report used ElasticFusion), the
# table removed, resampled to num_points points with normals, each coloured with the mean DON
# descriptor of the views that see it.
scene: 0
frames: 30
voxel_size_m: 0.002
sdf_trunc_m: 0.008
max_depth_m: 1.5
use_rendered_depth: false
table_distance_m: 0.004
num_points: 2000
visibility_margin_m: 0.005
seed: 0
# Extra templates, other shoes of the class fused the same way (registration.extra_templates): the
# single-shoe scenes of shoes 2 and 11, the best of bench_template's "Which shoe" after the first
# (docs/measurements.md, Benchmarks). Any of three templates right would take the first 30
# validation images with true masks from 0.812 to 0.872 (shoes at least 30 % visible); the view
# score's pick gets 0.838.
extra_scenes: [2, 20]
