# Shared by every rendering stage; intrinsics of a PrimeSense-like camera (fx = fy = 525 at 640x480) scaled to the size.
camera:
  width: 320  # px
  height: 240  # px
  fx: 262.5  # focal length (px)
  fy: 262.5  # focal length (px)
  cx: 159.5  # principal point (px, pixel centres at integers)
  cy: 119.5  # principal point (px)
sensor:
  enabled: true  # the depth sensor model (false: exact depth)
  noise_base_m: 0.0012  # axial noise sigma at 0.4 m (m)
  noise_quadratic_m: 0.0019  # axial noise growth: sigma = base + this x (z - 0.4 m)^2 (m)
  grazing_angle_deg: 80.0  # readings lost beyond this angle to the surface normal (deg)
  edge_jump_m: 0.02  # a depth jump larger than this is an edge (m)
  edge_dropout_prob: 0.5  # probability of losing a reading next to an edge
  quantisation_m: 0.001  # depth quantisation step (m)
lighting:
  ambient_range: [0.25, 0.45]  # ambient term, drawn per view
  intensity_range: [0.55, 0.95]  # directional light intensity, drawn per view
  elevation_deg_range: [30.0, 80.0]  # light elevation above the table (deg)
  shadows: true  # cast shadows
table_size_m: 2.0  # side of the square table (m)
background_rgb: [200, 205, 210]  # colour where no surface is hit (sRGB)
rgb_noise_std: 2.0  # Gaussian RGB noise (8-bit levels)
