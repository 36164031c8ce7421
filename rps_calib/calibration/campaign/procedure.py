"""The measurement procedure, without ROS: touch-off by probing, homing, the campaign loop.

The procedure of ``docs/model.md`` run against a small machine interface
(:class:`MachineInterface`: ``move``, ``probe``, ``align``), the way a motion controller
measures:

* **touch-off** along a leg-space path ``legs(d)`` (the IK path that puts the focus at
  ``plane + d`` along the pose's focus axis, sampled into waypoints): a *fast probe*
  (probing move at ``fast_feed`` from ``approach`` below the predicted touch point up to
  ``search`` above it), then a *slow probe* whose approach waypoint lies ``back_off``
  below the first trigger (the back-off), at ``slow_feed``. Two probing goals per touch;
  the record is the slow probe's latched leg positions, so the touch resolution is
  ``slow_feed x servo_period`` (leg travel of the leading leg between two latch samples).
  No stamps are compared: the contact point comes from the probe's own latch.
* **homing** on a plane: touch-off with equal legs (table at 0), then the operator marks
  the touch point (the plane's table origin).
* **the campaign**: per plane (starting with the plane nearest to where the legs are, then
  the nearest of the rest: a change of plane is the longest move of a campaign; without a
  known position, in order of first appearance) a home, then per pose (in
  azimuth order: short moves between neighbours) a
  touch-off (the table moving during its approach to where the active model puts the mark
  under the ball) and the operator's alignment (who corrects the model's error); each
  record handed to a callback as taken. A pose that fails is skipped and reported; a
  machine that stops answering or a cancel ends the campaign with the records made kept.

Units: mm, mm/s, s, rad (the library's); frames as in ``docs/model.md``.
"""
import dataclasses
from dataclasses import dataclass, field
import math
from typing import Protocol

import numpy as np

from rps_calib.model import axis_from_tilt_azimuth, home_legs, inverse, KinematicsError
from rps_calib.model.table import model_table

#: Probe result codes (the Probe action's, see ``msg_defs/action/Probe.action``).
TRIGGERED = 'triggered'
NO_CONTACT = 'no_contact'
ALREADY_TRIGGERED = 'already_triggered'
OUT_OF_RANGE = 'out_of_range'
CANCELED = 'canceled'
#: Trigger edges: stop when the contact appears (rising) or disappears (falling).
RISING = 'rising'
FALLING = 'falling'
#: Record kinds (as :mod:`rps_calib.calibration.campaign.measurements`).
#: How far from its target (each axis) the table is pre-positioned before an approach, mm:
#: every approach to a repeated pose then comes from the same side (qualification,
#: acceptance).
PRE_POSITION = 2.0

HOME_KIND = 0
POSE_KIND = 1


class StepFailed(Exception):
    """One step (a pose or a home) failed; the message says why. The campaign goes on."""


class MachineGone(StepFailed):
    """The machine did not answer (or is shutting down): the campaign cannot go on."""


class Canceled(Exception):
    """The campaign was asked to stop."""


@dataclass(frozen=True)
class ProbeResult:
    """What a probing move reports.

    Attributes
    ----------
    code : str
        ``TRIGGERED``, ``NO_CONTACT``, ``ALREADY_TRIGGERED``, ``OUT_OF_RANGE`` or
        ``CANCELED``.
    legs : ndarray (3,)
        Leg inputs latched at the trigger (``TRIGGERED``), else where the motion stopped, mm.
    table : ndarray (2,)
        Table x, y latched at the trigger (else where it stopped), mm.
    servo_period : float
        The latch's sampling period, s (simulated time on a simulated machine).
    message : str
        Why not triggered (empty when triggered).
    """

    code: str
    legs: np.ndarray
    table: np.ndarray
    servo_period: float
    message: str = ''


class MachineInterface(Protocol):
    """What the procedure needs of a machine. Methods raise :class:`StepFailed` when the
    machine refuses the step, :class:`MachineGone` when it does not answer and
    :class:`Canceled` when the campaign's cancel interrupted the motion."""

    def move(self, legs=None, table=None):
        """Move the legs (3,) and / or the table (2,) to the targets, mm; None = keep."""

    def probe(self, waypoints, feed, edge=RISING, table=None):
        """Probing move: go to ``waypoints[0]`` (and the table to ``table``) with the probe
        disarmed, arm it, then follow the remaining leg-space waypoints (n, 3) mm at
        ``feed`` mm/s (leading leg) and stop at the trigger ``edge``. Returns
        :class:`ProbeResult`."""

    def align(self, plane, pose_index, pose_count, mark):
        """The operator: mark the touch point (``mark``: the home, the plane's table origin)
        or jog the table until the mark lies under the probe ball; return the table x, y
        read from the machine's encoders when the operator confirms, mm."""


