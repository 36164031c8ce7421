"""Identification of the 21 kinematic parameters from a measurement set.

Record model (MODEL.md), for a ``pose`` row k of plane h with home row
s_home(k) (the last ``home`` row of that plane above it):

    x_k = F_x(p; s_k) - F_x(p; s_home(k)),   y_k = F_y(p; s_k) - F_y(p; s_home(k)),
    F_z(p; s_k) = h.

The probe *touches* the plane, so F_z = h is a constraint of every row,
``home`` rows included (F_z(p; s_home) = h): these z residuals fix the
absolute height that the table offsets, being differences, cannot see. The
least-squares residual vector is

    r = [ x̂ - x (poses), ŷ - y (poses), w (F_z - h) (all rows) ]

in mm, with ``w = z_weight`` (the x/y alignment noise over the contact error
of the probe; default 10, i.e. the ball contact is trusted to 1/10 of the
table alignment).

Unidentifiable directions, found numerically from the SVD of the
identification Jacobian with columns scaled by the tolerance bands (so mm
and rad compare; "scaled space" below):

1. *No residual sees them* (singular value below ``null_tolerance`` of the
   largest). Table offsets are differences of F_xy and F_z is blind to
   horizontal motion, so a rigid horizontal translation of the whole base
   (d1x = d2x = d3x, likewise y) changes nothing: two exact null directions
   for any data. Too few or degenerate poses add more.
2. *The records determine them worse than the tolerance band* (standard
   deviation sigma / s above ``std_limit`` bands, sigma the table-alignment
   noise). The strongest of these is, for each leg i, moving joint A_i
   along its leg while shortening the leg by the same amount (d_i along the
   leg, mostly d_iz, against dl_i): the tip circle changes only at second
   order in the leg-angle excursion (singular value ~1e-7 of the largest).
   With noise-free records nothing is dropped here and the fit is exact.

The fit moves only in the span of the remaining directions (truncated-SVD
Levenberg-Marquardt), so the solution is the *minimum-norm* one: its
component along every unidentifiable direction keeps the initial model's
value (from nominal: d1x + d2x + d3x = 0 and d1y + d2y + d3y = 0). The
translations do not change the accuracy score (table offsets relative to
home, and F_z); the others change it little by construction, and the
predicted accuracy includes their prior spread.

Stages of :func:`identify`: a first fit in the span of group 1's complement
that only has to estimate sigma; (with ``robust``) a soft-L1 fit and
rejection of gross errors; the final least-squares fit without group 2.

The optimiser is scipy's ``least_squares`` (trust-region reflective, the
bounded variant of Levenberg-Marquardt) with the analytic Jacobian of
:func:`rps_calib.model.jacobians.focus_jacobians`, starting from nominal.
"""
from dataclasses import dataclass, field
import functools
import math
import time

import numpy as np
from scipy.optimize import least_squares

from rps_calib.model.geometry import BASE_ANGLES, Geometry, MachineLimits
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.kinematics import (KinematicsError, axis_from_tilt_azimuth, forward,
                                        home_legs, inverse)
from rps_calib.calibration.measurements import MeasurementSet
from rps_calib.model.parameters import (ANGLE_PARAMS, PARAM_INDEX, PARAM_NAMES, TOLERANCES,
                                        ParameterSet)

#: Legs within this distance (mm) on the same plane count as the same pose.
DUPLICATE_TOLERANCE = 1e-6
#: Convergence tolerance of the fits (scipy ftol = xtol = gtol).
FIT_TOLERANCE = 1e-10
#: A fit has converged when an accepted step lowers the cost by less than this fraction.
FIT_SETTLE = 1e-9
#: The first fit only has to estimate the noise: it stops once a step lowers the cost by
#: less than this fraction (the cost settles long before weakly determined directions do).
NOISE_FIT_SETTLE = 1e-2
#: Iteration cap of that first fit.
NOISE_FIT_ITERATIONS = 10
#: Cap on reject-and-refit rounds of the robust option.
MAX_REJECTION_ROUNDS = 6
#: RMS weighted residual (mm) below which the data are fitted exactly: stop.
RESIDUAL_FLOOR = 1e-11
#: Residual value standing in for a record the model cannot assemble, mm.
_INFEASIBLE_RESIDUAL = 1e3


class CalibrationDataError(ValueError):
    """The measurement set cannot calibrate the requested parameters."""


