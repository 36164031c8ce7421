"""Simulated calibration campaigns: the procedure the machine runs, on a known machine.

:func:`simulate_campaign` runs the measurement procedure of ``docs/model.md``
(:func:`rps_calib.calibration.campaign.procedure.run_campaign`, what the controller runs
against the driver node) on
:class:`~rps_calib.calibration.campaign.machine_sim.SimulatedMachine` (the driver's physics
without time or ROS): per plane a home touched off with equal legs, then per pose a
touch-off along the active model's IK path (a fast probe, the back-off, a slow probe,
latched every servo period on the encoder grid) and the simulated operator's alignment of
the table under the ball with the noise model's error. The active model is the nominal
one (the controller's before a calibration). So a study's records are those a campaign
over DDS records on the same machine with the same seeds
(``test/test_imperfect_machine_dds.py``): the contact found at the probe's band
``contact_tolerance`` below the plane, at the slow probe's resolution; the imperfections
(:class:`~rps_calib.calibration.campaign.imperfections.Imperfections`) acting on every
approach, probe and operator jog as the driver applies them.

One simulation of the procedure: an earlier closed-form batch simulation (the contact
exactly on the plane, the noise drawn in one call) agreed with the procedure in
distribution only and differed from it by the probe's contact band and the imperfections'
order of draws; it is gone. What stays, :func:`model_records`, simulates no procedure: the
records of the 21-parameter record equation itself, the identification's test oracle and
the paper's idealised campaigns.

Poses the procedure cannot measure (the path unreachable, no contact, the table beyond its
travel) are skipped and listed with the procedure's reason.
"""
from dataclasses import dataclass

import numpy as np

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import KinematicsError, forward, home_legs, inverse
from rps_calib.model.parameters import ParameterSet
from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.machine_sim import (CONTACT_TOLERANCE, PROBE_TRAVEL,
                                                        SimulatedMachine, START_LEGS)
from rps_calib.calibration.campaign.measurements import HOME, POSE, MeasurementSet
from rps_calib.calibration.campaign.noise import NoiseModel


@dataclass(frozen=True)
class SimulatedCampaign:
    """A simulated measurement set and what happened to the design.

    Attributes
    ----------
    measurements : MeasurementSet
        Home and pose rows, mm, in the order the procedure took them.
    skipped : tuple of (int, str)
        Design pose indices the procedure could not measure, with why.
    true_focus : ndarray, shape (N, 3)
        True focus position of every row when it was recorded, mm, base frame.
    pose_index : ndarray of int, shape (N,)
        Design pose index of every row (-1 for a home).
    """

    measurements: MeasurementSet
    skipped: tuple
    true_focus: np.ndarray
    pose_index: np.ndarray = None


def simulated_machine(truth, design_planes, noise, rng, geometry=Geometry(),
                      limits=MachineLimits(), imperfections=Imperfections(),
                      legs=START_LEGS):
    """The :class:`SimulatedMachine` a simulated campaign measures: ``truth`` with the
    planes ``design_planes`` (mm) mounted at their nominal heights, the default probe,
    the legs at ``legs`` (mm), one generator ``rng`` for the operator and the
    imperfections (none: the exact 21-parameter machine, no imperfection drawn)."""
    return SimulatedMachine(truth, geometry, limits, [(z, z) for z in design_planes],
                            CONTACT_TOLERANCE, PROBE_TRAVEL, noise, rng, legs=legs,
                            imperfections=None if imperfections.is_zero else imperfections,
                            actuator_rng=rng)


