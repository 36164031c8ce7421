"""The extended model: the 21 parameters plus a scale factor per leg (24 in all).

A leg whose screw lead is off by k (or that expanded thermally) travels s (1 + k) for
an input s (:mod:`rps_calib.calibration.campaign.imperfections`). The 21-parameter model absorbs
the mean of k s in dl_i but not its variation over the stroke. The extended model
assembles the machine with leg lengths s_i (1 + k_i) + dl_i and fits k_1..k_3 (reported
in ppm) with the 21 parameters, from the 21-parameter solution.

The fit follows :mod:`rps_calib.calibration.identification.estimate`: columns scaled by the
tolerance bands (:data:`LEG_SCALE_BAND` for k), directions no residual sees or that the
records determine worse than ``std_limit`` bands are dropped (they keep the starting
value) and the rest is fitted by scipy's ``least_squares``. The identifiability analysis
(rank, singular values, condition number, standard deviations and the correlation of
k_i with dl_i, its near-twin) is redone on the 24 columns.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import least_squares

from rps_calib.model.geometry import Geometry
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import KinematicsError
from rps_calib.model.parameters import PARAM_INDEX, TOLERANCES, ParameterSet

#: Scale band of a leg scale factor (the "tolerance" used to scale its column): 2000 ppm.
LEG_SCALE_BAND = 2e-3
#: Relative singular value below which a direction changes no residual.
NULL_TOLERANCE = 1e-9


def record_model(params, leg_scale, records, geometry=Geometry()):
    """Record residuals and their Jacobians for a model with leg scale factors.

    Parameters
    ----------
    params : ParameterSet or array (21,)
        Model parameters (vector units mm, rad).
    leg_scale : array (3,)
        Scale factors k_i (fractions, not ppm).
    records : MeasurementSet

    Returns
    -------
    residuals : ndarray (N, 3)
        Model minus measurement (x, y; 0 for home rows) and F_z - plane_z, mm.
    d_params : ndarray (N, 3, 21)
        Their derivatives with respect to the parameters (mm per vector unit).
    d_scale : ndarray (N, 3, 3)
        Their derivatives with respect to k_i, mm per unit of k.

    Raises
    ------
    KinematicsError
        If the model cannot assemble a record.
    """
    vector = params.vector if isinstance(params, ParameterSet) else np.asarray(params, float)
    legs = records.legs * (1.0 + np.asarray(leg_scale, dtype=float))
    focus, d_legs, d_params = focus_jacobians(vector, legs, geometry=geometry)
    focus, d_legs, d_params = (np.asarray(a) for a in (focus, d_legs, d_params))
    d_scale = d_legs * records.legs[:, None, :]
    pose, home = np.flatnonzero(records.is_pose), records.home_index[records.is_pose]
    residuals = np.zeros((len(records), 3))
    residuals[pose, :2] = focus[pose, :2] - focus[home, :2] - records.table_xy[pose]
    residuals[:, 2] = focus[:, 2] - records.plane_z
    out_p, out_k = d_params.copy(), d_scale.copy()
    for jac, source in ((out_p, d_params), (out_k, d_scale)):
        jac[pose, :2] -= source[home, :2]
        jac[records.is_home, :2] = 0.0
    return residuals, out_p, out_k


def stack(records, residuals, jacobians, xy_noise, z_noise):
    """Normalised residual vector and Jacobian: x, y of poses over ``xy_noise``, z over
    ``z_noise`` (all rows). ``jacobians``: list of (N, 3, m) arrays, stacked as columns."""
    pose = records.is_pose
    r = np.concatenate([residuals[pose, 0] / xy_noise, residuals[pose, 1] / xy_noise,
                        residuals[:, 2] / z_noise])
    jac = np.concatenate(jacobians, axis=2)
    j = np.vstack([jac[pose, 0] / xy_noise, jac[pose, 1] / xy_noise, jac[:, 2] / z_noise])
    return r, j


@dataclass(frozen=True)
class ExtendedResult:
    """Outcome of :func:`identify_leg_scale` (mm, ppm).

    Attributes
    ----------
    parameters : ParameterSet
    leg_scale_ppm : ndarray (3,)
    leg_scale_std_ppm : ndarray (3,)
        Standard deviations of k_i (0 where not identified).
    residuals : ndarray (N, 3)
        Per record, mm (as :func:`record_model`).
    rank : int
        Identified directions of the 24.
    singular_values : ndarray
        Of the scaled 24-column Jacobian, relative to the largest.
    condition_number : float
        Of the identified directions.
    scale_dl_correlation : ndarray (3,)
        Correlation of k_i with dl_i.
    status : str
        ``'converged'`` or ``'failed'`` (the start is returned).
    legs : tuple of int
        Legs whose scale factor was fitted.
    """

    parameters: ParameterSet
    leg_scale_ppm: np.ndarray
    leg_scale_std_ppm: np.ndarray
    residuals: np.ndarray
    rank: int
    singular_values: np.ndarray
    condition_number: float
    scale_dl_correlation: np.ndarray
    status: str
    legs: tuple = (1, 2, 3)

    def to_dict(self):
        """JSON-able summary (mm, deg, ppm)."""
        return {'status': self.status, 'parameters': self.parameters.to_dict(),
                'leg_scale_ppm': self.leg_scale_ppm.tolist(),
                'leg_scale_std_ppm': self.leg_scale_std_ppm.tolist(),
                'identifiability': {
                    'rank': self.rank, 'fitted': 21 + len(self.legs),
                    'scaled_legs': list(self.legs),
                    'condition_number': self.condition_number,
                    'singular_values': self.singular_values.tolist(),
                    'scale_dl_correlation': self.scale_dl_correlation.tolist()}}


def identify_leg_scale(records, start, xy_noise, z_noise, std_limit=3.0, geometry=Geometry(),
                       max_iterations=50, legs=(1, 2, 3)):
    """Fit the 24-parameter extended model from a 21-parameter solution.

    Parameters
    ----------
    records : MeasurementSet
        The records the 21-parameter fit used.
    start : ParameterSet
        Its solution (the leg scales start at 0).
    xy_noise, z_noise : float
        Noise of the x, y and of the z residuals, mm (the qualification's).
    std_limit : float
        Directions determined worse than this many bands keep the start value.
    legs : sequence of int
        Legs (1-3) whose scale factor is fitted; the others stay 0 (e.g. only the leg
        the adequacy check names).

    Returns
    -------
    ExtendedResult
    """
    legs = sorted({int(i) for i in legs})
    if not legs or legs[0] < 1 or legs[-1] > 3:
        raise ValueError(f'legs: {legs}, expected a non-empty subset of 1, 2, 3')
    base = np.concatenate([start.vector, np.zeros(3)])
    band = np.array([LEG_SCALE_BAND if i + 1 in legs else 0.0 for i in range(3)])
    scale = np.concatenate([TOLERANCES, band])

    def evaluate(x):
        try:
            res, dp, dk = record_model(x[:21], x[21:], records, geometry)
        except KinematicsError:
            return None, None, None
        r, j = stack(records, res, [dp, dk], xy_noise, z_noise)
        return r, j, res

    r0, j0, res0 = evaluate(base)
    if r0 is None:
        raise KinematicsError('extended model: the start does not assemble every record')
    _, s, vt = np.linalg.svd(j0 * scale, full_matrices=False)
    keep = (s > NULL_TOLERANCE * s[0]) & (1.0 / np.where(s > 0, s, np.inf) <= std_limit)
    # Unfitted scale factors have zero columns: no kept direction moves them.
    basis = vt[keep].T
    cache = {}

    def point(z):
        key = np.asarray(z).tobytes()
        if key not in cache:
            cache.clear()
            cache[key] = evaluate(base + scale * (basis @ z))
        return cache[key]

    def fun(z):
        r = point(z)[0]
        return np.full(r0.size, 1e3) if r is None else r

    def jac(z):
        j = point(z)[1]
        return np.zeros((r0.size, basis.shape[1])) if j is None else (j * scale) @ basis

    solution = least_squares(fun, np.zeros(basis.shape[1]), jac=jac, method='trf',
                             ftol=1e-10, xtol=1e-10, gtol=1e-10,
                             max_nfev=20 * max_iterations)
    x = base + scale * (basis @ solution.x)
    r, j, res = evaluate(x)
    status = 'converged'
    if r is None:
        status, x, r, j, res = 'failed', base, r0, j0, res0
    _, sb, vbt = np.linalg.svd((j * scale) @ basis, full_matrices=False)
    directions = basis @ vbt.T
    cov = ((directions / sb ** 2) @ directions.T) * np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    corr = []
    for i in range(3):
        a, b = 21 + i, PARAM_INDEX[f'dl{i + 1}']
        denominator = std[a] * std[b]
        corr.append(float(cov[a, b] / denominator) if denominator > 0 else math.nan)
    s_all = np.linalg.svd(j * scale, compute_uv=False)
    return ExtendedResult(
        parameters=ParameterSet.from_vector(x[:21]), leg_scale_ppm=x[21:] * 1e6,
        leg_scale_std_ppm=std[21:] * 1e6, residuals=res, rank=int(basis.shape[1]),
        singular_values=s_all / s_all[0],
        condition_number=float(sb[0] / sb[-1]) if sb.size and sb[-1] > 0 else math.inf,
        scale_dl_correlation=np.array(corr), status=status, legs=tuple(legs))
