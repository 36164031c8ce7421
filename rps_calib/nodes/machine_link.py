"""The procedure's machine interface over DDS: the driver's move and probe actions and the
operator's alignment.

:class:`DdsMachine` implements :class:`rps_calib.calibration.campaign.procedure.MachineInterface`
for the ``controller`` node: ``move`` -> ``/rps/driver/move`` (MoveActuators), ``probe`` ->
``/rps/driver/probe`` (Probe), ``align`` -> ``/rps/operator/align`` (Align: the person
at ``rps-calib operator`` or the simulated ``operator_sim``). Every wait has a timeout
(:class:`MachineGone` after it, or when the server leaves the ROS graph); a cancel of the
campaign goal is forwarded to the running goal (:func:`~rps_calib.nodes.compat.run_goal`).
The clients pause for discovery once per new server (the first goal, the first after
a driver or operator restart: :class:`~rps_calib.nodes.compat.ServerSettle`) and send a
goal again when its goal response does not come within ``compat.GOAL_RETRY`` (a response
Fast DDS dropped during discovery), and ask for its result again when the goal has ended
and its result has not come within as long, so that the first motion after a restart does
not wait ``move_timeout``: every goal here is idempotent (absolute targets, an alignment).

Units: the procedure's mm and mm/s here, SI in the messages.
"""
import numpy as np

from rps_calib.calibration.campaign.procedure import (ALREADY_TRIGGERED, CANCELED, Canceled,
                                                      MachineGone, NO_CONTACT, OUT_OF_RANGE,
                                                      ProbeResult, RISING, StepFailed, TRIGGERED)
from rps_calib.nodes import compat
from rps_calib.nodes.conversions import M_PER_MM, MM_PER_M
from rps_calib.suite import names
from rps_calib_msgs.action import Align, MoveActuators, Probe

#: How long a motion waits for the driver's action server / service to be discovered, s
#: (right after start-up or a driver restart DDS discovery takes a moment).
DRIVER_DISCOVERY_TIMEOUT = 5.0

_PROBE_CODES = {Probe.Result.TRIGGERED: TRIGGERED, Probe.Result.NO_CONTACT: NO_CONTACT,
                Probe.Result.ALREADY_TRIGGERED: ALREADY_TRIGGERED,
                Probe.Result.OUT_OF_RANGE: OUT_OF_RANGE, Probe.Result.CANCELED: CANCELED}


class DdsMachine:
    """The machine as the driver (and the operator) serve it over DDS.

    Parameters
    ----------
    node : rclpy.node.Node
    move_client, probe_client, align_action : LockedActionClient
        Clients of ``/rps/driver/move``, ``/rps/driver/probe``, ``/rps/operator/align``.
    timeout : float
        Longest wait for one motion or alignment, s.
    goal_handle : optional
        The campaign goal whose cancel request stops the running motion.
    track : callable(ndarray (3,)), optional
        Receives the leg positions (mm) of every driver move and probe result.
    """

    def __init__(self, node, move_client, probe_client, align_action, timeout,
                 goal_handle=None, track=None):
        self.node = node
        self.move_client, self.probe_client = move_client, probe_client
        self.align_action = align_action
        self.timeout = timeout
        self.goal_handle = goal_handle
        self.goals = 0
        self.track = track

    def check_cancel(self):
        """Raise :class:`Canceled` if the campaign goal is to stop."""
        if self.goal_handle is not None and self.goal_handle.is_cancel_requested:
            raise Canceled()

    def _run(self, client, name, goal, feedback=None):
        """Run one goal (:func:`~rps_calib.nodes.compat.run_goal`); ``(result, canceled)``.

        The wait ends when the server leaves the ROS graph or the controller stops
        (:class:`MachineGone`), and within ``compat.CANCEL_GRACE`` of the campaign goal's
        cancel (:class:`Canceled` if the server sent no result by then).
        """
        if not client.discovery.wait(DRIVER_DISCOVERY_TIMEOUT):
            raise MachineGone(f'the action {name} is not available '
                              f'(waited {DRIVER_DISCOVERY_TIMEOUT:g} s)')
        cancel = None if self.goal_handle is None else (
            lambda: self.goal_handle.is_cancel_requested)
        outcome = compat.run_goal(client, goal, self.timeout, name, self.node.context, cancel,
                                  feedback, compat.GOAL_RETRY, gone=MachineGone)
        if not outcome.accepted:
            raise StepFailed(f'{name} rejected the goal (another goal runs there)')
        self.goals += 1
        if outcome.result is None:
            raise Canceled()
        return outcome.result, outcome.canceled

    def move(self, legs=None, table=None, feedback=None):
        """A plain motion of the legs / the table (mm); see the MoveActuators action."""
        goal = MoveActuators.Goal()
        goal.legs = [] if legs is None else [float(s) * M_PER_MM for s in legs]
        goal.table = [] if table is None else [float(t) * M_PER_MM for t in table]
        result, canceled = self._run(self.move_client, names.DRIVER_MOVE, goal, feedback)
        self._moved(result.legs)
        if result.error_code == MoveActuators.Result.CANCELED and canceled:
            raise Canceled()
        if result.error_code != MoveActuators.Result.SUCCESSFUL:
            raise StepFailed(f'driver refused the move: {result.error_string}')
        return result

    def probe(self, waypoints, feed, edge=RISING, table=None):
        """A probing move (waypoints (n, 3) mm, feed mm/s); see the Probe action."""
        goal = Probe.Goal()
        goal.legs = [float(v) * M_PER_MM for v in np.asarray(waypoints, float).ravel()]
        goal.table = [] if table is None else [float(t) * M_PER_MM for t in table]
        goal.feed_rate = float(feed) * M_PER_MM
        goal.edge = Probe.Goal.EDGE_RISING if edge == RISING else Probe.Goal.EDGE_FALLING
        result, _ = self._run(self.probe_client, names.DRIVER_PROBE, goal)
        self._moved(result.legs)
        code = _PROBE_CODES.get(result.error_code)
        if code is None:
            raise StepFailed(f'driver refused the probing move: {result.error_string}')
        if code == TRIGGERED:
            legs, table_now = result.latched_legs, result.latched_table
        else:
            legs, table_now = result.legs, result.table
        return ProbeResult(code, np.array(legs) * MM_PER_M, np.array(table_now) * MM_PER_M,
                           result.servo_period, result.error_string)

    def _moved(self, legs):
        """Follow the legs (m) a driver result reports (empty: a refused goal, unknown)."""
        if len(legs) == 3 and self.track is not None:
            self.track(np.array(legs, dtype=float) * MM_PER_M)

    def align(self, plane, pose_index, pose_count, mark):
        """The operator's alignment; returns the table x, y at the confirmation, mm."""
        goal = Align.Goal(plane_z=plane * M_PER_MM, pose_index=int(pose_index),
                          pose_count=int(pose_count), mark=bool(mark))
        result, canceled = self._run(self.align_action, names.OPERATOR_ALIGN, goal)
        if result.error_code == Align.Result.CANCELED and canceled:
            raise Canceled()
        if result.error_code != Align.Result.CONFIRMED:
            raise StepFailed(f'table alignment failed: {result.error_string}')
        return np.array([result.table_x, result.table_y]) * MM_PER_M
