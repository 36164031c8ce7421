"""The simulated machine's physics, without ROS: the true focus, the probe, the probing latch.

The ``driver`` node is the simulated machine; everything it computes about the true
machine comes from here, so that a model of further imperfections extends
:func:`true_focus` (the one place where leg inputs become the true focus) and every
motion, probe and ground-truth publication follows.

* :func:`true_focus`: the true focus (n, 3) of leg inputs, base frame, mm.
* :func:`probe_contact`: the probe signal of focus heights: ``true - tolerance <= F_z <=
  true + travel`` for a mounted plane's true height.
* :func:`plan_probe`: a probing move along leg-space waypoints at a feed rate, sampled at
  the servo period like a motion controller's latch: the first sample at which the probe
  signal has the stop edge's state is the trigger; the latched positions are that
  sample's, rounded to the encoder resolution.

Units: mm, mm/s, s (simulated time).
"""
from dataclasses import dataclass
import math

import numpy as np

from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.campaign.imperfections import ActuatorState
from rps_calib.model import forward

#: The simulated operator's jogs per alignment at most, on a table that lands off its
#: command (as ``operator_sim``), and the smallest miss it corrects (mm, the encoder
#: resolution; see :func:`jog_tolerance`).
JOGS = 3
JOG_TOLERANCE = 1e-4
#: Largest spacing, in samples, of the first (coarse) pass looking for the trigger.
_STRIDE = 64
#: The default probe's contact tolerance below a plane and spring travel into it, mm, and
#: the legs at start-up (below every measuring plane), mm: a machine file's defaults.
CONTACT_TOLERANCE = 0.005
PROBE_TRAVEL = 10.0
START_LEGS = (750.0, 750.0, 750.0)


def jog_tolerance(imperfections):
    """The miss (mm, each table axis) the simulated operator leaves uncorrected: twice the
    table's largest repeatability σ, since a further jog lands with its own draw of that
    size and cannot do better (at least :data:`JOG_TOLERANCE`). On a table with backlash
    but exact repeatability the second jog, in the direction of the first, takes up the
    lag and leaves no miss."""
    return max(JOG_TOLERANCE, 2.0 * max(imperfections.table_repeatability))


def true_focus(parameters, legs, geometry, actuators=None):
    """True focus (n, 3), base frame, mm, of leg inputs ``legs`` (n, 3) mm.

    ``actuators``: an :class:`rps_calib.calibration.campaign.imperfections.ActuatorState`; the legs
    then move to its actual lengths (scale error, backlash, repeatability). Rows whose legs
    do not assemble are nan."""
    if actuators is not None:
        legs = actuators.actual_legs(legs)
    return forward(parameters, np.atleast_2d(legs), geometry).focus


def probe_contact(focus_z, planes, tolerance, travel):
    """Probe signal (bool array) of focus heights ``focus_z`` (mm) for planes at the true
    heights ``planes`` (mm): within ``tolerance`` below a plane to ``travel`` into it."""
    z = np.asarray(focus_z, dtype=float)[..., None]
    true = np.asarray(planes, dtype=float)
    return ((true - tolerance <= z) & (z <= true + travel)).any(axis=-1)


def sample_path(waypoints, feed, servo_period):
    """Leg positions (m, 3) at every servo period along straight segments between
    ``waypoints`` (n, 3) mm, the leading leg at ``feed`` mm/s; the first row is
    ``waypoints[0]``, the last the final waypoint."""
    waypoints = np.asarray(waypoints, dtype=float)
    along = np.concatenate([[0.0], np.cumsum(np.abs(np.diff(waypoints, axis=0)).max(axis=1))])
    s = np.arange(0.0, along[-1], feed * servo_period)
    if not s.size or s[-1] < along[-1]:
        s = np.append(s, along[-1])
    return np.column_stack([np.interp(s, along, waypoints[:, j]) for j in range(3)])


@dataclass(frozen=True)
class ProbePlan:
    """A simulated probing move, before it is played out in time.

    Attributes
    ----------
    triggered : bool
        The stop edge occurred along the path.
    already : bool
        The probe was in the stop state at the start (no motion).
    samples : ndarray (m, 3)
        Leg positions per servo period from the start to the stop, mm (the true positions
        the motion goes through; the last row is where it stops).
    latched : ndarray (3,)
        Leg positions latched at the trigger (encoder resolution), mm; the final position
        when not triggered.
    """

    triggered: bool
    already: bool
    samples: np.ndarray
    latched: np.ndarray

    @property
    def duration(self):
        """Samples after the first, i.e. servo periods of motion."""
        return len(self.samples) - 1


