"""The controller's campaign action ``/rps/collect_measurements`` (CollectMeasurements).

The paper's procedure (:func:`rps_calib.calibration.campaign.procedure.run_campaign`) on the
controller's machine interface over DDS with the active set. For each plane (the one
nearest to where the driver last reported the legs first; before any motion, order of
first appearance): home by touch-off (equal legs: a fast probing move, then a slow one from
``back_off`` below the first trigger; table at 0; the operator marks the touch point: the
table origin), publish the home record; then for each pose: touch off along the pose's IK
path ``plane + d`` (active set) the same way, have the operator align the table, record
``(s latched by the probe, table - table_home)``, publish it on ``/rps/measurements`` at
once (with the touch resolution ``slow_feed x servo_period``).

A goal with a pose the machine cannot reach by the active set (the home on its plane or
its legs outside the stroke, its tilt beyond ``tilt_max``, the model table beyond the
travel; judged with the predicted home) is refused ``INVALID_GOAL`` naming the pose and the
limit before anything moves.

Feedback per pose; a pose that fails (no contact, driver refusal, the touched-off home
putting it out of reach) is reported in ``failed_poses`` / ``failure_reasons`` and skipped;
cancel keeps the records made. Each campaign's design and recorded poses are kept in
``state_dir/campaigns`` (written atomically with every record: its index before it is
published, the pose after, so that a crash loses no record and publishes no index twice);
``resume = true`` continues a stored campaign: a new home on each plane, then only its
missing poses (the goal's poses, if any, are appended to its design first). A campaign
extended right after its previous goal ran to the end (no cancel, failure, other campaign
or restart since) keeps that goal's homes: its new poses are recorded relative to them,
with no new home record.
"""
import datetime
import math
import time

import numpy as np

from rps_calib.calibration.campaign import procedure
from rps_calib.handoff.campaign_store import CampaignError, CampaignStore
from rps_calib.calibration.campaign.measurements import HOME, POSE
from rps_calib.model import bounds
from rps_calib.model.kinematics import axis_from_tilt_azimuth
from rps_calib.model.table import check_poses, OutOfReach
from rps_calib.nodes.common import quiet_on_shutdown, RELIABLE
from rps_calib.nodes.controller_actions import ControllerActions
from rps_calib.nodes.conversions import M_PER_MM, measurement_to_msg, MM_PER_M
from rps_calib.suite import names
from rps_calib_msgs.action import CollectMeasurements
from rps_calib_msgs.msg import Measurement

R = CollectMeasurements.Result
#: Most poses in one campaign (its design, appended poses included): each record rewrites
#: the campaign file, and a calibration needs tens to hundreds of poses.
CAMPAIGN_POSES_MAX = 10_000


