"""Branch and limit checks of FK and IK rows: the :class:`~rps_calib.model.status.Status`
flags from the computed legs and pose.

The assembly branch (``docs/model.md``): every leg leans inwards without
crossing the machine axis (``h_min_i < h_i < 0``, h_i the leg's horizontal
component along u_i, mm), every spherical joint is above the base (``v_i > 0``)
and the platform normal points up (``K_z > 0``). Limits: leg inputs within
[stroke_min, stroke_max] mm, tilt of K from z within tilt_max, IK table offset
within the table travel.
"""
import math

import numpy as np

from rps_calib.model.status import Status


def on_branch(h, v, kz, h_min):
    """True where the legs ``h``, ``v`` (three columns each, mm) and ``kz`` are on the branch.

    Python floats or numpy columns alike; NaN is off the branch.
    """
    ok = kz > 0.0
    for i in range(3):
        ok = ok & (h[i] < 0.0) & (h[i] > h_min[i]) & (v[i] > 0.0)
    return ok


def fk_status(s, hv, kz, converged, h_min, limits):
    """(N,) int status of FK rows.

    Parameters
    ----------
    s : (N, 3) leg inputs, mm.
    hv : (N, 6) leg components h_i then v_i, mm.
    kz : (N,) K_z of the platform frame.
    converged : (N,) bool, Newton's last step within the tolerance.
    h_min : (3,) lower bounds of h_i (joint on its own side of the axis), mm.
    limits : MachineLimits or None
        None: branch checks only. Else ``OUT_OF_STROKE`` on every row and
        ``TILT_LIMIT`` on rows with a valid pose.
    """
    with np.errstate(invalid='ignore'):
        branch = on_branch(hv[:, :3].T, hv[:, 3:].T, kz, h_min)
        status = np.where(converged, np.where(branch, 0, int(Status.OFF_BRANCH)),
                          int(Status.NOT_CONVERGED))
        if limits is not None:
            valid = status == 0
            status |= np.where(_out_of_stroke(s, limits), int(Status.OUT_OF_STROKE), 0)
            status |= np.where(valid & (kz < math.cos(limits.tilt_max)),
                               int(Status.TILT_LIMIT), 0)
    return status


def ik_status(legs, offset, hv, kz, solvable, h_min, limits):
    """(N,) int status of IK rows.

    Parameters
    ----------
    legs : (N, 3) leg inputs, mm; offset : (N, 2) table offset, mm.
    hv, kz, h_min : as for :func:`fk_status`.
    solvable : (N,) bool, the closed form has a real root.
    limits : MachineLimits or None
        None: branch checks only. Else ``OUT_OF_STROKE`` and ``TABLE_TRAVEL`` on
        rows with a valid pose, ``TILT_LIMIT`` on every row (the axis is the target).
    """
    with np.errstate(invalid='ignore'):
        branch = on_branch(hv[:, :3].T, hv[:, 3:].T, kz, h_min)
        status = np.where(solvable, np.where(branch, 0, int(Status.OFF_BRANCH)),
                          int(Status.NO_SOLUTION))
        if limits is not None:
            valid = status == 0
            status |= np.where(valid & _out_of_stroke(legs, limits),
                               int(Status.OUT_OF_STROKE), 0)
            status |= np.where(kz < math.cos(limits.tilt_max), int(Status.TILT_LIMIT), 0)
            table_bad = valid & (np.abs(offset) > limits.table_travel).any(axis=1)
            status |= np.where(table_bad, int(Status.TABLE_TRAVEL), 0)
    return status


def _out_of_stroke(s, limits):
    return (s.min(axis=1) < limits.stroke_min) | (s.max(axis=1) > limits.stroke_max)
