"""Identification of the 21 kinematic parameters from a measurement set.

The fit moves only in the span of the directions the records determine
(truncated-SVD Levenberg-Marquardt), so the solution is the *minimum-norm* one:
its component along every unidentifiable direction keeps the initial model's
value (from nominal: d1x + d2x + d3x = 0 and d1y + d2y + d3y = 0). The
translations do not change the accuracy score (table offsets relative to
home, and F_z); the others change it little by construction, and the
predicted accuracy includes their prior spread.

Stages of :func:`identify`: a first fit in the span of the directions some
residual sees that only has to estimate sigma; (with ``robust``) a soft-L1 fit
and rejection of gross errors; the final least-squares fit without the
directions the data determine worse than ``std_limit`` tolerance bands.

The parts, by concern (this module re-exports their public names):

* :mod:`~rps_calib.calibration.identification.types`: options, result, JSON form;
* :mod:`~rps_calib.calibration.identification.residual_problem`: the record model's residuals
  and analytic Jacobian (``docs/model.md``);
* :mod:`~rps_calib.calibration.identification.identifiability`: which directions the records
  determine, covariance, data checks;
* :mod:`~rps_calib.calibration.identification.rejection`: robust rejection of gross errors;
* :mod:`~rps_calib.calibration.identification.fitting`: the least-squares fits.
"""
from dataclasses import dataclass, fields, replace
import time

import numpy as np

from rps_calib.calibration.accuracy.prediction import predict_fit
from rps_calib.calibration.identification.fitting import (FitRun, NOISE_FIT_ITERATIONS,
                                                          NOISE_FIT_SETTLE)
from rps_calib.calibration.identification.identifiability import (analyse, check_records,
                                                                  informative, linearise,
                                                                  noise_sigma, seen_directions)
from rps_calib.calibration.identification.types import (CalibrationDataError,
                                                        Identifiability,
                                                        IdentificationOptions,
                                                        IdentificationResult)
from rps_calib.calibration.identification.rejection import outliers, robust_sigma
from rps_calib.calibration.identification.residual_problem import ResidualProblem
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import forward
from rps_calib.model.parameters import PARAM_INDEX, TOLERANCES, ParameterSet

__all__ = ['CalibrationDataError', 'IdentificationOptions', 'IdentificationResult',
           'identify']

#: Cap on reject-and-refit rounds of the robust option.
MAX_REJECTION_ROUNDS = 6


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
    needed = check_records(records, options, free, base, geometry, limits)
    run = FitRun(options, callback)
    zero = np.zeros(free.size)
    scale = TOLERANCES[free]

    def restart(problem, delta, basis):
        """``delta`` projected on ``basis``, or the initial model if that does not assemble."""
        projected = scale * (basis @ (basis.T @ (delta / scale)))
        return projected if problem.feasible(projected) else zero

    problem = ResidualProblem(records, base, free, options.z_weight, geometry)
    seen = seen_directions(problem, options)
    basis = seen
    kept = np.arange(len(records))
    rejected = {}
    adaptive = options.std_limit is not None
    if adaptive and options.noise_std is not None:
        basis = informative(problem, seen, options.noise_std, options)
    if adaptive:
        fit = run.fit(problem, basis, zero, settle=NOISE_FIT_SETTLE,
                      max_iterations=NOISE_FIT_ITERATIONS)
        delta, status = fit.delta, 'cancelled' if fit.status == 'cancelled' else 'converged'
    else:
        fit = run.fit(problem, basis, zero)
        delta, status = fit.delta, fit.status
    if options.robust and status == 'converged':
        sigma = robust_sigma(problem.evaluate(delta)[0][:2 * problem.pose.size])
        if adaptive and options.noise_std is None:
            basis = informative(problem, seen, sigma, options)
            delta = restart(problem, delta, basis)
        if sigma > 0:
            fit = run.fit(problem, basis, delta, loss='soft_l1', f_scale=2.0 * sigma)
            delta, status = fit.delta, fit.status
        # Screen with the robust noise estimate, then re-test every record with the
        # classical estimate of the records kept, until the rejected set is stable.
        previous, sigma = None, None
        lin = linearise(problem, delta, basis)
        for _ in range(MAX_REJECTION_ROUNDS):
            if status != 'converged':
                break
            rejected = outliers(records, kept, problem, delta, lin, options, sigma)
            if previous is not None and set(rejected) == set(previous):
                break
            kept = np.array([i for i in range(len(records)) if i not in rejected])
            used = records.select(kept)
            check_records(used, options, free, base, geometry, limits)
            problem = ResidualProblem(used, base, free, options.z_weight, geometry)
            fit = run.fit(problem, basis, delta)
            delta, status = fit.delta, fit.status
            previous = rejected
            lin = linearise(problem, delta, basis)
            sigma = noise_sigma(lin, options)
    if adaptive and status == 'converged':
        sigma = noise_sigma(linearise(problem, delta, basis), options)
        final = informative(problem, seen, sigma, options)
        if final.shape[1] != basis.shape[1] or not np.allclose(final, basis):
            basis = final
            delta = restart(problem, delta, basis)
        fit = run.fit(problem, basis, delta)
        delta, status = fit.delta, fit.status
    if not problem.feasible(delta):
        status, delta = 'failed', zero
    return _result(_Outcome(records, kept, problem, delta, basis, status, rejected), run,
                   needed, started)