def measure(machine, design, geometry=Geometry(), limits=MachineLimits(), model=None,
            homes=None, settings=procedure.ProbeSettings()):
    """Run the procedure over ``design`` on ``machine``; return ``(rows, outcome)``.

    ``rows``: per record ``(plane, kind, legs, table, true focus, pose index)`` (mm; a
    home's index -1), for :func:`campaign_from_rows`; ``outcome``: the
    :class:`procedure.CampaignOutcome`. ``model``: the active model that plans the paths
    (default nominal); ``homes``: the ``{plane: Home}`` of an earlier run on the same
    machine (those planes get no home record, their poses are relative to it).
    """
    rows = []

    def record(kind, index, plane, legs, table, tilt, azimuth, resolution):
        rows.append((plane, HOME if kind == procedure.HOME_KIND else POSE, legs, table,
                     machine.true_focus(), index))

    poses = [procedure.PoseSpec(z, t, a)
             for z, t, a in zip(design.plane_z, design.tilt, design.azimuth)]
    model = ParameterSet.nominal() if model is None else model
    outcome = procedure.run_campaign(machine, model, poses, geometry, limits, settings,
                                     record, legs=machine.legs.copy(), homes=homes)
    if outcome.status != 'done':
        raise RuntimeError(f'simulated campaign ended {outcome.status}: {outcome.message}')
    return rows, outcome


def campaign_from_rows(rows, skipped=(), comments=()):
    """The :class:`SimulatedCampaign` of :func:`measure`'s rows (of one or more runs)."""
    columns = list(zip(*rows)) if rows else [()] * 6
    records = MeasurementSet.from_arrays(
        list(columns[0]), list(columns[1]), np.reshape(np.array(columns[2], float), (-1, 3)),
        np.reshape(np.array(columns[3], float), (-1, 2)), comments=comments)
    return SimulatedCampaign(records, tuple(sorted(skipped)),
                             np.reshape(np.array(columns[4], float), (-1, 3)),
                             np.array(columns[5], dtype=int))


def simulate_campaign(truth, design, noise=NoiseModel(), rng=None, geometry=Geometry(),
                      limits=MachineLimits(), comments=(), imperfections=Imperfections()):
    """Run the measurement procedure on a machine with known parameters (module docstring).

    Parameters
    ----------
    truth : ParameterSet
        The machine's true parameters.
    design : PoseDesign
        Planes, tilts and azimuths to measure.
    noise : NoiseModel
        The operator's table-alignment error per axis, mm.
    rng : numpy.random.Generator, optional
        Source of the operator's errors and the imperfections' draws (default: fresh
        unseeded generator).
    geometry, limits : Geometry, MachineLimits
        Nominal geometry and machine limits.
    comments : sequence of str
        Metadata lines for the measurement set.
    imperfections : Imperfections
        Actuator and probe imperfections; default none (the 21-parameter machine).

    Returns
    -------
    SimulatedCampaign
    """
    rng = np.random.default_rng() if rng is None else rng
    machine = simulated_machine(truth, list(dict.fromkeys(design.plane_z.tolist())), noise,
                                rng, geometry, limits, imperfections)
    rows, outcome = measure(machine, design, geometry, limits)
    return campaign_from_rows(rows, zip(outcome.failed, outcome.reasons), comments)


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


def model_records(truth, design, noise=NoiseModel(), rng=None, geometry=Geometry(),
                  limits=MachineLimits(), comments=()):
    """The records of the 21-parameter record equation itself: no procedure, no machine.

    Not a simulation of the measurement procedure (that is :func:`simulate_campaign`):
    per plane the home on the true machine's equal legs exactly on the plane
    (:func:`home_legs`), per pose the true inverse kinematics exactly on the plane and
    the table offset F_xy(s) - F_xy(s_home) plus the noise model's draw. The oracle of the
    identification's own tests (a noise-free set is fitted exactly) and the paper's
    idealised campaigns (:mod:`rps_calib.calibration.studies.paper_study`). Poses beyond
    the limits or the table travel are skipped with why. Same arguments as
    :func:`simulate_campaign`, without imperfections; rows per plane in design order.
    """
    rng = np.random.default_rng() if rng is None else rng
    rows, skipped = [], []
    for plane in dict.fromkeys(design.plane_z.tolist()):
        s_home = home_legs(truth, plane, geometry=geometry)
        home_focus = np.asarray(forward(truth, s_home, geometry=geometry).focus).reshape(3)
        rows.append((plane, HOME, s_home, np.zeros(2), home_focus, -1))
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
        for j, error in zip(good, noise.sample(rng, (good.size, 2))):
            rows.append((plane, POSE, ik.legs[j], offset[j] + error, ik.focus[j],
                         int(index[j])))
    return campaign_from_rows(rows, skipped, comments)
