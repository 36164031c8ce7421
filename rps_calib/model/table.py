"""Where the model puts the X-Y table: positions relative to a touched-off home.

The table origin of a plane is the mark made at its home (``docs/model.md``): the legs
touched off with equal inputs ``s_home`` and the table then at ``T_home``. With the
kinematic parameters ``params`` the mark lies under the focus at leg inputs ``s`` when the
table stands at

    ``T(s) = T_home + F̂_xy(s) - F̂_xy(s_home)``

(:func:`model_table`; ``F̂`` the model's forward kinematics), and a point ``target_xy`` of
the table (from the mark) lies under it at ``T(s) - target_xy`` (:func:`focus_move`, the
table and leg targets of a focus goal). Before a plane is homed, :func:`predicted_home`
gives the home the model expects (the predicted equal legs, the table at its zero), so
that a goal can be judged before anything moves (:func:`check_poses` for measuring poses).
Base frame, mm.
"""
import dataclasses

import numpy as np

from rps_calib.model.forward_kinematics import forward
from rps_calib.model.geometry import Geometry
from rps_calib.model.inverse_kinematics import home_legs as equal_home_legs, inverse
from rps_calib.model.status import KinematicsError


class OutOfReach(ValueError):
    """A focus target the machine cannot reach; the message names the limit."""


@dataclasses.dataclass(frozen=True)
class FocusMove:
    """The targets of one focus motion.

    Attributes
    ----------
    legs : (3,) leg inputs s_i, mm.
    table : (2,) table x, y, mm (machine table coordinates).
    """

    legs: np.ndarray
    table: np.ndarray


def model_table(params, home_legs, home_table, legs, geometry=Geometry()):
    """Table x, y (mm) that put a plane's mark under the focus at ``legs`` by the model.

    ``T_home + F̂_xy(s) - F̂_xy(s_home)``.

    Parameters
    ----------
    params : ParameterSet or None
        The model (None: nominal).
    home_legs : (3,) array_like
        Leg inputs of the plane's touched-off home, mm.
    home_table : (2,) array_like
        Table x, y at the home (the mark), mm.
    legs : (3,) or (N, 3) array_like
        Leg inputs, mm.
    geometry : Geometry

    Returns
    -------
    numpy.ndarray
        (2,) for one row of ``legs``, else (N, 2), mm.

    Raises
    ------
    KinematicsError
        If the forward kinematics of the home or of a row of ``legs`` has no solution.
    """
    legs = np.asarray(legs, float)
    rows = np.atleast_2d(legs)
    fk = forward(params, np.vstack([np.asarray(home_legs, float).reshape(1, 3), rows]),
                 geometry)
    if not fk.ok.all():
        bad = np.flatnonzero(~fk.ok)
        raise KinematicsError(f'model table: no forward kinematics for the '
                              f'{"home" if bad[0] == 0 else f"leg row {bad[0] - 1}"}: '
                              f'{fk.messages[bad[0]]}', fk.status, bad)
    table = np.asarray(home_table, float) + fk.focus[1:, :2] - fk.focus[0, :2]
    return table[0] if legs.ndim == 1 else table


def predicted_home(params, plane, geometry=Geometry()):
    """The home the model expects on ``plane`` (mm) before it is touched off.

    Returns
    -------
    (legs (3,), table (2,))
        The model's equal home legs (:func:`~rps_calib.model.inverse_kinematics.home_legs`)
        and the table at its zero, mm.

    Raises
    ------
    KinematicsError
        If no equal-leg pose puts the focus on ``plane``.
    """
    return equal_home_legs(params, plane, geometry), np.zeros(2)


