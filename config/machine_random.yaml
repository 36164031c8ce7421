# A random machine: true error parameters drawn uniformly within ±scale x the docs/model.md
# tolerance bands from the seed (the seed also drives the operator's alignment errors).
# Keys not given take their defaults (rps_calib/io/machine_file.py). mm, deg, s.
random:
  seed: 7
  scale: 1.0
operator_noise: gauss:0.2
speeds: {leg: 10.0, table: 25.0}
probe: {contact_tolerance: 0.005, travel: 10.0}