def plan_probe(parameters, geometry, planes, tolerance, travel, waypoints, feed,
               servo_period, encoder_resolution, rising=True, actuators=None):
    """Simulate a probing move along ``waypoints`` (n, 3) mm at ``feed`` mm/s (leading leg),
    latching at ``servo_period`` s; see the module docstring. Returns :class:`ProbePlan`.

    ``rising``: stop when contact appears (else when it disappears). ``actuators``: an
    :class:`~rps_calib.calibration.campaign.imperfections.ActuatorState` (actual leg lengths; the
    probe triggers its ``trigger`` depth into the plane)."""
    samples = sample_path(waypoints, feed, servo_period)
    if actuators is not None:
        planes = np.asarray(planes, dtype=float) + actuators.trigger

    def stop_state(rows):
        z = true_focus(parameters, samples[rows], geometry, actuators)[:, 2]
        return probe_contact(z, planes, tolerance, travel) == rising

    # Coarse samples first (spaced well below the contact band, so that no band is
    # stepped over), then every sample between the last coarse one before the stop and it.
    stride = int(max(1, min(_STRIDE, 0.25 * travel / (feed * servo_period))))
    coarse = np.arange(0, len(samples), stride)
    hits = np.flatnonzero(stop_state(coarse))
    if hits.size and hits[0] == 0:
        return ProbePlan(False, True, samples[:1], encoder(samples[0], encoder_resolution))
    if not hits.size:
        tail = np.arange(coarse[-1] + 1, len(samples))
        fine = np.flatnonzero(stop_state(tail)) if tail.size else tail
        if not fine.size:
            return ProbePlan(False, False, samples, encoder(samples[-1], encoder_resolution))
        k = int(tail[fine[0]])
    else:
        rows = np.arange(coarse[hits[0] - 1] + 1, coarse[hits[0]] + 1)
        k = int(rows[np.flatnonzero(stop_state(rows))[0]])
    return ProbePlan(True, False, samples[:k + 1], encoder(samples[k], encoder_resolution))


def encoder(values, resolution):
    """Positions (mm) as an encoder of ``resolution`` mm reads them."""
    return np.round(np.asarray(values, dtype=float) / resolution) * resolution


def contact_at(parameters, geometry, planes, tolerance, travel, legs):
    """Probe signal (bool) with the legs at ``legs`` (3,) mm."""
    z = true_focus(parameters, legs, geometry)[0, 2]
    return bool(math.isfinite(z) and probe_contact(z, planes, tolerance, travel))


