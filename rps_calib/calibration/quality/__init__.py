"""Quality of the machine and of its measuring chain.

Noise qualification before calibrating (``qualification``), the adequacy check of a fit
(``adequacy``) and the ISO 9283-style acceptance test (``acceptance``). Builds on
:mod:`~rps_calib.calibration.identification` and the layers before it.
"""
