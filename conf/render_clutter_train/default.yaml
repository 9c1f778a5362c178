# Clutter scenes of the composite train split's shoes, for training Mask R-CNN; placement follows render_clutter.
num_scenes: 1000  # scenes rendered (0: composites alone, as the report)
seed: 4
objects_range: ${render_clutter.objects_range}
views_range: ${render_clutter.views_range}
on_side_prob: ${render_clutter.on_side_prob}
spread_m: ${render_clutter.spread_m}
distractors_range: [1, 5]  # non-shoe objects per scene, never annotated
orbit:
  distance_m_range: ${render_clutter.orbit.distance_m_range}
  elevation_deg_range: ${render_clutter.orbit.elevation_deg_range}
  target_jitter_m: ${render_clutter.orbit.target_jitter_m}
