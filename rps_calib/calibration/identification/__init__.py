"""Identification of the 21 kinematic parameters from a measurement set.

:func:`~rps_calib.calibration.identification.estimate.identify` (``estimate``) over its
options and result (``types``), the residual problem (``residual_problem``), the
identifiable directions (``identifiability``), gross-error rejection (``rejection``), the
least-squares fits (``fitting``) and the 24-parameter leg-scale model (``leg_scale``).
Builds on :mod:`~rps_calib.calibration.campaign` and
:mod:`~rps_calib.calibration.accuracy`.
"""