@dataclass(frozen=True)
class IdentificationOptions:
    """How to identify.

    Attributes
    ----------
    robust : bool
        Survive gross operator errors: a soft-L1 fit, then pose records whose
        studentized x/y residual is beyond the robust threshold (see
        ``outlier_probability``) are rejected and the least-squares fit is
        repeated without them, until the rejected set is stable. Rejected
        records are named in the result.
    parameters : tuple of str or None
        Names to fit (None or empty: all 21); the others keep their initial
        values.
    max_iterations : int
        Cap on optimiser iterations per fit.
    z_weight : float
        Weight of the F_z = plane_z residuals relative to x, y (dimensionless,
        > 0): the ratio of table alignment noise to probe contact error.
    noise_std : float or None
        Known table alignment noise per axis, mm; default: estimated from the
        x, y residuals (with their degrees of freedom).
    null_tolerance : float
        Relative singular value (of the tolerance-scaled Jacobian) below
        which a direction changes no residual: unidentifiable for any noise.
    std_limit : float or None
        Directions the data determine worse than this many tolerance bands
        (standard deviation sigma / singular value, in the scaled space) are
        unidentifiable *at this noise* and keep their initial value. None
        keeps every direction above ``null_tolerance``.
    outlier_probability : float
        Chance that the robust option rejects any record of clean Gaussian
        data (family-wise): the threshold is sqrt(2 ln(P / p)) standard
        deviations of the studentized 2-axis residual for P pose records
        (4.7 for 50 records at p = 0.001).
    max_rejected_fraction : float
        The robust option rejects at most this fraction of the pose records.
    predict_accuracy : bool
        Compute the predicted grid accuracy from the covariance.
    jacobian : str
        ``'analytic'`` (default) or a scipy finite-difference scheme
        (``'2-point'``, ``'3-point'``), for benchmarks.
    initial : ParameterSet or None
        Starting model (default nominal).
    """

    robust: bool = False
    parameters: tuple = None
    max_iterations: int = 100
    z_weight: float = 10.0
    noise_std: float = None
    null_tolerance: float = 1e-9
    std_limit: float = 1.0
    outlier_probability: float = 0.001
    max_rejected_fraction: float = 0.2
    predict_accuracy: bool = True
    jacobian: str = 'analytic'
    initial: ParameterSet = None

    def __post_init__(self):
        if self.parameters is not None:
            names = tuple(self.parameters)
            unknown = [n for n in names if n not in PARAM_INDEX]
            if unknown:
                raise ValueError(f'options.parameters: unknown {unknown} '
                                 f'(known: {", ".join(PARAM_NAMES)})')
            object.__setattr__(self, 'parameters',
                               tuple(n for n in PARAM_NAMES if n in names) or None)
        if int(self.max_iterations) < 1:
            raise ValueError(f'options.max_iterations: {self.max_iterations}, must be >= 1')
        if not 0.0 < self.outlier_probability < 1.0:
            raise ValueError(f'options.outlier_probability: {self.outlier_probability}, '
                             'must be in (0, 1)')
        for name in ('z_weight',):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0):
                raise ValueError(f'options.{name}: {value}, must be finite and > 0')
        if self.noise_std is not None and not (math.isfinite(self.noise_std)
                                               and self.noise_std > 0):
            raise ValueError(f'options.noise_std: {self.noise_std} mm, must be > 0')
        if not 0.0 < self.null_tolerance < 1.0:
            raise ValueError(f'options.null_tolerance: {self.null_tolerance}, must be in (0, 1)')
        if self.std_limit is not None and not (math.isfinite(self.std_limit)
                                               and self.std_limit > 0):
            raise ValueError(f'options.std_limit: {self.std_limit}, must be > 0 or None')
        if not 0.0 <= self.max_rejected_fraction < 1.0:
            raise ValueError(f'options.max_rejected_fraction: {self.max_rejected_fraction}, '
                             'must be in [0, 1)')
        if self.jacobian not in ('analytic', '2-point', '3-point'):
            raise ValueError(f'options.jacobian: {self.jacobian!r}, must be analytic, '
                             '2-point or 3-point')

    @property
    def fitted(self):
        """Names of the fitted parameters, vector order."""
        return PARAM_NAMES if self.parameters is None else self.parameters


