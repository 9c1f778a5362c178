# Single-shoe scenes in the DON layout: one resting shoe, cameras orbiting it, DON-style masks.
num_scenes: 24  # scenes (shoes in contiguous blocks of scenes)
views_per_scene: 30  # camera views per scene
seed: 1
on_side_prob: 0.2  # probability that the shoe lies on its side
orbit:
  distance_m_range: [0.4, 0.9]  # camera distance to the target (m)
  elevation_deg_range: [25.0, 75.0]  # camera elevation above the table (deg)
  target_jitter_m: 0.02  # random offset of the orbit's target (m)
mask_height_m: 0.005  # DON mask: what lies more than this above the table plane (m)
mask_box_half_size_m: 0.25  # DON mask: inside a box of this half-size around the shoe (m)
