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

Leg inputs are recorded exactly (encoders). Poses the true machine cannot
reach inside the machine limits, or whose table offset exceeds the travel,
are skipped and listed in the result.
"""
from dataclasses import dataclass

import numpy as np

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import forward, home_legs, inverse
from rps_calib.calibration.measurements import HOME, POSE, MeasurementSet
from rps_calib.calibration.noise import NoiseModel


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
                      limits=MachineLimits(), comments=()):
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

    Returns
    -------
    SimulatedCampaign
    """
    rng = np.random.default_rng() if rng is None else rng
    plane_z, kind, legs, table_xy, focus, skipped = [], [], [], [], [], []
    for plane in design.planes:
        s_home = home_legs(truth, plane, geometry=geometry)
        home = forward(truth, s_home, geometry=geometry)
        home_focus = np.asarray(home.focus).reshape(3)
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
        good = ik.ok & reach
        measured = offset[good] + noise.sample(rng, (int(good.sum()), 2))
        plane_z.extend([plane] * len(measured))
        kind.extend([POSE] * len(measured))
        legs.extend(ik.legs[good])
        table_xy.extend(measured)
        focus.extend(ik.focus[good])
    records = MeasurementSet.from_arrays(plane_z, kind, np.reshape(legs, (-1, 3)),
                                         np.reshape(table_xy, (-1, 2)), comments=comments)
    return SimulatedCampaign(records, tuple(sorted(skipped)), np.reshape(focus, (-1, 3)))
