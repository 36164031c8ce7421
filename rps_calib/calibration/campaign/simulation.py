"""Simulated calibration campaigns: the paper's measurement procedure on a known machine.

For each measuring plane of a pose design (in order of first appearance):

1. *Home*: the equal leg inputs with the true focus on the plane,
   F_z(p; s_home) = plane_z (:func:`rps_calib.model.kinematics.home_legs`). The touch
   point is that plane's table origin, so the row has x = y = 0 and no noise.
2. *Poses*: for each (tilt, azimuth) of the plane, the true machine's hybrid
   inverse kinematics puts the probe on the plane with the focus axis at that
   tilt and azimuth; the operator jogs the table under the ball and records
   x_m = F_x(p; s) - F_x(p; s_home) + n_x, y_m likewise, with n drawn from
   the noise model (per table axis, mm).

Leg inputs are recorded exactly (encoders). With
:class:`~rps_calib.calibration.campaign.imperfections.Imperfections` the recorded leg inputs and
table offsets are the *commanded* ones and the machine moves to the actual ones: every
touch-off approaches the plane from below (leg directions +1) and triggers at the
probe's drawn depth; the table's direction is that of its motion from the previous
record. Without imperfections (the default) nothing changes and no extra random number
is drawn. Poses the true machine cannot
reach inside the machine limits, or whose table offset exceeds the travel,
are skipped and listed in the result.

Why a second simulation of the procedure: the nodes (and
:class:`~rps_calib.calibration.campaign.machine_sim.SimulatedMachine`) run the procedure
goal by goal: touch-offs as probing moves sampled every servo period, the operator's
alignment and corrective jogs. This module computes the records that procedure produces
in closed form (the contact found exactly, the noise drawn in one call), about 13 times
faster for a 50-pose campaign (0.16 s against 2.1 s on config/machine_realistic.yaml), which
is what makes studies of thousands of campaigns possible. The two draw their random
numbers differently, so they agree in distribution, not record by record;
``test/test_quality_procedures.py`` checks that agreement on the imperfect machine (the
spread of the x, y errors and the mean touch height).
"""
from dataclasses import dataclass

import numpy as np

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import KinematicsError, forward, home_legs, inverse
from rps_calib.calibration.campaign.imperfections import ActuatorState, Imperfections
from rps_calib.calibration.campaign.measurements import HOME, POSE, MeasurementSet
from rps_calib.calibration.campaign.noise import NoiseModel


@dataclass(frozen=True)
class SimulatedCampaign:
    """A simulated measurement set and what happened to the design.

    Attributes
    ----------
    measurements : MeasurementSet
        Home and pose rows, mm.
    skipped : tuple of (int, str)
        Design pose indices the true machine could not measure, with why.
    true_focus : ndarray, shape (N, 3)
        True focus position of every row, mm, base frame (for tests/plots).
    """

    measurements: MeasurementSet
    skipped: tuple
    true_focus: np.ndarray


