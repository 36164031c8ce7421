"""The controller's focus action ``/rps/move_focus`` (MoveFocus).

Target in table coordinates [m] (x, y from the table origin, the mark made at home on the
measuring plane; z = focus height) and the focus axis. The legs and the table come from
:func:`rps_calib.model.table.focus_move` with the active set: the legs by the hybrid IK,
the table to ``table_home + F_xy(s) - F_xy(s_home) - target_xy`` (model focus, touched-off
home legs). Homes on the measuring plane first if it has not. A target the machine cannot
reach (stroke, tilt, the table's travel, judged with the home the model predicts when the
plane is not homed yet) is refused ``OUT_OF_RANGE`` naming the limit before anything
moves. Feedback: fraction of the motion.
"""
import numpy as np

from rps_calib.calibration.campaign import procedure
from rps_calib.model import bounds
from rps_calib.model.kinematics import AXIS_NORM_TOL, KinematicsError
from rps_calib.model.table import focus_move, OutOfReach, predicted_home
from rps_calib.nodes.common import quiet_on_shutdown
from rps_calib.nodes.controller_actions import ControllerActions
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.suite import names
from rps_calib_msgs.action import MoveFocus

R = MoveFocus.Result


def check_focus_goal(goal):
    """The (target mm, axis) of a MoveFocus goal; raise ValueError naming the field."""
    t = np.array([goal.target.x, goal.target.y, goal.target.z]) * MM_PER_M
    k = np.array([goal.axis.x, goal.axis.y, goal.axis.z])
    if not (np.isfinite(t).all() and np.isfinite(k).all()):
        raise ValueError(f'target {t.tolist()} mm / axis {k.tolist()} not finite')
    bounds.check_magnitude('target', t, bounds.LENGTH_MAX, 'mm')
    bounds.check_magnitude('axis', k, bounds.AXIS_COMPONENT_MAX, '')
    if abs(np.linalg.norm(k) - 1.0) > AXIS_NORM_TOL:
        raise ValueError(f'axis {k.tolist()} has norm {np.linalg.norm(k):.9g}, expected a '
                         'unit vector')
    return t, k


class FocusAction(ControllerActions):
    """``/rps/move_focus`` on a :class:`~rps_calib.nodes.controller.ControllerNode`."""

    def __init__(self, node, callback_group):
        super().__init__(node)
        self._server = self.serve(MoveFocus, names.MOVE_FOCUS, self.move_focus_callback,
                                  callback_group)

    @quiet_on_shutdown(MoveFocus.Result)
    def move_focus_callback(self, goal_handle):
        """MoveFocus (see the module docstring)."""
        result = MoveFocus.Result()
        try:
            target, axis = check_focus_goal(goal_handle.request)
        except ValueError as exc:
            return self.node._end(goal_handle, result, R.INVALID_GOAL, str(exc))
        return self._move_focus(goal_handle, result, target, axis)

    def _move_focus(self, goal_handle, result, target, axis):
        node = self.node
        active = node.store.active
        result.parameter_set_id = active.id
        plane = node.geometry.measuring_plane
        home = node._homes.get(plane)
        try:
            # Judged before anything moves: with the home the model predicts if the
            # measuring plane is not homed yet.
            start = (home.legs, home.table) if home is not None else predicted_home(
                active.params, plane, node.geometry)
            move = focus_move(active.params, target, axis, *start, node.geometry,
                              node.limits)
        except (OutOfReach, KinematicsError) as exc:
            return node._end(goal_handle, result, R.OUT_OF_RANGE, str(exc))
        machine = node._machine(goal_handle)
        if home is None:
            try:
                home = procedure.home(machine, active.params, plane, node.geometry,
                                      node.limits, node.probe_settings, machine.check_cancel)
            except procedure.Canceled:
                return node._end(goal_handle, result, R.CANCELED, 'canceled while homing',
                                 canceled=True)
            except procedure.StepFailed as exc:
                return node._end(goal_handle, result, R.FAILED,
                                 f'homing on the measuring plane {plane:g} mm failed: {exc}')
            node._homes[plane] = home
            try:
                move = focus_move(active.params, target, axis, home.legs, home.table,
                                  node.geometry, node.limits)
            except OutOfReach as exc:
                return node._end(goal_handle, result, R.OUT_OF_RANGE, str(exc))
        result.legs = [float(s) * M_PER_MM for s in move.legs]
        result.table = [float(v) * M_PER_MM for v in move.table]
        try:
            machine.move(move.legs, move.table, _progress(goal_handle, move.legs, move.table))
        except procedure.Canceled:
            return node._end(goal_handle, result, R.CANCELED, 'canceled', canceled=True)
        except procedure.StepFailed as exc:
            return node._end(goal_handle, result, R.DRIVER_FAILED, str(exc))
        goal_handle.publish_feedback(MoveFocus.Feedback(progress=1.0))
        return node._end(goal_handle, result, R.SUCCESSFUL, '')


def _progress(goal_handle, legs, table):
    """A driver feedback callback publishing MoveFocus progress (0..1)."""
    target = np.concatenate([legs, table])
    state = {}

    def callback(msg):
        now = np.concatenate([msg.feedback.legs, msg.feedback.table]) * MM_PER_M
        start = state.setdefault('start', now)
        total = np.abs(target - start).max()
        left = np.abs(target - now).max()
        progress = 1.0 if total <= 0.0 else float(np.clip(1.0 - left / total, 0.0, 1.0))
        goal_handle.publish_feedback(MoveFocus.Feedback(progress=progress))

    return callback
