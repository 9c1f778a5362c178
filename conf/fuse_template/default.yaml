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
