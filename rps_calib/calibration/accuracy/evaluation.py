"""Accuracy of a kinematic model scored against a known truth, and its linearisation.

The score is the one of ``docs/model.md`` ("The accuracy score"). For a model p̂ of a
machine whose true parameters are p and a target (focus height z*, tilt θ,
azimuth φ), the controller commands s = IK(p̂; z*, k*); the focus error is
the length of

    e = ( [F(p; s) - F(p; s_home)]_xy - [F(p̂; s) - F(p̂; s_home)]_xy ,
          F_z(p; s) - z* )

where s_home is the machine's true home on the measuring plane (the table
origin of the procedure). The grid: θ ∈ {0, 5, 10, 15, 20}°, φ from 0° in
1.1° steps below 360° (328 azimuths), on the measuring plane (1015 mm) and
the highest plane (1215 mm): 1640 targets per plane.

:func:`error_sensitivity` is the linearised score, e ≈ G δp with δp = p - p̂, that
:mod:`rps_calib.calibration.accuracy.prediction` pushes the fit's posterior through where
the truth is not known; :func:`predicted_error_map` is its RMS per target for plots.
"""
from dataclasses import dataclass

import numpy as np

from rps_calib.calibration.campaign.imperfections import ActuatorState, Imperfections
from rps_calib.calibration.campaign.simulation import touch_off_home
from rps_calib.model.geometry import Geometry
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse

GRID_TILTS_DEG = (0.0, 5.0, 10.0, 15.0, 20.0)
GRID_AZIMUTH_STEP_DEG = 1.1


def grid_angles():
    """The scoring grid's (tilt, azimuth) pairs, rad, each shape (1640,).

    Tilt-major order: all azimuths of θ = 0°, then of 5°, and so on.
    """
    azimuth = np.radians(np.arange(0.0, 360.0 - 1e-9, GRID_AZIMUTH_STEP_DEG))
    tilt = np.radians(np.asarray(GRID_TILTS_DEG))
    return np.repeat(tilt, azimuth.size), np.tile(azimuth, tilt.size)


def default_planes(geometry=Geometry()):
    """(measuring plane, highest plane) heights, mm."""
    return (float(geometry.measuring_plane), float(geometry.highest_plane))


@dataclass(frozen=True)
class PlaneScore:
    """Focus errors of one plane of the grid.

    Attributes
    ----------
    plane_z : float
        Target focus height z*, mm.
    tilt, azimuth : ndarray, shape (T,)
        Grid angles, rad.
    vectors : ndarray, shape (T, 3)
        Error vectors e, mm (NaN where the target failed).
    failed : ndarray of bool, shape (T,)
        Targets the model's IK or the true machine's FK could not do.
    """

    plane_z: float
    tilt: np.ndarray
    azimuth: np.ndarray
    vectors: np.ndarray
    failed: np.ndarray

    @property
    def errors(self):
        """|e| per target, mm, shape (T,) (NaN where failed)."""
        return np.linalg.norm(self.vectors, axis=1)

    def stats(self):
        """JSON-able dict: max, mean, p95 of |e| (mm) and the number of failed targets."""
        errors = self.errors[~self.failed]
        if errors.size == 0:
            return {'plane_z': self.plane_z, 'max': None, 'mean': None, 'p95': None,
                    'targets': int(self.failed.size), 'failed': int(self.failed.sum())}
        worst = int(np.flatnonzero(~self.failed)[np.argmax(errors)])
        return {'plane_z': self.plane_z, 'max': float(errors.max()),
                'mean': float(errors.mean()), 'p95': float(np.percentile(errors, 95)),
                'worst_tilt_deg': float(np.degrees(self.tilt[worst])),
                'worst_azimuth_deg': float(np.degrees(self.azimuth[worst])),
                'targets': int(self.failed.size), 'failed': int(self.failed.sum())}


def score_model(truth, model, planes=None, geometry=Geometry(), limits=None):
    """Focus errors of ``model`` on the machine ``truth`` over the grid.

    Parameters
    ----------
    truth, model : ParameterSet or array_like (21,)
        True parameters p and the controller's model p̂ (vector units).
    planes : sequence of float, optional
        Target heights z*, mm (default: measuring and highest plane).
    geometry : Geometry
        Nominal geometry; s_home is the true home on ``geometry.measuring_plane``.
    limits : MachineLimits, optional
        Limits applied to the model's IK (default: none, pure kinematics).

    Returns
    -------
    list of PlaneScore
        One per plane, in order.

    Examples
    --------
    ``score_model(p, p)`` gives zero error everywhere.
    """
    planes = default_planes(geometry) if planes is None else tuple(float(z) for z in planes)
    tilt, azimuth = grid_angles()
    axis = axis_from_tilt_azimuth(tilt, azimuth)
    s_home = home_legs(truth, geometry.measuring_plane, geometry=geometry)
    home = np.vstack([np.asarray(forward(p, s_home, geometry=geometry).focus).reshape(3)
                      for p in (truth, model)])
    scores = []
    for plane in planes:
        ik = inverse(model, np.full(tilt.size, plane), axis, geometry=geometry, limits=limits)
        legs = np.where(ik.ok[:, None], ik.legs, s_home)
        true = forward(truth, legs, geometry=geometry)
        vectors = np.empty((tilt.size, 3))
        vectors[:, :2] = (true.focus[:, :2] - home[0, :2]) - (ik.focus[:, :2] - home[1, :2])
        vectors[:, 2] = true.focus[:, 2] - plane
        failed = ~(ik.ok & true.ok)
        vectors[failed] = np.nan
        scores.append(PlaneScore(plane, tilt, azimuth, vectors, failed))
    return scores


