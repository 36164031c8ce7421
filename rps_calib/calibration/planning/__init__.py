"""Which poses to measure: designs, and measuring until the accuracy is proven.

Pose designs (``design``) and sequential pose selection with a stopping rule
(``sequential``). Builds on :mod:`~rps_calib.calibration.identification` and the layers
before it.
"""
