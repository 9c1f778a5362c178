# Single-shoe scenes in the Dense Object Nets layout: one shoe at a random resting pose, seen from
# views_per_scene cameras orbiting it. Masks are made as DON made them: what lies more than
# mask_height_m above the known table plane, inside a box of half-size mask_box_half_size_m.
num_scenes: 24
views_per_scene: 30
seed: 1
on_side_prob: 0.2
orbit:
  distance_m_range: [0.4, 0.9]
  elevation_deg_range: [25.0, 75.0]
  target_jitter_m: 0.02
mask_height_m: 0.005
mask_box_half_size_m: 0.25