@dataclass(frozen=True)
class IdentificationResult:
    """Outcome of :func:`identify`. Arrays in vector units (mm, rad); see :meth:`to_dict`.

    Attributes
    ----------
    parameters : ParameterSet
        Identified model (minimum-norm along unidentifiable directions).
    std : ndarray, shape (21,)
        Standard deviations, vector units; 0 for parameters not fitted.
    covariance : ndarray, shape (21, 21)
        Parameter covariance, vector units, on the identified subspace.
    predictive_covariance : ndarray, shape (21, 21)
        ``covariance`` plus the prior spread (uniform in the tolerance bands)
        along the directions not identified: what the truth may differ by.
        The predicted accuracy uses it.
    status : str
        ``'converged'``, ``'max_iterations'``, ``'cancelled'`` or ``'failed'``.
    message : str
        Human-readable outcome.
    iterations, evaluations : int
        Optimiser iterations and residual evaluations (all fits).
    cost : float
        Final 0.5 * sum of squared (weighted) residuals, mm².
    sigma : float
        Table-alignment noise used for the covariance (estimated or given), mm.
    residuals : ndarray, shape (N, 3)
        Model minus measurement per record (x, y, z), mm, for *every* record
        of the input (rejected ones too); x, y are 0 for home rows.
    rms_xy, max_xy, rms_z : float
        RMS over poses of x and y residuals, largest |(x, y)| residual, RMS of
        the z residuals over all rows (used records only), mm.
    rank : int
        Number of identifiable directions.
    singular_values : ndarray
        Of the tolerance-scaled Jacobian at the solution (fitted parameters).
    condition_number : float
        Largest over smallest *kept* singular value.
    unidentifiable : tuple of dict
        Directions not identified (the solution keeps the initial model's
        component along them): ``name`` (a named motion such as ``base
        translation x``, or ``combination``), ``expression`` (e.g.
        ``d1x + d2x + d3x``), ``coefficients`` and ``vector`` (file units,
        largest magnitude 1), ``singular_value`` (relative to the largest),
        ``std_bands`` (standard deviation the data would give it, tolerance
        bands; None if no residual sees it) and ``reason``.
    weakest : tuple of dict
        The three weakest identified directions, same fields.
    correlations : tuple of dict
        Strongest parameter correlations: ``a``, ``b``, ``rho``.
    rejected : tuple of dict
        Records the robust option rejected (``index``, ``label``, the record,
        ``residual_mm`` and ``score`` in robust standard deviations).
    predicted : list of dict or None
        :func:`rps_calib.calibration.evaluation.predicted_accuracy` of the model.
    fitted : tuple of str
        Fitted parameter names.
    elapsed : float
        Wall time, s.
    """

    parameters: ParameterSet
    std: np.ndarray
    covariance: np.ndarray
    predictive_covariance: np.ndarray
    status: str
    message: str
    iterations: int
    evaluations: int
    cost: float
    sigma: float
    residuals: np.ndarray
    rms_xy: float
    max_xy: float
    rms_z: float
    rank: int
    singular_values: np.ndarray
    condition_number: float
    unidentifiable: tuple
    weakest: tuple
    correlations: tuple
    rejected: tuple
    predicted: list
    fitted: tuple
    n_records: int
    structural_rank: int
    elapsed: float = field(default=0.0)

    @property
    def success(self):
        """True when the fit converged."""
        return self.status == 'converged'

    def std_dict(self):
        """Standard deviations ``{name: value}`` in mm and degrees."""
        return _to_file_units(self.std)

    def to_dict(self):
        """JSON-able summary in mm and degrees (no numpy types)."""
        return {
            'status': self.status, 'success': self.success, 'message': self.message,
            'parameters': self.parameters.to_dict(), 'std': self.std_dict(),
            'fitted': list(self.fitted), 'iterations': self.iterations,
            'evaluations': self.evaluations, 'cost': self.cost, 'sigma_mm': self.sigma,
            'records': self.n_records,
            'residuals': {'rms_xy_mm': self.rms_xy, 'max_xy_mm': self.max_xy,
                          'rms_z_mm': self.rms_z},
            'identifiability': {
                'rank': self.rank, 'fitted': len(self.fitted),
                'condition_number': self.condition_number,
                'singular_values': [float(s) for s in self.singular_values],
                'unidentifiable': list(self.unidentifiable), 'weakest': list(self.weakest),
                'solution': 'minimum-norm: no component along unidentifiable directions '
                            '(they keep their initial values)'},
            'correlations': list(self.correlations), 'rejected': list(self.rejected),
            'predicted_accuracy': self.predicted, 'elapsed_s': self.elapsed,
        }


def _to_file_units(vector):
    out = {}
    for name, value in zip(PARAM_NAMES, np.asarray(vector, dtype=float)):
        out[name] = math.degrees(value) if name in ANGLE_PARAMS else float(value)
    return out


class _Problem:
    """Residuals and Jacobian of the record model for one measurement set."""

    def __init__(self, records, base, free, z_weight, geometry):
        self.legs = records.legs
        self.plane = records.plane_z
        self.pose = np.flatnonzero(records.is_pose)
        self.home = records.home_index[self.pose]
        self.xy = records.table_xy[self.pose]
        self.base = np.asarray(base, dtype=float)
        self.free = np.asarray(free)
        self.z_weight = float(z_weight)
        self.geometry = geometry
        self._cache = {}

    @property
    def n_residuals(self):
        return 2 * self.pose.size + self.legs.shape[0]

    def vector(self, delta):
        """Full parameter vector for a change ``delta`` of the free parameters."""
        out = self.base.copy()
        out[self.free] += delta
        return out

    def _stack(self, focus):
        n = self.pose.size
        r = np.empty(self.n_residuals)
        r[:n] = focus[self.pose, 0] - focus[self.home, 0] - self.xy[:, 0]
        r[n:2 * n] = focus[self.pose, 1] - focus[self.home, 1] - self.xy[:, 1]
        r[2 * n:] = self.z_weight * (focus[:, 2] - self.plane)
        return r

    def residuals(self, delta):
        """Residual vector (weighted, mm); FK only (for finite differences)."""
        fk = forward(self.vector(delta), self.legs, geometry=self.geometry)
        if not np.all(fk.ok):
            return np.full(self.n_residuals, _INFEASIBLE_RESIDUAL)
        return self._stack(np.asarray(fk.focus))

    def evaluate(self, delta):
        """(residuals, Jacobian w.r.t. the free parameters) with one FK + Jacobian call.

        The last few evaluations are cached (the optimiser asks for the
        residuals and then the Jacobian of the same point; fits restart where
        the previous one ended).
        """
        key = np.asarray(delta, dtype=float)
        token = key.tobytes()
        if token in self._cache:
            return self._cache[token]
        try:
            focus, _, d_params = focus_jacobians(self.vector(key), self.legs,
                                                 geometry=self.geometry)
        except KinematicsError:
            focus = None
        if focus is None:
            r = np.full(self.n_residuals, _INFEASIBLE_RESIDUAL)
            jac = np.zeros((self.n_residuals, self.free.size))
        else:
            r = self._stack(focus)
            d = np.asarray(d_params)[:, :, self.free]
            n = self.pose.size
            jac = np.empty((self.n_residuals, self.free.size))
            jac[:n] = d[self.pose, 0] - d[self.home, 0]
            jac[n:2 * n] = d[self.pose, 1] - d[self.home, 1]
            jac[2 * n:] = self.z_weight * d[:, 2]
        if len(self._cache) >= 4:
            self._cache.pop(next(iter(self._cache)))
        self._cache[token] = (r, jac)
        return r, jac

    def feasible(self, delta):
        """True when the model at ``delta`` assembles every record."""
        return not np.all(self.evaluate(delta)[0] == _INFEASIBLE_RESIDUAL)

    def record_residuals(self, focus):
        """(N, 3) unweighted residuals per record, mm (x, y zero for home rows)."""
        out = np.zeros((self.legs.shape[0], 3))
        out[self.pose, :2] = focus[self.pose, :2] - focus[self.home, :2] - self.xy
        out[:, 2] = focus[:, 2] - self.plane
        return out


