# rps_calib realistic machine: the demo machine's true parameters
# (config/machine_demo.yaml, random_machine(29)) plus the imperfections of a real machine
# outside the 21-parameter model (rps_calib/calibration/campaign/imperfections.py). Values:
# - repeatability 0.005 mm (sigma) per leg and table axis: the positioning repeatability
#   of a ground C5 ball screw with a rotary encoder is about +-0.005 mm (ISO 3408-3 class).
# - backlash 0.02 mm per axis: a single-nut ball screw with light preload loses about
#   0.01-0.02 mm on reversal (elastic lost motion of nut and bearings).
# - leg scale error 100 / -60 / 40 ppm: lead error of a C5-C7 screw (up to about
#   0.05 mm per 300 mm = 170 ppm) plus thermal expansion of steel (11.5 ppm/K), here a few
#   kelvin; 2000 ppm would be a wrong screw lead.
# - probe trigger repeatability 0.01 mm (sigma): a simple ball-end contact switch, not a
#   metrology touch-trigger probe (those repeat to about 0.001 mm).
# - pre-travel 0: assumed compensated by the probe's calibration; it shifts every record by
#   the same depth along z, which repetition cannot reveal (see docs).
# Format: rps_calib/io/machine_file.py (mm, deg, s, ppm).
parameters:
  d1x: -1.7998121185837244
  d1y: 0.025289194285797567
  d1z: 0.019234029629711547
  d2x: -0.9391871442511559
  d2y: -1.4831134205926637
  d2z: -0.4792689674231341
  d3x: -0.42468815630536705
  d3y: -0.47908559249368166
  d3z: -0.4765480466599985
  dr12: -0.5235765227094977
  dr23: 0.5762127875969572
  dr31: 0.23519076365933578
  dl1: 0.9655866528942505
  dl2: 0.7222237582895688
  dl3: 0.2628583926645611
  a1: -0.03135079030488237
  a2: 0.03418942613263198
  a3: -0.007874683366016745
  xf: -4.715934850993795
  yf: 4.522404087303549
  zf: 4.438336723172844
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
noise_seed: 29
probe: {contact_tolerance: 0.005, travel: 10.0}
initial:
  legs: [750.0, 750.0, 750.0]
  table: [0.0, 0.0]
imperfections:
  repeatability:
    legs: [0.005, 0.005, 0.005]
    table: [0.005, 0.005]
  backlash:
    legs: [0.02, 0.02, 0.02]
    table: [0.02, 0.02]
  leg_scale_ppm: [100.0, -60.0, 40.0]
  probe: {repeatability: 0.01, pretravel: 0.0}
