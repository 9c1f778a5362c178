# The object class: num_objects procedural shoes, or every .ply/.obj of mesh_dir (x heel to toe, z up out of the sole).
class_name: shoe  # one object of the class, in titles, tables and logs
source: procedural  # procedural or mesh_dir
num_objects: 12  # shoes generated
seed: 0
mesh_dir: null  # folder of the user's meshes (source: mesh_dir), sorted by name
mesh_scale_to_m: 1.0  # factor from the mesh files' unit to metres
procedural:
  length_m_range: [0.22, 0.32]  # shoe length (m)
  width_ratio_range: [0.34, 0.42]  # width over length
  height_ratio_range: [0.30, 0.45]  # height over length
  voxel_size_m: 0.0025  # meshing voxel (m)
symmetry:
  detect: true  # find each model's turns about its x, y, z axes that look the same
  distance_fraction: 0.01  # surface moved by a symmetry within this fraction of the diameter
  colour_tolerance: 0.1  # and its colours within this (sRGB, 0-1)
  given: {}  # {mesh file name: {symmetries_discrete: [[16 numbers, mm]], symmetries_continuous: [{axis, offset}]}}
