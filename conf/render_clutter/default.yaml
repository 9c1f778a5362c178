# Cluttered test scenes in the BOP layout: shoes dropped onto the table and onto each other.
num_scenes: 30  # scenes
objects_range: [1, 7]  # shoes per scene, drawn uniformly
views_range: [1, 3]  # camera views per scene
seed: 2
on_side_prob: 0.3  # probability that a shoe lies on its side
spread_m: 0.12  # spread of the drop positions on the table (m)
distractors_range: [0, 0]  # non-shoe objects dropped among the shoes (synth/distractors.py), none in test scenes
orbit:
  distance_m_range: [0.5, 0.9]  # camera distance to the target (m)
  elevation_deg_range: [35.0, 80.0]  # camera elevation above the table (deg)
  target_jitter_m: 0.02  # random offset of the orbit's target (m)
