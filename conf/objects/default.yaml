# The object class. procedural: generate num_objects shoes from seed. mesh_dir: use every
# .ply/.obj file in mesh_dir (sorted by name), scaled by mesh_scale_to_m, each already in the
# class's object frame orientation (x heel->toe, z up out of the sole); shoepose re-centres them.
source: procedural
num_objects: 12
seed: 0
mesh_dir: null
mesh_scale_to_m: 1.0
procedural:
  length_m_range: [0.22, 0.32]
  width_ratio_range: [0.34, 0.42]
  height_ratio_range: [0.30, 0.45]
  voxel_size_m: 0.0025
