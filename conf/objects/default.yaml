# The object class: num_objects procedural shoes, or every .ply/.obj of mesh_dir (x heel to toe, z up out of the sole).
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