@dataclass(frozen=True)
class ProbeSettings:
    """How a touch-off probes.

    Attributes
    ----------
    fast_feed, slow_feed : float
        Feed rates of the first and the second probe, mm/s of the leading leg.
    back_off : float
        Distance along the path between the first trigger and the second probe's start,
        mm; also how far past the first trigger the second probe searches.
    approach : float
        The first probe starts this far below the predicted touch point, mm.
    search : float
        The first probe ends this far above the predicted touch point, mm.
    waypoint_step : float
        Spacing of the waypoints sampling the IK path, mm along the focus axis.
    """

    fast_feed: float = 5.0
    slow_feed: float = 0.5
    back_off: float = 0.1
    approach: float = 3.0
    search: float = 15.0
    waypoint_step: float = 1.0

    def __post_init__(self):
        for name in ('fast_feed', 'slow_feed', 'back_off', 'approach', 'search',
                     'waypoint_step'):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f'probe settings: {name} = {value} must be finite and > 0')
        if self.slow_feed > self.fast_feed:
            raise ValueError(f'probe settings: slow_feed {self.slow_feed} mm/s exceeds '
                             f'fast_feed {self.fast_feed} mm/s')

    def resolution(self, servo_period):
        """Touch resolution, mm: the leading leg's travel per latch sample of the slow
        probe (``slow_feed x servo_period``)."""
        return self.slow_feed * servo_period


class Path:
    """A leg-space path ``legs(d)`` parametrised by the distance ``d`` (mm) along the focus
    axis from the predicted touch point, sampled into straight-segment waypoints.

    Parameters
    ----------
    legs_at : callable(float) -> ndarray (3,)
        Leg inputs at ``d``, mm; raises :class:`StepFailed` where the path is unreachable.
    step : float
        Waypoint spacing along ``d``, mm.
    legs_many : callable(ndarray) -> (ndarray (n, 3), ndarray of bool, list of str), optional
        The same for many ``d`` at once: legs, reachable, why not (vectorised IK).
    """

    def __init__(self, legs_at, step, legs_many=None):
        self.legs_at = legs_at
        self.step = step
        self.legs_many = legs_many

    def waypoints(self, d_from, d_to):
        """Return ``(d, legs)``: the waypoints from ``d_from`` towards ``d_to`` (both mm).

        The path ends at the last reachable waypoint before an unreachable one; it fails
        when not even ``d_from`` and one more point are reachable."""
        count = max(1, math.ceil(abs(d_to - d_from) / self.step - 1e-9))
        ds = np.linspace(d_from, d_to, count + 1)
        if self.legs_many is not None:
            legs, ok, messages = self.legs_many(ds)
            bad = np.flatnonzero(~np.asarray(ok))
            end = int(bad[0]) if bad.size else len(ds)
            if end < 2:
                raise StepFailed(f'unreachable: {messages[bad[0]]}')
            return ds[:end], np.asarray(legs[:end], dtype=float)
        legs = []
        for d in ds:
            try:
                legs.append(self.legs_at(float(d)))
            except StepFailed:
                if len(legs) < 2:
                    raise
                break
        return ds[:len(legs)], np.array(legs)

    @staticmethod
    def locate(ds, legs, point):
        """The ``d`` (mm) of the point of the polyline ``legs`` nearest to ``point``."""
        best, best_d = math.inf, float(ds[0])
        for i in range(len(ds) - 1):
            a, b = legs[i], legs[i + 1]
            ab = b - a
            t = float(np.clip(np.dot(point - a, ab) / max(np.dot(ab, ab), 1e-300), 0.0, 1.0))
            dist = float(np.linalg.norm(a + t * ab - point))
            if dist < best:
                best, best_d = dist, float(ds[i] + t * (ds[i + 1] - ds[i]))
        return best_d


@dataclass(frozen=True)
class Touch:
    """A touch-off: where along the path (``d``, mm) and the latched positions (mm)."""

    d: float
    legs: np.ndarray
    table: np.ndarray
    servo_period: float


def _check_probe(result, what):
    if result.code == CANCELED:
        raise Canceled()
    if result.code == OUT_OF_RANGE:
        raise StepFailed(f'{what}: the machine refused the probing move: {result.message}')


