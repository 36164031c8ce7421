"""Measurement campaigns and what is computed from them.

Measurement records and noise models, pose designs, the simulated campaign, the
identification of the 21 parameters, the accuracy score, held-out verification and the
noise study. Builds on :mod:`rps_calib.model` only; no ROS package.
"""