def simulate_campaign(truth, design, noise=NoiseModel(), rng=None, geometry=Geometry(),
                      limits=MachineLimits(), comments=(), imperfections=Imperfections()):
    """Run the paper's measurement procedure on a machine with known parameters.

    Parameters
    ----------
    truth : ParameterSet
        The machine's true parameters.
    design : PoseDesign
        Planes, tilts and azimuths to measure.
    noise : NoiseModel
        Table-alignment noise per axis, mm.
    rng : numpy.random.Generator, optional
        Source of noise (default: fresh unseeded generator).
    geometry, limits : Geometry, MachineLimits
        Nominal geometry and machine limits (poses outside are skipped).
    comments : sequence of str
        Metadata lines for the measurement set.
    imperfections : Imperfections
        Actuator and probe imperfections (module docstring); default none: the
        records are exactly those of the 21-parameter model.

    Returns
    -------
    SimulatedCampaign
    """
    rng = np.random.default_rng() if rng is None else rng
    state = ActuatorState(imperfections, rng, np.zeros(3), np.zeros(2))
    plane_z, kind, legs, table_xy, focus, skipped = [], [], [], [], [], []
    for plane in design.planes:
        # Home: table to its zero, legs touched off from below (leg directions +1).
        state.set_directions(np.r_[1.0, 1.0, 1.0, np.sign(-state.commanded[3:])])
        state.commanded[3:] = 0.0
        s_home, home_focus = touch_off_home(truth, plane + state.trigger, state, geometry)
        table_home = state.actual(s_home, np.zeros(2))[1]
        mark = home_focus[:2] - table_home
        plane_z.append(plane)
        kind.append(HOME)
        legs.append(s_home)
        table_xy.append(np.zeros(2))
        focus.append(home_focus)
        index = np.flatnonzero(design.plane_z == plane)
        ik = inverse(truth, np.full(index.size, plane), design.axes[index],
                     geometry=geometry, limits=limits)
        offset = ik.focus[:, :2] - home_focus[:2]
        reach = np.abs(offset).max(axis=1) <= limits.table_travel
        for j, i in enumerate(index):
            if not ik.ok[j]:
                skipped.append((int(i), ik.messages[j]))
            elif not reach[j]:
                skipped.append((int(i), f'table offset {offset[j].tolist()} mm exceeds '
                                f'+-{limits.table_travel} mm'))
        good = np.flatnonzero(ik.ok & reach)
        errors = noise.sample(rng, (good.size, 2))
        table_prev = table_home
        for j, error in zip(good, errors):
            pose_focus, actual_legs = ik.focus[j], ik.legs[j]
            table = pose_focus[:2] - mark + error
            state.set_directions(np.r_[1.0, 1.0, 1.0, np.sign(table - table_prev)])
            if state.trigger != 0.0:
                touched = inverse(truth, plane + state.trigger, design.axes[index[j]],
                                  geometry=geometry, limits=limits)
                if not touched.ok[0]:
                    skipped.append((int(index[j]), touched.messages[0]))
                    continue
                pose_focus, actual_legs = touched.focus[0], touched.legs[0]
                table = pose_focus[:2] - mark + error
            table_prev = table
            command_legs, command_table = state.commanded_for(actual_legs, table)
            state.commanded = np.r_[command_legs, command_table]
            plane_z.append(plane)
            kind.append(POSE)
            legs.append(command_legs)
            table_xy.append(command_table)
            focus.append(pose_focus)
    records = MeasurementSet.from_arrays(plane_z, kind, np.reshape(legs, (-1, 3)),
                                         np.reshape(table_xy, (-1, 2)), comments=comments)
    return SimulatedCampaign(records, tuple(sorted(skipped)), np.reshape(focus, (-1, 3)))


def touch_off_home(truth, height, state, geometry=Geometry(), tol=1e-9, max_iter=20):
    """Equal commanded leg inputs c (3,) whose actual legs put the true focus at ``height``.

    ``state``: the :class:`ActuatorState` (directions and draws of this approach).

    Returns ``(c, focus)`` in mm. Without leg imperfections this is
    :func:`home_legs`; otherwise Newton on c with dF_z/dc from the leg Jacobian.
    """
    c = home_legs(truth, height, geometry=geometry)
    if state.imperfections.legs_exact:
        return c, np.asarray(forward(truth, c, geometry=geometry).focus).reshape(3)
    scale = 1.0 + state.imperfections.leg_scale
    for _ in range(max_iter):
        actual = state.actual(c, np.zeros(2))[0]
        focus, d_legs, _ = focus_jacobians(truth, actual[None, :], geometry=geometry)
        miss = focus[0, 2] - height
        if abs(miss) <= tol:
            break
        c = c - miss / float(d_legs[0, 2] @ scale)
    else:
        raise KinematicsError(f'home touch-off on {height:g} mm did not converge')
    return c, np.asarray(focus[0])