def touch_off(machine, path, start, settings, check_cancel=lambda: None, table=None):
    """Touch the plane along ``path`` near ``d = start`` (mm); return :class:`Touch`.

    Fast probe from ``start - approach`` to ``start + search`` (started lower while the
    probe already touches at its start, down to ``start - search``), then the slow probe
    from ``back_off`` below the first trigger to ``back_off`` above it. ``table`` (mm),
    if given, is where the table goes during the first probe's approach.
    """
    check_cancel()
    d0 = start - settings.approach
    while True:
        ds, legs = path.waypoints(d0, start + settings.search)
        first = machine.probe(legs, settings.fast_feed, RISING, table)
        _check_probe(first, 'first touch')
        if first.code != ALREADY_TRIGGERED:
            break
        if d0 <= start - settings.search:
            raise StepFailed(f'probe touches at every point down to {-settings.search:g} mm '
                             'from the prediction')
        d0 = max(d0 - settings.approach, start - settings.search)
        check_cancel()
    if first.code == NO_CONTACT:
        reach = ds[-1] - start
        raise StepFailed(f'no probe contact within {settings.search:g} mm of the predicted '
                         f'touch point' + ('' if reach >= settings.search - 1e-9 else
                                           f' (the path is reachable to +{reach:.3f} mm)'))
    d_first = Path.locate(ds, legs, first.legs)
    check_cancel()
    ds, legs = path.waypoints(d_first - settings.back_off, d_first + settings.back_off)
    second = machine.probe(legs, settings.slow_feed, RISING)
    _check_probe(second, 'second touch')
    if second.code == ALREADY_TRIGGERED:
        raise StepFailed(f'the probe still touches {settings.back_off:g} mm below the first '
                         'touch (contact did not clear on the back-off)')
    if second.code == NO_CONTACT:
        raise StepFailed(f'lost the probe contact: no second touch within '
                         f'{settings.back_off:g} mm of the first')
    return Touch(Path.locate(ds, legs, second.legs), np.asarray(second.legs, float),
                 np.asarray(second.table, float), second.servo_period)


@dataclass(frozen=True)
class Home:
    """A touched-off home on one plane: equal leg inputs, the table origin (mm), and the
    touch offset ``d`` from the predicted home (mm)."""

    plane: float
    legs: np.ndarray
    table: np.ndarray
    offset: float
    servo_period: float


def home(machine, params, plane, geometry, limits, settings, check_cancel=lambda: None,
         pose_index=0, pose_count=1):
    """Touch off with equal legs on ``plane`` (mm), table at 0; the operator marks the
    touch point. Returns :class:`Home`."""
    try:
        predicted = float(home_legs(params, plane, geometry)[0])
    except KinematicsError as exc:
        raise StepFailed(f'no home pose on plane {plane:g} mm: {exc}') from None

    def legs_at(d):
        s = predicted + d
        if not limits.stroke_min <= s <= limits.stroke_max:
            raise StepFailed(f'home leg input {s:.3f} mm outside the stroke '
                             f'[{limits.stroke_min:g}, {limits.stroke_max:g}] mm')
        return np.full(3, s)

    # The predicted home may be millimetres off (the active model): search from far below.
    wide = dataclasses.replace(settings, approach=settings.search)
    touch = touch_off(machine, Path(legs_at, settings.waypoint_step), 0.0, wide,
                      check_cancel, table=np.zeros(2))
    table = np.asarray(machine.align(plane, pose_index, pose_count, True), float)
    return Home(plane, touch.legs, table, touch.d, touch.servo_period)


def pose_path(params, plane, axis, geometry, limits, step):
    """The IK path of a pose: legs putting the focus at ``plane + d`` along ``axis``."""
    def legs_at(d):
        ik = inverse(params, plane + d, axis, geometry=geometry, limits=limits)
        if not ik.ok[0]:
            raise StepFailed(f'unreachable: {ik.messages[0]}')
        return ik.legs[0]

    def legs_many(ds):
        ik = inverse(params, plane + np.asarray(ds), np.tile(axis, (len(ds), 1)),
                     geometry=geometry, limits=limits)
        return ik.legs, ik.ok, ik.messages

    return Path(legs_at, step, legs_many)


def _predicted_table(params, geometry, limits, h, legs):
    """Where the model puts the table for the mark to lie under the ball at ``legs`` (mm),
    so that it moves there during the probe's approach and the operator only corrects the
    model's error; None when beyond the travel or not computable (the table stays)."""
    try:
        table = model_table(params, h.legs, h.table, legs, geometry)
    except KinematicsError:
        return None
    return None if (np.abs(table) > limits.table_travel).any() else table


@dataclass(frozen=True)
class PoseSpec:
    """One designed pose: plane height (mm), tilt and azimuth (rad)."""

    plane: float
    tilt: float
    azimuth: float


@dataclass
class CampaignOutcome:
    """How a campaign run ended.

    Attributes
    ----------
    status : str
        ``'done'`` (every pose tried), ``'canceled'`` or ``'machine_gone'``.
    message : str
        Why it stopped early (empty when done).
    measured : list of int
        Indices of the poses recorded in this run.
    failed : list of int
        Indices of the poses that failed, with ``reasons`` one each.
    homes : list of Home
        The homes used (one per plane measured: made, or given to :func:`run_campaign`).
    servo_period : float
        The latch period reported by the machine, s (nan if nothing was probed).
    """

    status: str = 'done'
    message: str = ''
    measured: list = field(default_factory=list)
    failed: list = field(default_factory=list)
    reasons: list = field(default_factory=list)
    homes: list = field(default_factory=list)
    servo_period: float = math.nan


