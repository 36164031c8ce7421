"""The least-squares fits of the identification, in the span of the identifiable directions.

scipy's ``least_squares`` (trust-region reflective, the bounded variant of
Levenberg-Marquardt) with the analytic Jacobian of the residual problem,
moving only along a basis of the tolerance-scaled parameter space (truncated
SVD): the solution keeps the start's component along every other direction
(minimum-norm from nominal). Residuals in mm, parameters in vector units (mm,
rad), as in ``docs/model.md``.
"""
from dataclasses import dataclass
import math

import numpy as np
from scipy.optimize import least_squares

from rps_calib.model.parameters import TOLERANCES

#: Convergence tolerance of the fits (scipy ftol = xtol = gtol).
FIT_TOLERANCE = 1e-10
#: A fit has converged when an accepted step lowers the cost by less than this fraction.
FIT_SETTLE = 1e-9
#: The first fit only has to estimate the noise: it stops once a step lowers the cost by
#: less than this fraction (the cost settles long before weakly determined directions do).
NOISE_FIT_SETTLE = 1e-2
#: Iteration cap of that first fit.
NOISE_FIT_ITERATIONS = 10
#: RMS weighted residual (mm) below which the data are fitted exactly: stop.
RESIDUAL_FLOOR = 1e-11


@dataclass(frozen=True)
class Fit:
    """Outcome of one fit: ``delta`` of the free parameters (vector units) and ``status``
    (``'converged'``, ``'max_iterations'`` or ``'cancelled'``)."""

    delta: np.ndarray
    status: str


class FitRun:
    """The fits of one identification: options, progress callback and counters.

    ``iterations`` and ``evaluations`` count across every fit of the run; the
    callback sees ``(iteration, cost, rms)`` as documented in
    :func:`~rps_calib.calibration.identification.estimate.identify`.
    """

    def __init__(self, options, callback=None):
        self.options = options
        self.callback = callback
        self.iterations = 0
        self.evaluations = 0

    def fit(self, problem, basis, start, *, loss='linear', f_scale=1.0, settle=FIT_SETTLE,
            max_iterations=None):
        """Least squares in the coordinates of ``basis`` (scaled identifiable directions).

        Starts at ``start`` (delta of the free parameters). Stops at scipy's
        tolerances (:data:`FIT_TOLERANCE`), when the RMS weighted residual falls
        below :data:`RESIDUAL_FLOOR` (exact data), when an accepted step lowers
        the cost by less than the fraction ``settle``, or after ``max_iterations``
        (default ``options.max_iterations``). Returns a :class:`Fit`.
        """
        options = self.options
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
        cap = max_iterations or options.max_iterations
        state = {'stop': None, 'cost': math.inf}

        def on_iteration(intermediate_result):
            self.iterations += 1
            cost = float(intermediate_result.cost)
            if self.callback is not None:
                r = intermediate_result.fun
                rms = float(np.sqrt(np.mean(r[:n_xy] ** 2))) if n_xy else 0.0
                if self.callback(self.iterations, cost, rms) is False:
                    state['stop'] = 'cancelled'
                    raise StopIteration
            previous, state['cost'] = state['cost'], cost
            if cost <= floor or previous > cost > previous * (1.0 - settle):
                raise StopIteration
            if intermediate_result.nit >= cap:
                state['stop'] = 'max_iterations'
                raise StopIteration

        solution = least_squares(fun, np.zeros(basis.shape[1]), jac=jac, method='trf',
                                 loss=loss, f_scale=f_scale, ftol=FIT_TOLERANCE,
                                 xtol=FIT_TOLERANCE, gtol=FIT_TOLERANCE,
                                 max_nfev=20 * options.max_iterations, callback=on_iteration)
        self.evaluations += solution.nfev
        if state['stop'] is None and solution.status == 0:
            state['stop'] = 'max_iterations'
        return Fit(delta(solution.x), state['stop'] or 'converged')
