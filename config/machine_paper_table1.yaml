# The paper's "practical" machine (its Table 1; docs/model.md). Several values lie
# outside the docs/model.md tolerance bands. Format: rps_calib/io/machine_file.py (mm, deg, s).
parameters:
  d1x: 4.75
  d1y: 1.15
  d1z: 0.0
  d2x: 2.42
  d2y: 4.45
  d2z: 0.0
  d3x: 2.28
  d3y: 0.09
  d3z: 0.0
  dr12: 2.22
  dr23: 3.07
  dr31: 3.95
  dl1: 0.87
  dl2: 0.82
  dl3: 0.85
  a1: 0.03
  a2: 0.08
  a3: 0.08
  xf: 5.0
  yf: 5.0
  zf: 0.0
geometry: {base_radius: 200.0, platform_radius: 140.0, focus_offset: 244.0, measuring_plane: 1015.0,
  highest_plane: 1215.0}
limits: {stroke_min: 730.0, stroke_max: 1040.0, table_travel: 150.0, tilt_max_deg: 21.0}
speeds: {leg: 10.0, table: 25.0}
planes:
- nominal: 1015.0
  'true': 1015.0
- nominal: 1215.0
  'true': 1215.0
operator_noise: gauss:0.2
noise_seed: 0
probe: {contact_tolerance: 0.005, travel: 10.0}
initial:
  legs: [750.0, 750.0, 750.0]
  table: [0.0, 0.0]