@dataclass(frozen=True)
class _Outcome:
    """Where the stages of :func:`identify` ended: the records used and the solution."""

    records: object
    kept: np.ndarray
    problem: ResidualProblem
    delta: np.ndarray
    basis: np.ndarray
    status: str
    rejected: dict


@dataclass(frozen=True)
class _RecordFit:
    """Residuals of every input record at the solution, mm, and their summary."""

    residuals: np.ndarray
    rms_xy: float
    max_xy: float
    rms_z: float


def _record_fit(outcome, vector):
    """:class:`_RecordFit` of the model ``vector`` (vector units) over the input records."""
    records, kept, problem = outcome.records, outcome.kept, outcome.problem
    fk = forward(vector, records.legs, geometry=problem.geometry)
    full = ResidualProblem(records, problem.base, problem.free, problem.z_weight,
                           problem.geometry)
    residuals = full.record_residuals(np.asarray(fk.focus))
    used_rows = residuals[kept]
    pose_rows = used_rows[records.is_pose[kept]]
    return _RecordFit(residuals=residuals,
                      rms_xy=float(np.sqrt(np.mean(pose_rows[:, :2] ** 2))),
                      max_xy=float(np.linalg.norm(pose_rows[:, :2], axis=1).max()),
                      rms_z=float(np.sqrt(np.mean(used_rows[:, 2] ** 2))))


_OUTCOMES = {'converged': 'converged', 'cancelled': 'cancelled by the callback',
             'failed': 'failed: the fit left the region where the model assembles every '
                       'record; the initial model is returned'}


def _result(outcome, run, needed, started):
    """The :class:`IdentificationResult` of ``outcome`` (``needed``: structural rank;
    ``started``: ``time.perf_counter()`` at the start of :func:`identify`)."""
    problem, options = outcome.problem, run.options
    analysis = analyse(problem, outcome.delta, outcome.basis, options, problem.geometry)
    vector = problem.vector(outcome.delta)
    parameters = ParameterSet.from_vector(vector)
    fit = _record_fit(outcome, vector)
    rejected = tuple(
        dict(outcome.records.record(i), residual_mm=[float(v) for v in res], score=score)
        for i, (score, res) in sorted(outcome.rejected.items()))
    outcome_text = _OUTCOMES.get(
        outcome.status, f'stopped after max_iterations = {options.max_iterations}')
    message = (f'{outcome_text}: {run.iterations} iterations, rms xy {fit.rms_xy:.4g} mm, '
               f'{analysis.rank} of {problem.free.size} directions identified '
               f'(structural {needed})')
    if rejected:
        message += ', rejected ' + ', '.join(r['label'] for r in rejected)
    r, _ = problem.evaluate(outcome.delta)
    result = IdentificationResult(
        **{f.name: getattr(analysis, f.name) for f in fields(Identifiability)},
        parameters=parameters, status=outcome.status,
        message=message, iterations=run.iterations, evaluations=run.evaluations,
        cost=float(0.5 * r @ r), residuals=fit.residuals,
        rms_xy=fit.rms_xy, max_xy=fit.max_xy, rms_z=fit.rms_z, rejected=rejected,
        predicted=None, fitted=options.fitted, n_records=int(outcome.kept.size),
        structural_rank=needed, elapsed=time.perf_counter() - started,
        qualification=options.qualification)
    if not options.predict_accuracy:
        return result
    predicted = predict_fit(result, outcome.records, options.noise_std, options.z_weight,
                            geometry=problem.geometry)
    return replace(result, predicted=predicted, elapsed=time.perf_counter() - started)
