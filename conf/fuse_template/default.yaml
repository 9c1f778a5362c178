# The class template: TSDF fusion of one single-shoe scene, resampled, each point coloured with DON descriptors.
scene: 0  # index of the single-shoe scene fused
frames: 30  # evenly spaced frames fused
voxel_size_m: 0.002  # TSDF voxel (m)
sdf_trunc_m: 0.008  # TSDF truncation distance (m)
max_depth_m: 1.5  # depth readings beyond this are ignored (m)
use_rendered_depth: false  # fuse the noise-free rendered depth instead of the sensor's
table_distance_m: 0.004  # fused surface within this of the table plane removed (m)
num_points: 2000  # template points after Poisson-disk resampling
visibility_margin_m: 0.005  # depth test of a point's visibility in a view, when colouring (m)
seed: 0  # the resampling's draws
extra_scenes: [2, 20]  # further single-shoe scenes fused as extra templates (scenes 2 and 20: shoes 2 and 11)
