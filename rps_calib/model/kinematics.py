"""Forward and hybrid inverse kinematics of the 3-RPS machine, batched over poses: the
public names in one place.

Exactly the model of ``docs/model.md``. Base frame: origin at the centre of the
base circle, z up; millimetres and radians throughout (degrees only at the
file/CLI boundary). The code lives by concern in

* :mod:`rps_calib.model.status`: :class:`Status` bit flags per row (0 = OK), their
  names, :class:`KinematicsError` and the row messages;
* :mod:`rps_calib.model.machine`: the constants of one (parameters, geometry) pair
  and the validation of array inputs;
* :mod:`rps_calib.model.forward_kinematics`: :func:`forward` (FK), leg inputs -> vertices,
  platform frame and focus, by Newton on the leg angles;
* :mod:`rps_calib.model.inverse_kinematics`: :func:`inverse` (hybrid IK, closed form) and
  :func:`home_legs`;
* :mod:`rps_calib.model.limits`: the assembly-branch and machine-limit checks.

Every row carries a :class:`Status` and a message; rows with no solution on the
assembly branch hold NaN *and* a nonzero status. The assembly branch: legs
lean inwards without crossing the machine axis, spherical joints above the
base and ``K_z > 0`` (without the axis condition a second mode, every joint
past the axis and the platform turned by ~180 deg, would also pass).

Examples
--------
>>> res = forward(ParameterSet.nominal(), [800.0, 850.0, 900.0])
>>> np.round(res.focus[0], 4)
array([  85.0204,   54.4414, 1069.4395])
>>> ik = inverse(None, 1015.0, axis_from_tilt_azimuth(np.radians(20.0), 0.0))
>>> np.round(ik.legs[0], 4)
array([741.4017, 811.8765, 811.8765])
"""
from rps_calib.model.forward_kinematics import FK_MAX_ITER, FK_TOL, FKResult, forward
from rps_calib.model.inverse_kinematics import (
    AXIS_NORM_TOL, IKResult, axis_from_tilt_azimuth, home_legs, inverse, tilt_azimuth_from_axis)
from rps_calib.model.machine import machine
from rps_calib.model.status import STATUS_NAMES, KinematicsError, Status, status_name

__all__ = ['FK_MAX_ITER', 'FK_TOL', 'FKResult', 'forward', 'AXIS_NORM_TOL', 'IKResult',
           'axis_from_tilt_azimuth', 'home_legs', 'inverse', 'tilt_azimuth_from_axis',
           'machine', 'STATUS_NAMES', 'KinematicsError', 'Status', 'status_name']
