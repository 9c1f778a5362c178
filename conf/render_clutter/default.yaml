# Cluttered test scenes in the BOP layout: objects_range shoes (drawn uniformly), dropped onto the
# table and onto each other, each scene seen from views_range cameras.
num_scenes: 30
objects_range: [1, 7]
views_range: [1, 3]
seed: 2
on_side_prob: 0.3
spread_m: 0.12
distractors_range: [0, 0]  # non-shoe objects dropped among the shoes (synth/distractors.py), none in test scenes
orbit:
  distance_m_range: [0.5, 0.9]
  elevation_deg_range: [35.0, 80.0]
  target_jitter_m: 0.02
