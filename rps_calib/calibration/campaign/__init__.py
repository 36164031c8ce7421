"""Measurement campaigns: what is measured, and the machine it is measured on.

Records and pose designs (``measurements``), the operator's alignment noise (``noise``),
a real machine's imperfections outside the model (``imperfections``), the measurement
procedure without ROS (``procedure``), the simulated machine's physics (``machine_sim``)
and the simulated campaign (``simulation``). Builds on :mod:`rps_calib.model` only.
"""