def plane_order(params, planes, geometry, legs=None):
    """The planes (mm) in the order a campaign visits them.

    From ``legs`` (3,) mm, where the machine is (None: unknown), the plane whose predicted
    home legs are nearest (largest leg difference), then the nearest to that one, and so
    on; planes without a predicted home go last. Without ``legs``: ``planes`` as given
    (order of first appearance).
    """
    planes = list(dict.fromkeys(planes))
    if legs is None:
        return planes
    homes = {}
    for plane in planes:
        try:
            homes[plane] = float(home_legs(params, plane, geometry)[0])
        except KinematicsError:
            homes[plane] = math.nan
    order, here = [], np.asarray(legs, dtype=float)
    while planes:
        gap = [abs(homes[p] - here).max() if math.isfinite(homes[p]) else math.inf
               for p in planes]
        plane = planes.pop(int(np.argmin(gap)))
        order.append(plane)
        if math.isfinite(homes[plane]):
            here = np.full(3, homes[plane])
    return order


def run_campaign(machine, params, poses, geometry, limits, settings, record, status=None,
                 todo=None, check_cancel=lambda: None, legs=None, homes=None):
    """Run the procedure over ``poses`` (list of :class:`PoseSpec`); return the outcome.

    Parameters
    ----------
    record : callable(kind, pose_index, plane, legs, table, tilt, azimuth, resolution)
        Receives each record as taken: ``HOME_KIND`` (pose_index -1, table 0) or
        ``POSE_KIND`` with the table offset from the plane's home mark, mm; ``resolution``
        is the touch resolution, mm.
    status : callable(pose_index, text), optional
        Progress.
    todo : iterable of int, optional
        The pose indices to measure (default all): a resumed campaign measures only the
        missing ones; each plane with a pose to do gets a fresh home first.
    check_cancel : callable
        Raises :class:`Canceled` when the campaign is to stop.
    legs : array-like (3,), optional
        Where the legs are at the start, mm: the planes are visited nearest first
        (:func:`plane_order`); default: in order of first appearance.
    homes : dict, optional
        ``{plane: Home}`` still valid from an earlier run of the same campaign (a campaign
        extended by more poses): those planes are not homed again and get no home record;
        their poses are recorded relative to that home.
    """
    status = status or (lambda i, text: None)
    n = len(poses)
    todo = sorted(set(range(n) if todo is None else todo))
    out = CampaignOutcome()
    try:
        for plane in plane_order(params, [poses[i].plane for i in todo], geometry, legs):
            # In azimuth order: neighbouring poses need short leg moves between them.
            indices = sorted((i for i in todo if poses[i].plane == plane),
                             key=lambda i: (poses[i].azimuth % (2 * math.pi), i))
            h = (homes or {}).get(plane)
            if h is None:
                status(indices[0], f'homing on plane {plane:g} mm')
                try:
                    h = home(machine, params, plane, geometry, limits, settings,
                             check_cancel, indices[0], n)
                except MachineGone:
                    raise
                except StepFailed as exc:
                    out.failed += indices
                    out.reasons += ([f'homing on plane {plane:g} mm failed: {exc}']
                                    * len(indices))
                    continue
                record(HOME_KIND, -1, plane, h.legs, np.zeros(2), 0.0, 0.0,
                       settings.resolution(h.servo_period))
            out.servo_period = h.servo_period
            out.homes.append(h)
            start = h.offset
            for i in indices:
                p = poses[i]
                status(i, f'pose {i + 1}/{n}: plane {plane:g} mm, tilt '
                          f'{math.degrees(p.tilt):.2f} deg, azimuth '
                          f'{math.degrees(p.azimuth):.2f} deg')
                try:
                    path = pose_path(params, plane, axis_from_tilt_azimuth(p.tilt, p.azimuth),
                                     geometry, limits, settings.waypoint_step)
                    table = _predicted_table(params, geometry, limits, h, path.legs_at(0.0))
                    touch = touch_off(machine, path, start, settings, check_cancel, table)
                    table = np.asarray(machine.align(plane, i, n, False), float)
                except MachineGone:
                    raise
                except StepFailed as exc:
                    out.failed.append(i)
                    out.reasons.append(str(exc))
                    status(i, f'pose {i + 1}/{n} failed: {exc}')
                    continue
                start = touch.d
                record(POSE_KIND, i, plane, touch.legs, table - h.table, p.tilt, p.azimuth,
                       settings.resolution(touch.servo_period))
                out.measured.append(i)
    except Canceled:
        out.status, out.message = 'canceled', 'canceled'
    except MachineGone as exc:
        out.status, out.message = 'machine_gone', str(exc)
    return out