class CampaignAction(ControllerActions):
    """``/rps/collect_measurements`` on a :class:`~rps_calib.nodes.controller.ControllerNode`.

    Keeps the campaigns in ``state_dir/campaigns`` and publishes the records on
    ``/rps/measurements``; the homes it makes go to the node's ``_homes`` (move_focus uses
    the measuring plane's).
    """

    def __init__(self, node, callback_group):
        super().__init__(node)
        self.campaigns = CampaignStore(node.store.state_dir)
        # (campaign id, {plane: Home}) of the last campaign goal that ran to its end.
        self._held = (None, {})
        self._pub = node.create_publisher(Measurement, names.MEASUREMENTS, RELIABLE)
        self._server = self.serve(CollectMeasurements, names.COLLECT_MEASUREMENTS,
                                  self.collect_callback, callback_group)

    @quiet_on_shutdown(CollectMeasurements.Result)
    def collect_callback(self, goal_handle):
        """CollectMeasurements: the paper's procedure (see the module docstring)."""
        goal = goal_handle.request
        result = CollectMeasurements.Result()
        node = self.node
        problem = check_campaign(goal, node.limits) or check_reach(
            goal, node.store.active.params, node.geometry, node.limits)
        if problem:
            return self.node._end(goal_handle, result, R.INVALID_GOAL, problem)
        return self._collect(goal_handle, goal, result)

    def _open_campaign(self, goal, planes):
        """The goal's campaign (created, or loaded and extended); raise CampaignError."""
        tilt, azimuth = list(goal.tilt), list(goal.azimuth)
        if goal.resume:
            if not goal.campaign_id:
                raise CampaignError('resume = true needs the campaign_id to resume')
            campaign = self.campaigns.load(goal.campaign_id)
            total = len(campaign.planes) + len(planes)
            if total > CAMPAIGN_POSES_MAX:
                raise CampaignError(f'plane_z: campaign {campaign.id!r} would hold {total} '
                                    f'poses, more than the limit of {CAMPAIGN_POSES_MAX}')
            if planes:
                campaign.extend(planes, tilt, azimuth)
                campaign.save()
            return campaign
        campaign_id = goal.campaign_id or datetime.datetime.now(
            datetime.timezone.utc).strftime('campaign-%Y%m%dT%H%M%S')
        return self.campaigns.create(campaign_id, planes, tilt, azimuth)

    def _collect(self, goal_handle, goal, result):
        node = self.node
        active = node.store.active
        planes = [round(z * MM_PER_M, 6) for z in goal.plane_z]
        try:
            campaign = self._open_campaign(goal, planes)
        except CampaignError as exc:
            return node._end(goal_handle, result, R.INVALID_GOAL, str(exc))
        result.campaign_id = campaign.id
        n = len(campaign.planes)
        todo = campaign.missing
        poses = [procedure.PoseSpec(z, t, a) for z, t, a in
                 zip(campaign.planes, campaign.tilt, campaign.azimuth)]
        feedback = CollectMeasurements.Feedback(pose_count=n)
        machine = node._machine(goal_handle)
        made = []
        resolution = []
        node.get_logger().info(f'campaign {campaign.id}: {len(todo)} of {n} poses to measure '
                               f'with set {active.id}')

        def status(i, text):
            feedback.pose_index, feedback.status = i, text
            goal_handle.publish_feedback(feedback)

        def record(kind, pose_index, plane, legs, table, tilt, azimuth, touch_resolution):
            # Crash-safe order (a SIGKILL can come between any two steps): the index is
            # stored as used before the record goes out (no index is ever published twice),
            # the pose as recorded only after (a record that never went out is measured
            # again on resuming; at worst a pose is recorded twice, never lost).
            index = campaign.next_index
            campaign.next_index += 1
            campaign.touch_resolution = touch_resolution
            campaign.save()
            self._pub.publish(measurement_to_msg(
                campaign.id, index, HOME if kind == procedure.HOME_KIND else POSE,
                plane, legs, table, tilt, azimuth, time.time_ns(), touch_resolution))
            if kind == procedure.POSE_KIND:
                campaign.recorded.add(pose_index)
                campaign.save()
            made.append(kind)
            resolution[:] = [touch_resolution]

        # Extending the campaign its last goal ran to the end: the homes stand (the table
        # origin is the mark, the legs' reference the driver's); after a cancel, a failure,
        # another campaign or a restart every plane is homed again.
        held = self._held[1] if goal.resume and self._held[0] == campaign.id else {}
        self._held = (None, {})
        out = procedure.run_campaign(machine, active.params, poses, node.geometry,
                                     node.limits, node.probe_settings, record, status, todo,
                                     machine.check_cancel, node._legs, held)
        for home in out.homes:
            node._homes[home.plane] = home
        if out.status == 'done':
            self._held = (campaign.id, {**held, **{h.plane: h for h in out.homes}})
        result.records = len(made)
        result.failed_poses, result.failure_reasons = out.failed, out.reasons
        result.missing_poses = campaign.missing
        result.touch_resolution = resolution[0] * M_PER_MM if resolution else 0.0
        measured = len(out.measured)
        if out.status == 'canceled':
            return node._end(goal_handle, result, R.CANCELED,
                             f'canceled after {len(made)} records (kept; resume with '
                             f'campaign_id {campaign.id!r})', canceled=True)
        if out.status == 'machine_gone':
            return node._end(goal_handle, result, R.FAILED,
                             f'driver unavailable: {out.message} (resume with campaign_id '
                             f'{campaign.id!r})')
        if todo and measured == 0:
            return node._end(goal_handle, result, R.FAILED, 'no pose could be measured: '
                             + '; '.join(out.reasons[:3]))
        if out.failed:
            return node._end(goal_handle, result, R.PARTIAL,
                             f'{len(out.failed)} of {len(todo)} poses failed (see '
                             'failure_reasons)')
        node.get_logger().info(f'campaign {campaign.id}: {len(made)} records, goals to the '
                               f'driver {machine.goals}')
        return node._end(goal_handle, result, R.SUCCESSFUL, '')


def check_reach(goal, params, geometry, limits):
    """Why a pose of a (checked) CollectMeasurements goal is out of the machine's reach by
    the model ``params``, or '': judged before anything moves
    (:func:`rps_calib.model.table.check_poses`: home and pose legs within the stroke, tilt,
    the model table within the travel)."""
    if not goal.plane_z:
        return ''
    try:
        check_poses(params, np.asarray(goal.plane_z) * MM_PER_M,
                    axis_from_tilt_azimuth(goal.tilt, goal.azimuth), geometry, limits)
    except OutOfReach as exc:
        return str(exc)
    return ''


def check_campaign(goal, limits):
    """Return why a CollectMeasurements goal is invalid, or ''."""
    n = len(goal.plane_z)
    if n == 0 and not goal.resume:
        return 'no poses: plane_z, tilt and azimuth are empty'
    if len(goal.tilt) != n or len(goal.azimuth) != n:
        return (f'plane_z has {n} values, tilt {len(goal.tilt)}, azimuth '
                f'{len(goal.azimuth)}: one each per pose')
    try:
        bounds.check_count('plane_z', n, CAMPAIGN_POSES_MAX)
        bounds.check_magnitude('plane_z', np.asarray(goal.plane_z) * MM_PER_M,
                               bounds.LENGTH_MAX, 'mm')
        bounds.check_magnitude('azimuth', goal.azimuth, bounds.ANGLE_MAX, 'rad')
    except bounds.BoundsError as exc:
        return str(exc)
    # Finiteness in the unit each value is used in (plane_z in mm: 1e308 m is inf mm).
    for name, values, used in (('plane_z', goal.plane_z, np.asarray(goal.plane_z) * MM_PER_M),
                               ('tilt', goal.tilt, goal.tilt),
                               ('azimuth', goal.azimuth, goal.azimuth)):
        bad = [i for i, v in enumerate(used) if not math.isfinite(v)]
        if bad:
            return f'{name}[{bad[0]}] = {values[bad[0]]} is not finite (in mm for plane_z)'
    for i, z in enumerate(goal.plane_z):
        if z <= 0.0:
            return f'plane_z[{i}] = {z} m must be > 0'
    for i, tilt in enumerate(goal.tilt):
        if not 0.0 <= tilt <= limits.tilt_max:
            return (f'tilt[{i}] = {math.degrees(tilt):.4g} deg is outside [0, '
                    f'{math.degrees(limits.tilt_max):.4g}] deg')
    return ''
