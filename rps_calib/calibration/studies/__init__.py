"""Monte Carlo studies over machines and noise seeds.

The paper's numerical study (``paper_study``), calibrated accuracy against imperfection
level (``imperfection_study``) and the coverage of the predicted accuracy and calibrating
to a target (``target_study``). The last layer of :mod:`rps_calib.calibration`.
"""
