"""The machine model: nominal geometry, the 21 error parameters, kinematics, Jacobians.

Imports nothing of the rest of :mod:`rps_calib` and no ROS package. Units: mm and
degrees at this interface (radians inside), frames as in ``docs/model.md``.
"""

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import (KinematicsError, Status, axis_from_tilt_azimuth,
                                        forward, home_legs, inverse, tilt_azimuth_from_axis)
from rps_calib.model.parameters import PARAM_NAMES, TOLERANCES, ParameterSet

__all__ = ['Geometry', 'MachineLimits', 'focus_jacobians', 'KinematicsError', 'Status',
           'axis_from_tilt_azimuth', 'forward', 'home_legs', 'inverse',
           'tilt_azimuth_from_axis', 'PARAM_NAMES', 'TOLERANCES', 'ParameterSet']