def focus_move(params, target, axis, home_legs, home_table, geometry, limits):
    """Leg and table targets that put the focus on ``target`` along ``axis``.

    Parameters
    ----------
    params : ParameterSet or None
        The model (the active set).
    target : (3,) array_like
        x, y from the mark of the measuring plane (table coordinates) and the focus height
        z, mm.
    axis : (3,) array_like
        Unit focus axis.
    home_legs, home_table : array_like
        The home on the measuring plane (touched off, or :func:`predicted_home`), mm.
    geometry : Geometry
    limits : MachineLimits
        Stroke, tilt and table travel.

    Returns
    -------
    FocusMove
        Legs by the hybrid IK (the table offset of the IK is ignored: the table goes to
        ``T_home + F̂_xy(s) - F̂_xy(s_home) - target_xy``).

    Raises
    ------
    OutOfReach
        When the IK has no solution within the stroke and tilt, or the table would leave
        its travel; the message names the limit.
    """
    target = np.asarray(target, float)
    ik = inverse(params, target[2], axis, geometry=geometry, limits=limits)
    if not ik.ok[0]:
        raise OutOfReach(f'unreachable: {ik.messages[0]}')
    legs = ik.legs[0]
    try:
        table = model_table(params, home_legs, home_table, legs, geometry) - target[:2]
    except KinematicsError as exc:
        raise OutOfReach(f'unreachable: {exc}') from None
    if (np.abs(table) > limits.table_travel).any():
        raise OutOfReach(f'unreachable: the table would need {table.round(3).tolist()} mm, '
                         f'beyond the travel ±{limits.table_travel:g} mm')
    return FocusMove(legs, table)


def check_poses(params, planes, axes, geometry, limits, table_margin=0.0):
    """Raise :class:`OutOfReach` unless the model reaches every measuring pose.

    Judged before anything moves, with the home the model predicts on each plane
    (:func:`predicted_home`): the equal home legs within the stroke; each pose (the focus
    on its plane along its axis, the plane's mark under it) with its legs within the
    stroke and its tilt within ``tilt_max`` (the hybrid IK) and its model table within the
    travel less ``table_margin`` (mm, e.g. a pre-position offset).

    Parameters
    ----------
    params : ParameterSet or None
    planes : (N,) array_like
        Plane per pose, mm.
    axes : (N, 3) array_like
        Unit focus axis per pose.
    geometry : Geometry
    limits : MachineLimits
    table_margin : float

    Raises
    ------
    OutOfReach
        Naming the first pose (0-based index) that is out of reach and the limit.
    """
    planes = np.asarray(planes, float).reshape(-1)
    axes = np.asarray(axes, float).reshape(-1, 3)
    travel = limits.table_travel - table_margin
    beyond = (f'beyond the travel ±{limits.table_travel:g} mm'
              + (f' less {table_margin:g} mm' if table_margin else ''))
    for plane in dict.fromkeys(planes.tolist()):
        rows = np.flatnonzero(planes == plane)
        try:
            legs, table = predicted_home(params, plane, geometry)
        except KinematicsError as exc:
            raise OutOfReach(f'pose {rows[0]}: no home on plane {plane:g} mm: {exc}') from None
        if not limits.stroke_min <= legs[0] <= limits.stroke_max:
            raise OutOfReach(f'pose {rows[0]}: the home on plane {plane:g} mm needs the leg '
                             f'input {legs[0]:.3f} mm, outside the stroke '
                             f'[{limits.stroke_min:g}, {limits.stroke_max:g}] mm')
        ik = inverse(params, np.full(len(rows), plane), axes[rows], geometry=geometry,
                     limits=limits)
        if not ik.ok.all():
            i = int(np.flatnonzero(~ik.ok)[0])
            raise OutOfReach(f'pose {rows[i]}: unreachable: {ik.messages[i]}')
        try:
            tables = model_table(params, legs, table, ik.legs, geometry)
        except KinematicsError as exc:
            raise OutOfReach(f'pose {rows[0]} on plane {plane:g} mm: unreachable: {exc}') \
                from None
        out = np.flatnonzero((np.abs(tables) > travel).any(axis=1))
        if len(out):
            raise OutOfReach(f'pose {rows[out[0]]}: unreachable: the table would need '
                             f'{tables[out[0]].round(3).tolist()} mm, {beyond}')
