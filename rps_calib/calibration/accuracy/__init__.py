"""Accuracy of a kinematic model: scored against a truth, predicted, verified.

The score against a known truth (``evaluation``), the predicted grid-maximum error of an
identified model (``prediction``), and held-out residuals on a real machine
(``verification``). Builds on :mod:`~rps_calib.calibration.campaign`.
"""