@functools.lru_cache(maxsize=8)
def _leg_directions(geometry):
    """Unit vectors e_i from joint A_i to tip a_i of the nominal machine at home, (3, 3)."""
    nominal = ParameterSet.nominal()
    fk = forward(nominal, home_legs(nominal, geometry.measuring_plane, geometry=geometry),
                 geometry=geometry)
    angles = np.array(BASE_ANGLES)
    joints = geometry.base_radius * np.column_stack([np.cos(angles), np.sin(angles),
                                                     np.zeros(3)])
    tips = np.asarray(fk.vertices)[0]
    return (tips - joints) / np.linalg.norm(tips - joints, axis=1)[:, None]


def _known_directions(free, geometry):
    """Named motions the record model is (nearly) blind to, unit vectors of the scaled space.

    - ``base translation x|y|z``: every joint A_i moved alike (x, y: no residual
      changes at all; z: only the absolute F_z sees it).
    - ``leg i along itself``: joint A_i moved by t along its nominal leg direction
      and the leg offset dl_i by -t; the tip circle only changes at second
      order in the leg-angle excursion.
    """
    directions = {}
    for axis in range(3):
        v = np.zeros(len(PARAM_NAMES))
        v[[axis, 3 + axis, 6 + axis]] = 1.0
        directions[f'base translation {"xyz"[axis]}'] = v
    for i, e in enumerate(_leg_directions(geometry)):
        v = np.zeros(len(PARAM_NAMES))
        v[3 * i:3 * i + 3] = e
        v[PARAM_INDEX[f'dl{i + 1}']] = -1.0
        directions[f'joint {i + 1} along leg {i + 1} (d{i + 1} along the leg, '
                   f'dl{i + 1} opposite)'] = v
    out = {}
    for name, v in directions.items():
        scaled = v[free] / TOLERANCES[free]
        if np.linalg.norm(scaled) > 0:
            out[name] = scaled / np.linalg.norm(scaled)
    return out


def _describe(direction_scaled, free, name='combination', **extra):
    """A direction of the scaled free space as a JSON-able dict in file units.

    ``coefficients``: the non-negligible terms, rounded, largest magnitude 1;
    ``vector``: all 21 components (mm, deg), same normalisation, unrounded.
    """
    vector = np.zeros(len(PARAM_NAMES))
    vector[free] = direction_scaled * TOLERANCES[free]
    coeffs = _to_file_units(vector)
    largest = max(abs(v) for v in coeffs.values())
    exact = [v / largest for v in coeffs.values()]
    coeffs = {k: v / largest for k, v in coeffs.items() if abs(v) > 0.02 * largest}
    sign = 1.0 if max(coeffs.values(), key=abs) > 0 else -1.0
    coeffs = {k: round(sign * v, 4) for k, v in coeffs.items()}
    terms = sorted(coeffs.items(), key=lambda kv: -abs(kv[1]))
    expression = ' '.join(f'{"+" if c > 0 else "-"} {abs(c):.3g} {n}' for n, c in terms)
    expression = expression.removeprefix('+ ')
    for prefix in ('1 ', '- 1 ', '+ 1 '):
        expression = expression.replace(f' {prefix}', f' {prefix[:-2]}')
    expression = expression.removeprefix('1 ')
    return dict({'name': name, 'expression': expression.replace('  ', ' '),
                 'coefficients': coeffs, 'vector': [sign * v for v in exact]}, **extra)


def _complement(basis, size):
    """Orthonormal basis (size, size - r) of the complement of ``basis`` (size, r)."""
    if basis.shape[1] == 0:
        return np.eye(size)
    u, _, _ = np.linalg.svd(basis, full_matrices=True)
    return u[:, basis.shape[1]:]


def _align(subspace, known):
    """Rotate an orthonormal ``subspace`` (n, k) so named directions in it come first.

    Returns a list of (name or None, unit vector) spanning the subspace.
    """
    out, remaining = [], subspace
    for name, unit in known.items():
        if remaining.shape[1] == 0:
            break
        coords = remaining.T @ unit
        if np.linalg.norm(coords) > 0.98:
            vector = remaining @ coords
            vector /= np.linalg.norm(vector)
            out.append((name, vector))
            q, sv, _ = np.linalg.svd(remaining - np.outer(vector, vector @ remaining),
                                     full_matrices=False)
            remaining = q[:, sv > 1e-6]
    out.extend((None, remaining[:, k]) for k in range(remaining.shape[1]))
    return out