class SimulatedMachine:
    """A simulated machine that moves instantly: :class:`procedure.MachineInterface`
    without time or ROS (unit tests, studies). The ``driver`` node plays the same physics
    out in time.

    Parameters
    ----------
    parameters : ParameterSet
        The true machine.
    geometry, limits : Geometry, MachineLimits
    planes : sequence of (float, float)
        ``(nominal, true)`` heights of the mounted planes, mm.
    tolerance, travel : float
        Probe contact band below / into a plane, mm.
    operator_noise : NoiseModel
        The operator's alignment error per axis.
    rng : numpy.random.Generator
    servo_period : float
        Latch sampling period, s.
    encoder_resolution : float
        mm.
    legs : sequence of 3 float
        Leg inputs at the start, mm.
    imperfections : Imperfections, optional
        The machine's imperfections, applied as the driver node applies them: the same
        :class:`~rps_calib.calibration.campaign.imperfections.ActuatorState` calls per goal (from
        ``actuator_rng``; the driver's is ``default_rng([noise_seed, 14])``) and an
        operator who, on a table that lands off its command, looks again and corrects
        (up to :data:`JOGS` jogs, until the miss is within :func:`jog_tolerance`), as
        ``operator_sim`` does.
    table : sequence of 2 float
        Table position at the start, mm.
    """

    def __init__(self, parameters, geometry, limits, planes, tolerance, travel, operator_noise,
                 rng, servo_period=1e-3, encoder_resolution=1e-4, legs=(750.0, 750.0, 750.0),
                 imperfections=None, actuator_rng=None, table=(0.0, 0.0)):
        self.parameters, self.geometry, self.limits = parameters, geometry, limits
        self.planes = {float(nom): float(true) for nom, true in planes}
        self.tolerance, self.travel = tolerance, travel
        self.noise, self.rng = operator_noise, rng
        self.servo_period, self.resolution = servo_period, encoder_resolution
        self.legs = np.array(legs, dtype=float)
        self.table = np.array(table, dtype=float)
        self.state = (None if imperfections is None else
                      ActuatorState(imperfections, actuator_rng, self.legs, self.table))
        self.marks = {}
        self.goals = 0
        self.motion_time = 0.0

    def _contact(self, legs):
        if self.state is not None:
            z = true_focus(self.parameters, legs, self.geometry, self.state)[0, 2]
            planes = np.asarray(list(self.planes.values())) + self.state.trigger
            return bool(math.isfinite(z) and probe_contact(z, planes, self.tolerance,
                                                           self.travel))
        return contact_at(self.parameters, self.geometry, list(self.planes.values()),
                          self.tolerance, self.travel, legs)

    def _check(self, legs):
        lim = self.limits
        if ((legs < lim.stroke_min) | (legs > lim.stroke_max)).any():
            raise procedure.StepFailed(f'legs {legs.round(4).tolist()} mm outside the stroke')

    def move(self, legs=None, table=None):
        """Move at once (counts one goal)."""
        self.goals += 1
        if legs is not None:
            legs = np.asarray(legs, dtype=float)
            self._check(legs)
        if self.state is not None:
            self.state.move(self.legs if legs is None else legs,
                            self.table if table is None else table)
        if legs is not None:
            self.legs = legs
        if table is not None:
            self.table = np.asarray(table, dtype=float)

    def probe(self, waypoints, feed, edge=procedure.RISING, table=None):
        """A probing move (counts one goal); see :class:`procedure.MachineInterface`."""
        self.goals += 1
        waypoints = np.asarray(waypoints, dtype=float)
        for wp in waypoints:
            if ((wp < self.limits.stroke_min) | (wp > self.limits.stroke_max)).any():
                return procedure.ProbeResult(procedure.OUT_OF_RANGE, self.legs, self.table,
                                             self.servo_period, 'waypoint outside the stroke')
        if table is not None:
            self.table = np.asarray(table, dtype=float)
        if self.state is not None:        # the driver: approach, then the probing path
            self.state.move(waypoints[0], self.table)
            self.state.move(waypoints[-1], self.table)
        self.legs = waypoints[0]
        plan = plan_probe(self.parameters, self.geometry, list(self.planes.values()),
                          self.tolerance, self.travel, waypoints, feed, self.servo_period,
                          self.resolution, edge == procedure.RISING, self.state)
        self.legs = plan.samples[-1]
        if self.state is not None:
            self.state.stopped_at(self.legs, self.table)
        self.motion_time += plan.duration * self.servo_period
        code = (procedure.TRIGGERED if plan.triggered else procedure.ALREADY_TRIGGERED
                if plan.already else procedure.NO_CONTACT)
        return procedure.ProbeResult(code, plan.latched, encoder(self.table, self.resolution),
                                     self.servo_period)

    def true_focus(self):
        """The true focus (3,) now, base frame, mm."""
        return true_focus(self.parameters, self.legs, self.geometry, self.state)[0]

    def ground_truth(self):
        """The driver's ``true_focus``: the table point under the true focus (x, y; the
        table where it really is) and F_z, mm."""
        focus = self.true_focus()
        table = self.table if self.state is None else self.state.actual(self.legs,
                                                                        self.table)[1]
        return np.r_[focus[:2] - table, focus[2]]

    def align(self, plane, pose_index, pose_count, mark):
        """The simulated operator: mark the touch point, or put it under the ball with the
        noise model's error (the table moves at once)."""
        if plane not in self.planes or not self._contact(self.legs):
            raise procedure.StepFailed(f'the probe does not touch the plane {plane:g} mm')
        if self.state is not None:
            return self._align_imperfect(plane, mark)
        focus = self.true_focus()
        if mark:
            self.marks[plane] = focus[:2] - self.table
        else:
            if plane not in self.marks:
                raise procedure.StepFailed(f'no mark on plane {plane:g} mm')
            self.table = focus[:2] - self.marks[plane] + self.noise.sample(self.rng, 2)
        return encoder(self.table, self.resolution)

    def _align_imperfect(self, plane, mark):
        """``operator_sim``'s alignment: jog by what it sees, look again, correct."""
        if mark:
            self.marks[plane] = self.ground_truth()[:2]
            return self.table.copy()
        if plane not in self.marks:
            raise procedure.StepFailed(f'no mark on plane {plane:g} mm')
        error = self.noise.sample(self.rng, 2)
        target = self.ground_truth()[:2] + self.table - self.marks[plane] + error
        imperfect = self.state.imperfections
        jogs = JOGS if any(imperfect.table_repeatability + imperfect.table_backlash) else 1
        tolerance = jog_tolerance(imperfect)
        for jog in range(jogs):
            if (np.abs(target) > self.limits.table_travel).any():
                raise procedure.StepFailed(f'the mark would need the table at '
                                           f'{target.round(3).tolist()} mm')
            self.move(table=target)
            self.goals -= 1                 # the operator's jogs are not the procedure's
            miss = self.ground_truth()[:2] - self.marks[plane] + error
            if np.abs(miss).max() <= tolerance:
                break
            target = self.table + miss
        return self.table.copy()