def error_sensitivity(model, planes=None, geometry=Geometry(), limits=None, angles=None):
    """Linearised score: d e / d p at the model, for each grid target.

    With δp = p - p̂ small, e ≈ G δp where, at s = IK(p̂; z*, k*) and the home
    s_home of p̂ on the measuring plane,
    G_xy = ∂F_xy/∂p (s) - ∂F_xy/∂p (s_home) and G_z = ∂F_z/∂p (s).
    (The change of s_home with p and of s with p̂ only enter at second order.)

    ``angles`` = (tilt, azimuth) arrays (rad) replace the scoring grid (e.g. a
    coarser one for pose selection).

    Returns
    -------
    list of (tilt, azimuth, G, ok)
        Per plane: grid angles (rad), G of shape (T, 3, 21) in mm per vector
        unit, and the targets the model's IK reached.
    """
    planes = default_planes(geometry) if planes is None else tuple(float(z) for z in planes)
    tilt, azimuth = grid_angles() if angles is None else angles
    axis = axis_from_tilt_azimuth(tilt, azimuth)
    s_home = home_legs(model, geometry.measuring_plane, geometry=geometry)[None, :]
    _, _, home_jac = focus_jacobians(model, s_home, geometry=geometry)
    out = []
    for plane in planes:
        ik = inverse(model, np.full(tilt.size, plane), axis, geometry=geometry, limits=limits)
        legs = np.where(ik.ok[:, None], ik.legs, s_home)
        _, _, jac = focus_jacobians(model, legs, geometry=geometry)
        jac = np.array(jac)
        jac[:, :2, :] -= home_jac[:, :2, :]
        out.append((tilt, azimuth, jac, ik.ok))
    return out


def predicted_error_map(model, covariance, planes=None, geometry=Geometry()):
    """RMS predicted focus error of every grid target (for plots).

    Returns
    -------
    list of (plane_z, tilt, azimuth, rms)
        Per plane: height (mm), grid angles (rad) and sqrt(trace(G C Gᵀ)) in
        mm (NaN where the model's IK failed).
    """
    planes = default_planes(geometry) if planes is None else tuple(float(z) for z in planes)
    covariance = np.asarray(covariance, dtype=float)
    out = []
    sensitivity = error_sensitivity(model, planes, geometry=geometry)
    for plane, (tilt, azimuth, jac, ok) in zip(planes, sensitivity):
        rows = jac.reshape(-1, covariance.shape[0])
        rms = np.sqrt(np.sum((rows @ covariance) * rows, axis=1).reshape(-1, 3).sum(axis=1)
                      .clip(0.0))
        out.append((plane, tilt, azimuth, np.where(ok, rms, np.nan)))
    return out


def score_imperfect_model(truth, model, imperfections=None, model_leg_scale=(0.0, 0.0, 0.0),
                          planes=None, geometry=Geometry()):
    """:func:`score_model` on a machine with leg imperfections, for a model with leg scales.

    The true machine moves its legs to ``s (1 + k) - b / 2`` for commanded inputs s
    (scale error k and backlash b of ``imperfections``, every leg approaching from below
    as in the calibration's touch-offs; random errors and the table's reversal error are
    repeatability, left to the acceptance test). Its home is the equal commanded input
    touching the measuring plane. The model (21 parameters and leg scale factors
    ``model_leg_scale``, fractions) commands s = IK(p̂) / (1 + k̂). Without
    imperfections and leg scales this is exactly :func:`score_model`.

    Returns
    -------
    list of PlaneScore
    """
    imperfections = Imperfections() if imperfections is None else imperfections
    planes = default_planes(geometry) if planes is None else tuple(float(z) for z in planes)
    tilt, azimuth = grid_angles()
    axis = axis_from_tilt_azimuth(tilt, azimuth)
    # Directions +1 and no repeatability draws: the state is never moved.
    state = ActuatorState(imperfections, None, np.zeros(3), np.zeros(2))
    model_scale = 1.0 + np.asarray(model_leg_scale, dtype=float)
    s_home = touch_off_home(truth, geometry.measuring_plane, state, geometry)[0]
    home_true = np.asarray(forward(truth, state.actual(s_home, np.zeros(2))[0],
                                   geometry=geometry).focus).reshape(3)
    home_model = np.asarray(forward(model, s_home * model_scale,
                                    geometry=geometry).focus).reshape(3)
    scores = []
    for plane in planes:
        ik = inverse(model, np.full(tilt.size, plane), axis, geometry=geometry, limits=None)
        command = np.where(ik.ok[:, None], ik.legs / model_scale, s_home)
        true = forward(truth, state.actual(command, np.zeros(2))[0], geometry=geometry)
        vectors = np.empty((tilt.size, 3))
        vectors[:, :2] = (true.focus[:, :2] - home_true[:2]) - (ik.focus[:, :2]
                                                                - home_model[:2])
        vectors[:, 2] = true.focus[:, 2] - plane
        failed = ~(ik.ok & true.ok)
        vectors[failed] = np.nan
        scores.append(PlaneScore(plane, tilt, azimuth, vectors, failed))
    return scores