def _equations(records):
    """Independent scalar equations the records give: 3 per distinct pose, 1 per home."""
    key = np.column_stack([records.plane_z, records.legs])
    rounded = np.round(key / DUPLICATE_TOLERANCE)
    poses = np.unique(rounded[records.is_pose], axis=0).shape[0]
    homes = np.unique(rounded[records.is_home], axis=0).shape[0]
    return 3 * poses + homes, poses, homes


def _structural_rank(free, planes, base, z_weight, geometry):
    """Rank of the fitted parameters for a rich design on ``planes`` (no data needed)."""
    return _structural_rank_cached(tuple(int(i) for i in free), tuple(planes),
                                   np.asarray(base, dtype=float).tobytes(), float(z_weight),
                                   geometry)


@functools.lru_cache(maxsize=32)
def _structural_rank_cached(free, planes, base, z_weight, geometry):
    free = np.array(free)
    base = np.frombuffer(base)
    tilt = np.radians([0.0, 5.0, 10.0, 15.0, 20.0])
    azimuth = np.radians(np.arange(0.0, 360.0, 30.0))
    rows = []
    for plane in planes:
        s_home = home_legs(base, plane, geometry=geometry)
        axis = axis_from_tilt_azimuth(np.repeat(tilt, azimuth.size),
                                      np.tile(azimuth, tilt.size))
        ik = inverse(base, np.full(len(axis), plane), axis, geometry=geometry)
        legs = np.vstack([s_home, ik.legs[ik.ok]])
        rows.append((np.full(len(legs), plane), legs))
    plane_z = np.concatenate([r[0] for r in rows])
    legs = np.vstack([r[1] for r in rows])
    kind = np.where(np.concatenate([np.arange(len(r[1])) == 0 for r in rows]), 'home', 'pose')
    reference = MeasurementSet.from_arrays(plane_z, kind, legs, np.zeros((len(legs), 2)))
    problem = _Problem(reference, base, free, z_weight, geometry)
    _, jac = problem.evaluate(np.zeros(free.size))
    s = np.linalg.svd(jac * TOLERANCES[free], compute_uv=False)
    return int(np.count_nonzero(s > 1e-8 * s[0]))


def _check(records, options, free, base, geometry, limits):
    if not isinstance(records, MeasurementSet):
        raise TypeError(f'records: expected a MeasurementSet, got {type(records).__name__}')
    if records.n_poses == 0:
        raise CalibrationDataError('records: no pose rows (only home rows); nothing to fit')
    low = records.legs < limits.stroke_min
    high = records.legs > limits.stroke_max
    if (low | high).any():
        i = int(np.flatnonzero((low | high).any(axis=1))[0])
        raise CalibrationDataError(
            f'{records.labels[i]}: legs {records.legs[i].tolist()} mm outside the stroke '
            f'[{limits.stroke_min}, {limits.stroke_max}] mm')
    fk = forward(base, records.legs, geometry=geometry)
    if not np.all(fk.ok):
        i = int(np.flatnonzero(~np.asarray(fk.ok))[0])
        raise CalibrationDataError(
            f'{records.labels[i]}: legs {records.legs[i].tolist()} mm cannot be assembled by '
            f'the initial model ({fk.messages[i]})')
    equations, poses, homes = _equations(records)
    needed = _structural_rank(free, records.planes, base, options.z_weight, geometry)
    if equations < needed:
        raise CalibrationDataError(
            f'records: {poses} distinct pose rows and {homes} home rows give {equations} '
            f'equations for {needed} identifiable parameters; measure at least '
            f'{math.ceil((needed - equations) / 3)} more distinct poses')
    return needed


def _fit(problem, basis, start, options, callback, counters, loss='linear', f_scale=1.0,
         settle=FIT_SETTLE, max_iterations=None):
    """Least squares in the coordinates of ``basis`` (scaled identifiable directions).

    Stops at scipy's tolerances (:data:`FIT_TOLERANCE`), when the RMS weighted
    residual falls below :data:`RESIDUAL_FLOOR` (exact data), or when an
    accepted step lowers the cost by less than the fraction ``settle``, or
    after ``max_iterations`` (default ``options.max_iterations``).
    Returns (delta, status).
    """
    scale = TOLERANCES[problem.free]
    origin = np.asarray(start, dtype=float)

    def delta(z):
        return origin + scale * (basis @ z)

    if options.jacobian == 'analytic':
        def fun(z):
            return problem.evaluate(delta(z))[0]

        def jac(z):
            return problem.evaluate(delta(z))[1] * scale @ basis
    else:
        def fun(z):
            return problem.residuals(delta(z))
        jac = options.jacobian

    n_xy = 2 * problem.pose.size
    floor = 0.5 * problem.n_residuals * RESIDUAL_FLOOR ** 2
    state = {'stop': None, 'cost': math.inf}

    def on_iteration(intermediate_result):
        counters['iterations'] += 1
        cost = float(intermediate_result.cost)
        if callback is not None:
            r = intermediate_result.fun
            rms = float(np.sqrt(np.mean(r[:n_xy] ** 2))) if n_xy else 0.0
            if callback(counters['iterations'], cost, rms) is False:
                state['stop'] = 'cancelled'
                raise StopIteration
        previous, state['cost'] = state['cost'], cost
        if cost <= floor or previous > cost > previous * (1.0 - settle):
            raise StopIteration
        if intermediate_result.nit >= (max_iterations or options.max_iterations):
            state['stop'] = 'max_iterations'
            raise StopIteration

    solution = least_squares(fun, np.zeros(basis.shape[1]), jac=jac, method='trf',
                             loss=loss, f_scale=f_scale, ftol=FIT_TOLERANCE,
                             xtol=FIT_TOLERANCE, gtol=FIT_TOLERANCE,
                             max_nfev=20 * options.max_iterations, callback=on_iteration)
    counters['evaluations'] += solution.nfev
    if state['stop'] is None and solution.status == 0:
        state['stop'] = 'max_iterations'
    return delta(solution.x), state['stop'] or 'converged'


