"""Types of the identification: its options, its result and the result's serialization.

:class:`IdentificationOptions` says how
:func:`~rps_calib.calibration.identification.estimate.identify`
fits; :class:`IdentificationResult` holds what it found, in vector units (mm,
rad), and :meth:`IdentificationResult.to_dict` is its one JSON form (mm and
degrees), the form the CLI, the reports and the calibration node's report
build on. Parameters and tolerance bands as in ``docs/model.md``.
"""
from dataclasses import dataclass, field
import math

import numpy as np

from rps_calib.model.parameters import PARAM_INDEX, PARAM_NAMES, ParameterSet, to_file_units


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
        Predict the grid accuracy of the fit
        (:func:`rps_calib.calibration.accuracy.prediction.predict_fit`).
    jacobian : str
        ``'analytic'`` (default) or a scipy finite-difference scheme
        (``'2-point'``, ``'3-point'``), for benchmarks.
    initial : ParameterSet or None
        Starting model (default nominal).
    qualification : dict or None
        The noise qualification the weights come from
        (:meth:`rps_calib.calibration.quality.qualification.Qualification.to_dict`); recorded in
        the result. :func:`rps_calib.calibration.quality.qualification.identification_options`
        sets it with ``z_weight``.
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
    qualification: dict = None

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
class Identifiability:
    """What a fit determines, at its solution. Vector units (mm, rad) unless stated.

    Attributes
    ----------
    sigma : float, table-alignment noise used, mm.
    covariance, predictive_covariance : (21, 21); the latter adds the prior spread
        (uniform in the tolerance bands) along the directions not identified.
    std : (21,) standard deviations from ``covariance``.
    rank : int, identified directions.
    singular_values : scaled Jacobian at the solution, relative to the largest.
    condition_number : float, largest over smallest kept singular value.
    unidentifiable, weakest, correlations : tuples of dicts, see
        :class:`IdentificationResult`.
    """

    sigma: float
    covariance: np.ndarray
    predictive_covariance: np.ndarray
    std: np.ndarray
    rank: int
    singular_values: np.ndarray
    condition_number: float
    unidentifiable: tuple
    weakest: tuple
    correlations: tuple


@dataclass(frozen=True)
class IdentificationResult(Identifiability):
    """Outcome of :func:`~rps_calib.calibration.identification.estimate.identify`: the fit and, as
    an :class:`Identifiability`, what it determines.

    Arrays in vector units (mm, rad); :meth:`to_dict` is the JSON form (mm, deg).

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
    predicted : AccuracyPrediction or None
        :func:`rps_calib.calibration.accuracy.prediction.predict_fit` of the fit (None
        when ``options.predict_accuracy`` is off or nothing was identified).
    fitted : tuple of str
        Fitted parameter names.
    elapsed : float
        Wall time, s.
    qualification : dict or None
        The qualification the weights came from (``options.qualification``).
    """

    parameters: ParameterSet
    status: str
    message: str
    iterations: int
    evaluations: int
    cost: float
    residuals: np.ndarray
    rms_xy: float
    max_xy: float
    rms_z: float
    rejected: tuple
    predicted: object
    fitted: tuple
    n_records: int
    structural_rank: int
    elapsed: float = field(default=0.0)
    qualification: dict = None

    @property
    def success(self):
        """True when the fit converged."""
        return self.status == 'converged'

    def std_dict(self):
        """Standard deviations ``{name: value}`` in mm and degrees."""
        return to_file_units(self.std)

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
            'predicted_accuracy': (None if self.predicted is None
                                   else self.predicted.to_dict()),
            'elapsed_s': self.elapsed,
            'qualification': self.qualification,
        }
