# Shared by render_single and render_clutter. Intrinsics: a PrimeSense/Kinect-like camera
# (fx = fy = 525 at 640x480) scaled to the image size; the profiles set the size.
camera:
  width: 320
  height: 240
  fx: 262.5
  fy: 262.5
  cx: 159.5
  cy: 119.5
sensor:
  enabled: true
  noise_base_m: 0.0012
  noise_quadratic_m: 0.0019
  grazing_angle_deg: 80.0
  edge_jump_m: 0.02
  edge_dropout_prob: 0.5
  quantisation_m: 0.001
lighting:
  ambient_range: [0.25, 0.45]
  intensity_range: [0.55, 0.95]
  elevation_deg_range: [30.0, 80.0]
  shadows: true
table_size_m: 2.0
background_rgb: [200, 205, 210]
rgb_noise_std: 2.0