def identify(records, options=None, callback=None, geometry=Geometry(),
             limits=MachineLimits()):
    """Identify the machine's parameters from a measurement set.

    Stages: (1) least squares from the initial model in the span of the
    directions the records can see at all (singular value above
    ``null_tolerance``); (2) with ``robust``, a soft-L1 fit and rejection of
    gross errors, then least squares without them; (3) directions the data
    determine worse than ``std_limit`` tolerance bands are dropped too and the
    fit repeated in what is left. Every dropped direction keeps the initial
    model's value (minimum-norm solution) and is listed in
    ``result.unidentifiable`` with the reason.

    Parameters
    ----------
    records : MeasurementSet
        Home and pose rows (mm).
    options : IdentificationOptions, optional
        Robust mode, parameter subset, iteration cap, weights (defaults if None).
    callback : callable, optional
        ``callback(iteration, cost, rms)`` after every optimiser iteration:
        ``iteration`` counts across all stages (int, from 1), ``cost`` is 0.5 *
        sum of squared weighted residuals (mm²), ``rms`` the RMS x/y residual
        (mm). Return ``False`` to cancel: the result then has ``status ==
        'cancelled'`` and holds the last iterate.
    geometry, limits : Geometry, MachineLimits
        Nominal geometry; leg inputs outside the limits' stroke are refused.

    Returns
    -------
    IdentificationResult
        ``result.to_dict()`` is JSON-able (mm, deg).

    Raises
    ------
    CalibrationDataError
        (a ValueError) For data that cannot calibrate: no pose rows, leg
        inputs outside the stroke or not assembled by the initial model,
        fewer independent equations (3 per distinct pose, 1 per home row)
        than identifiable parameters (duplicate poses count once).
    TypeError
        If ``records`` is not a MeasurementSet.

    Examples
    --------
    >>> result = identify(MeasurementSet.from_csv('m.csv'),
    ...                   IdentificationOptions(robust=True))   # doctest: +SKIP
    >>> result.parameters.to_yaml('params.yaml')                 # doctest: +SKIP
    >>> json.dumps(result.to_dict())                             # doctest: +SKIP
    """
    started = time.perf_counter()
    options = IdentificationOptions() if options is None else options
    free = np.array([PARAM_INDEX[n] for n in options.fitted])
    base = (ParameterSet.nominal() if options.initial is None else options.initial).vector
    needed = _check(records, options, free, base, geometry, limits)
    counters = {'iterations': 0, 'evaluations': 0}
    zero = np.zeros(free.size)
    scale = TOLERANCES[free]

    def restart(problem, delta, basis):
        """``delta`` projected on ``basis``, or the initial model if that does not assemble."""
        projected = scale * (basis @ (basis.T @ (delta / scale)))
        return projected if problem.feasible(projected) else zero

    problem = _Problem(records, base, free, options.z_weight, geometry)
    _, s, vt = _scaled_svd(problem, zero)
    seen = vt[s > options.null_tolerance * s[0]].T
    basis = seen
    kept = np.arange(len(records))
    rejected = {}
    adaptive = options.std_limit is not None
    if adaptive and options.noise_std is not None:
        basis = _informative(problem, zero, seen, options.noise_std, options)
    if adaptive:
        delta, status = _fit(problem, basis, zero, options, callback, counters,
                             settle=NOISE_FIT_SETTLE, max_iterations=NOISE_FIT_ITERATIONS)
        status = 'cancelled' if status == 'cancelled' else 'converged'
    else:
        delta, status = _fit(problem, basis, zero, options, callback, counters)
    if options.robust and status == 'converged':
        sigma = _robust_sigma(problem.evaluate(delta)[0][:2 * problem.pose.size])
        if adaptive and options.noise_std is None:
            basis = _informative(problem, zero, seen, sigma, options)
            delta = restart(problem, delta, basis)
        if sigma > 0:
            delta, status = _fit(problem, basis, delta, options, callback, counters,
                                 loss='soft_l1', f_scale=2.0 * sigma)
        # Screen with the robust noise estimate, then re-test every record with the
        # classical estimate of the records kept, until the rejected set is stable.
        previous, sigma = None, None
        for _ in range(MAX_REJECTION_ROUNDS):
            if status != 'converged':
                break
            rejected = _outliers(records, kept, problem, basis, delta, options, geometry,
                                 sigma)
            if previous is not None and set(rejected) == set(previous):
                break
            kept = np.array([i for i in range(len(records)) if i not in rejected])
            used = records.select(kept)
            _check(used, options, free, base, geometry, limits)
            problem = _Problem(used, base, free, options.z_weight, geometry)
            delta, status = _fit(problem, basis, delta, options, callback, counters)
            previous = rejected
            sigma = _sigma(problem, delta, basis, options)
    if adaptive and status == 'converged':
        sigma = _sigma(problem, delta, basis, options)
        final = _informative(problem, zero, seen, sigma, options)
        if final.shape[1] != basis.shape[1] or not np.allclose(final, basis):
            basis = final
            delta = restart(problem, delta, basis)
        delta, status = _fit(problem, basis, delta, options, callback, counters)
    return _result(records, kept, problem, delta, basis, options, status, counters, rejected,
                   needed, started, geometry)


