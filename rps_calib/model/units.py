"""Units at the boundaries, in one place.

ROS messages carry SI units (REP 103: metres, radians); files, the command line
and reports carry millimetres and degrees; the library computes in millimetres
and radians ("vector units" of a parameter vector: mm, and rad for a1 a2 a3;
:func:`~rps_calib.model.parameters.to_file_units` gives mm and degrees). See
``docs/model.md``.
"""
import numpy as np

from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_NAMES

MM_PER_M = 1000.0
M_PER_MM = 1e-3

#: Scale from vector units (mm, rad) to message units (m, rad), per parameter.
_TO_SI = np.array([1.0 if n in ANGLE_PARAMS else M_PER_MM for n in PARAM_NAMES])


def vector_to_si(vector):
    """(21,) vector units (mm, rad) -> list of 21 floats in message units (m, rad)."""
    return [float(v) for v in np.asarray(vector, dtype=float) * _TO_SI]


def vector_from_si(values):
    """21 message-unit values (m, rad) -> (21,) array in vector units (mm, rad)."""
    return np.asarray(values, dtype=float) / _TO_SI