def _scaled_svd(problem, delta):
    """SVD (U, s, Vt) of the tolerance-scaled Jacobian at ``delta``."""
    _, jac = problem.evaluate(delta)
    return np.linalg.svd(jac * TOLERANCES[problem.free], full_matrices=False)


def _informative(problem, delta, basis, sigma, options):
    """The directions of ``basis`` the data determine to ``std_limit`` tolerance bands.

    Uses the SVD at ``delta`` (the initial model): a direction with scaled
    singular value s has standard deviation sigma / s tolerance bands.
    """
    if not math.isfinite(sigma):
        return basis
    _, s, vt = _scaled_svd(problem, delta)
    with np.errstate(divide='ignore'):
        keep = (s > options.null_tolerance * s[0]) & (sigma / s <= options.std_limit)
    if np.count_nonzero(keep) >= basis.shape[1]:
        return basis
    return vt[keep].T


def _sigma(problem, delta, basis, options):
    """Table-alignment noise, mm: given, or from the x/y residuals and their dof."""
    if options.noise_std is not None:
        return float(options.noise_std)
    r, jac = problem.evaluate(delta)
    u, sv, _ = np.linalg.svd((jac * TOLERANCES[problem.free]) @ basis, full_matrices=False)
    n_xy = 2 * problem.pose.size
    rank = int(np.count_nonzero(sv > 1e-12 * sv[0])) if sv.size else 0
    dof = n_xy - np.sum(u[:n_xy, :rank] ** 2)
    return float(np.sqrt(np.sum(r[:n_xy] ** 2) / dof)) if dof >= 1.0 else float('nan')


def _robust_sigma(residuals):
    """Normal-consistent robust standard deviation (1.4826 * MAD), mm."""
    if residuals.size == 0:
        return 0.0
    return float(1.4826 * np.median(np.abs(residuals - np.median(residuals))))


def _outliers(records, kept, problem, basis, delta, options, geometry, sigma=None):
    """Pose records whose studentized x/y residual is beyond the robust threshold.

    Residuals of the used records are divided by sqrt(1 - h) (h: leverage of
    the row in the current fit) so that well-fitted high-leverage records do
    not hide; the noise is ``sigma`` or, if None, 1.4826 * MAD of those
    (robust, for the first screening); a record is an outlier when
    its 2-axis norm exceeds sqrt(2 ln(P / p)) noise units (P pose records,
    p = ``outlier_probability``: the chance that clean Gaussian data lose a
    record). Returns ``{index: (score, residual (3,) mm)}``, worst first, at
    most ``max_rejected_fraction`` of the poses.
    """
    full = _Problem(records, problem.base, problem.free, options.z_weight, geometry)
    fk = forward(full.vector(delta), records.legs, geometry=geometry)
    res = full.record_residuals(np.asarray(fk.focus))
    _, jac = problem.evaluate(delta)
    u, sv, _ = np.linalg.svd((jac * TOLERANCES[problem.free]) @ basis, full_matrices=False)
    rank = int(np.count_nonzero(sv > 1e-12 * sv[0])) if sv.size else 0
    leverage = np.sum(u[:, :rank] ** 2, axis=1)
    n = problem.pose.size
    used = kept[problem.pose]
    student = res[:, :2].copy()
    for axis in range(2):
        room = np.clip(1.0 - leverage[axis * n:(axis + 1) * n], 1e-6, None)
        student[used, axis] /= np.sqrt(room)
    if sigma is None:
        sigma = _robust_sigma(student[used].ravel())
    if not sigma > 0:
        return {}
    score = np.linalg.norm(student, axis=1) / sigma
    threshold = math.sqrt(2.0 * math.log(records.n_poses / options.outlier_probability))
    candidates = np.flatnonzero(records.is_pose & (score > threshold))
    limit = int(options.max_rejected_fraction * records.n_poses)
    worst = candidates[np.argsort(-score[candidates])][:limit]
    return {int(i): (float(score[i]), res[i]) for i in worst}


def _result(records, kept, problem, delta, basis, options, status, counters, rejected,
            needed, started, geometry):
    free = problem.free
    scale = TOLERANCES[free]
    if not problem.feasible(delta):
        status, delta = 'failed', np.zeros(free.size)
    r, jac = problem.evaluate(delta)
    scaled = jac * scale
    s_all = np.linalg.svd(scaled, compute_uv=False)
    top = s_all[0] if s_all.size and s_all[0] > 0 else 1.0
    _, sb, vbt = np.linalg.svd(scaled @ basis, full_matrices=False)
    sigma = _sigma(problem, delta, basis, options)
    directions = basis @ vbt.T
    inverse_s2 = np.divide(1.0, sb ** 2, out=np.zeros_like(sb), where=sb > 0)
    cov_scaled = (sigma ** 2) * (directions * inverse_s2) @ directions.T
    size = len(PARAM_NAMES)
    covariance = np.zeros((size, size))
    covariance[np.ix_(free, free)] = cov_scaled * np.outer(scale, scale)
    std = np.sqrt(np.clip(np.diag(covariance), 0.0, None))

    known = _known_directions(free, geometry)
    # How well the records determine a direction v is judged where the choice
    # was made, at the initial model: std(v) = sigma * |S^-1 V v| over the
    # directions the records see at all.
    _, s0, vt0 = _scaled_svd(problem, np.zeros(free.size))
    seen = s0 > options.null_tolerance * s0[0]
    unidentifiable, prior = [], np.zeros((size, size))
    for name, vector in _align(_complement(basis, free.size), known):
        coords = vt0 @ vector
        if np.linalg.norm(coords[seen]) < 1e-6:
            reason = 'no residual changes along it'
            spread, relative = None, float(np.linalg.norm(scaled @ vector) / top)
        else:
            inverse = float(np.linalg.norm(coords[seen] / s0[seen]))
            spread = sigma * inverse
            relative = float(1.0 / (inverse * s0[0]))
            reason = (f'the records determine it to +-{spread:.3g} tolerance bands '
                      f'(std_limit {options.std_limit:g})')
        unidentifiable.append(_describe(vector, free, name or 'combination',
                                        singular_value=relative, std_bands=spread,
                                        reason=reason))
        full = np.zeros(size)
        full[free] = vector * scale
        prior += np.outer(full, full) / 3.0
    weakest = tuple(_describe(directions[:, k], free, 'weakest identified',
                              singular_value=float(sb[k] / top),
                              std_bands=float(sigma / sb[k]) if sb[k] > 0 else None)
                    for k in range(sb.size - 1, max(sb.size - 4, -1), -1))

    vector = problem.vector(delta)
    parameters = ParameterSet.from_vector(vector)
    fk = forward(vector, records.legs, geometry=geometry)
    full_problem = _Problem(records, problem.base, free, options.z_weight, geometry)
    residuals = full_problem.record_residuals(np.asarray(fk.focus))
    used_rows = residuals[kept]
    pose_rows = used_rows[records.is_pose[kept]]
    rms_xy = float(np.sqrt(np.mean(pose_rows[:, :2] ** 2)))
    max_xy = float(np.linalg.norm(pose_rows[:, :2], axis=1).max())
    rms_z = float(np.sqrt(np.mean(used_rows[:, 2] ** 2)))
    rejected_list = tuple(
        dict(records.record(i), residual_mm=[float(v) for v in res], score=score)
        for i, (score, res) in sorted(rejected.items()))
    predicted = None
    if options.predict_accuracy and math.isfinite(sigma):
        from rps_calib.calibration.evaluation import predicted_accuracy
        predicted = predicted_accuracy(parameters, covariance + prior, geometry=geometry)
    messages = {'converged': 'converged', 'max_iterations':
                f'stopped after max_iterations = {options.max_iterations}',
                'cancelled': 'cancelled by the callback',
                'failed': 'failed: the fit left the region where the model assembles every '
                          'record; the initial model is returned'}
    rank = int(basis.shape[1])
    message = (f'{messages[status]}: {counters["iterations"]} iterations, rms xy '
               f'{rms_xy:.4g} mm, {rank} of {free.size} directions identified '
               f'(structural {needed})')
    if rejected_list:
        message += ', rejected ' + ', '.join(r['label'] for r in rejected_list)
    return IdentificationResult(
        parameters=parameters, std=std, covariance=covariance,
        predictive_covariance=covariance + prior, status=status,
        message=message, iterations=counters['iterations'],
        evaluations=counters['evaluations'], cost=float(0.5 * r @ r), sigma=sigma,
        residuals=residuals, rms_xy=rms_xy, max_xy=max_xy, rms_z=rms_z, rank=rank,
        singular_values=s_all / top,
        condition_number=float(sb[0] / sb[-1]) if sb.size and sb[-1] > 0 else float('inf'),
        unidentifiable=tuple(unidentifiable), weakest=weakest,
        correlations=_correlations(covariance, free), rejected=rejected_list,
        predicted=predicted, fitted=options.fitted, n_records=int(kept.size),
        structural_rank=needed, elapsed=time.perf_counter() - started)


def _correlations(covariance, free, count=5):
    """The ``count`` strongest |correlations| between fitted parameters."""
    sub = covariance[np.ix_(free, free)]
    std = np.sqrt(np.diag(sub))
    good = std > 0
    out = []
    if good.sum() >= 2:
        idx = free[good]
        corr = sub[np.ix_(good, good)] / np.outer(std[good], std[good])
        i, j = np.triu_indices(idx.size, k=1)
        order = np.argsort(-np.abs(corr[i, j]))[:count]
        out = [{'a': PARAM_NAMES[idx[i[k]]], 'b': PARAM_NAMES[idx[j[k]]],
                'rho': float(corr[i[k], j[k]])} for k in order]
    return tuple(out)
