"""Predicted distribution of the grid-maximum focus error of an identified model.

The score of docs/model.md ("The accuracy score") is the largest focus
error |e| over the grid of one plane. Where the truth p is unknown, the fit
says how far it may be from the model p̂: δp = p - p̂ is drawn from the
posterior of the fit,

    δp = c · L_id z + L_prior z',     z, z' ~ N(0, I),

with L_id L_idᵀ the covariance of the identified directions at the noise σ
of the fit, L_prior L_priorᵀ the spread that the directions the records do
not determine leave in the model (the truth's component along them is
uniform in the tolerance bands; with the records at hand it is K P Kᵀ,
K = I - B (J B)⁺ J, where the fit in the identified span B partly absorbs
it through the record Jacobian J), and c the noise
uncertainty: c = 1 for a known (qualified) noise, else c² = ν / χ²_ν with
ν the degrees of freedom of the σ estimate (the posterior of σ² under the
Jeffreys prior). Each draw is pushed through the *linearised* score
e_t = G_t δp (G_t from :func:`rps_calib.calibration.accuracy.evaluation.error_sensitivity`
at the model, every grid target t) and the grid maximum max_t |e_t| is kept;
the quantiles of those maxima over the draws are the predicted p50, p95 (and
any other confidence) per plane. :func:`exact_max_errors` scores the same
draws with full forward/inverse kinematics to check the linearisation.

This is the suite's one predicted accuracy: :func:`predict_fit` runs it on a fit, and
``identify()``, the CLI and its reports, the studies, the calibration node and the auto
calibration all go through it. Its coverage (how often the p95 covers the true grid
maximum) is measured by ``rps-calib target-study`` (``bench/results/target_study.md``:
95.1 % / 97.6 % on the measuring / highest plane over 1600 random machines at 50 poses).
A parameter set carries one figure of it, :attr:`AccuracyPrediction.worst`: the largest
``bound`` over the planes.
"""
from dataclasses import dataclass
import math

import numpy as np

from rps_calib.calibration.accuracy.evaluation import (default_planes, error_sensitivity,
                                                       score_model)
from rps_calib.model.geometry import Geometry
from rps_calib.model.jacobians import focus_jacobians
from rps_calib.model.parameters import TOLERANCES, ParameterSet

#: Monte Carlo draws of the posterior per prediction.
DEFAULT_SAMPLES = 500
#: Default confidence of the accuracy bound (the p95 of the grid maximum).
DEFAULT_CONFIDENCE = 0.95
#: What the predicted numbers are, for JSON and reports.
MEANING = ('per plane, quantiles of the grid maximum |focus error| (docs/model.md score) '
           'over draws of where the true parameters may be given the fit: p50 the median, '
           'p95 the 95th percentile, bound the quantile at the stated confidence (the '
           'accuracy proven at that confidence); worst_bound, the largest bound, is the '
           "figure of the parameter set")
#: Draws pushed through the score at once (bounds the memory to ~40 MB per plane).
_CHUNK = 250


def _factor(covariance):
    """L with L Lᵀ = ``covariance`` (symmetric PSD, 21 x 21), from its eigenvectors."""
    covariance = np.asarray(covariance, dtype=float)
    values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
    return vectors * np.sqrt(np.clip(values, 0.0, None))


@dataclass(frozen=True)
class Posterior:
    """Where the true parameters may be, given a fit (vector units: mm, rad).

    Attributes
    ----------
    model : ParameterSet
        The identified parameters p̂.
    identified : ndarray, shape (21, 21)
        Covariance of p̂ along the identified directions at the noise ``sigma``.
    prior : ndarray, shape (21, 21)
        Spread of the truth along the directions not identified.
    dof : float or None
        Degrees of freedom of the noise estimate; None when the noise is
        known (then no noise uncertainty is added).
    """

    model: ParameterSet
    identified: np.ndarray
    prior: np.ndarray
    dof: float = None

    @classmethod
    def from_fit(cls, result, records=None, noise_std=None, z_weight=10.0,
                 geometry=Geometry()):
        """The posterior of an identification result.

        The result is an
        :class:`~rps_calib.calibration.identification.types.IdentificationResult`.

        Parameters
        ----------
        result : IdentificationResult
            The fit (its ``covariance`` is at ``result.sigma``; its
            ``predictive_covariance`` adds the prior of the dropped directions).
        records : MeasurementSet, optional
            The records fitted. With them the prior spread is propagated
            through the fit (K above) and, without ``noise_std``, the noise
            uncertainty uses ν = 2 · (used pose records) - rank degrees of
            freedom; without them the prior spread is taken as is.
        noise_std : float, optional
            Qualified table-alignment noise per axis, mm: replaces the fit's
            estimate (the identified covariance is rescaled to it) and is
            taken as known.
        """
        identified = np.asarray(result.covariance, dtype=float)
        prior = np.asarray(result.predictive_covariance, dtype=float) - identified
        dof = None
        if noise_std is not None:
            if not (math.isfinite(noise_std) and noise_std > 0):
                raise ValueError(f'noise_std: {noise_std} mm, must be finite and > 0')
            if not (math.isfinite(result.sigma) and result.sigma > 0):
                raise ValueError(f'noise_std: the fit has no noise estimate to rescale '
                                 f'(sigma {result.sigma} mm)')
            identified = identified * (noise_std / result.sigma) ** 2
        if records is not None:
            rejected = {r['index'] for r in result.rejected}
            used = records.select([i for i in range(len(records)) if i not in rejected])
            if noise_std is None:
                dof = float(max(1, 2 * used.n_poses - result.rank))
            prior = _absorbed_prior(result, used, prior, z_weight, geometry)
        return cls(result.parameters, identified, prior, dof)

    def draw(self, samples, rng):
        """``samples`` draws of δp = p - p̂, shape (samples, 21), vector units."""
        z = rng.standard_normal((samples, 21))
        scale = np.ones(samples)
        if self.dof is not None:
            scale = np.sqrt(self.dof / rng.chisquare(self.dof, samples))
        z_prior = rng.standard_normal((samples, 21))
        return ((scale[:, None] * z) @ _factor(self.identified).T
                + z_prior @ _factor(self.prior).T)


def record_jacobian(model, records, z_weight=10.0, geometry=Geometry()):
    """Jacobian of the record model at ``model``, shape (2 P + N, 21), mm per vector unit.

    Rows as the identification's residuals: x then y of the P pose records
    (relative to their plane's home row), then ``z_weight`` · F_z of all N rows.
    """
    _, _, d = focus_jacobians(model, records.legs, geometry=geometry)
    d = np.asarray(d)
    pose = np.flatnonzero(records.is_pose)
    home = records.home_index[pose]
    return np.vstack([d[pose, 0] - d[home, 0], d[pose, 1] - d[home, 1], z_weight * d[:, 2]])


def _absorbed_prior(result, records, prior, z_weight, geometry):
    """K P Kᵀ (vector units): the prior spread left in the model after the fit absorbs it."""
    scale = np.outer(TOLERANCES, TOLERANCES)
    covariance = np.asarray(result.covariance) / scale
    values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
    basis = vectors[:, values > 1e-12 * max(values.max(), 1e-300)]
    if basis.shape[1] == 0:
        return prior
    jac = record_jacobian(result.parameters, records, z_weight, geometry) * TOLERANCES
    gain = np.eye(21) - basis @ np.linalg.pinv(jac @ basis) @ jac
    return (gain @ (prior / scale) @ gain.T) * scale


@dataclass(frozen=True)
class PlanePrediction:
    """Predicted distribution of one plane's grid maximum focus error (mm).

    Attributes
    ----------
    plane_z : float
        Target height, mm.
    p50, p95 : float
        Median and 95th percentile of the grid maximum |e|, mm.
    bound : float
        Its quantile at ``confidence``, mm (the accuracy proven at that confidence).
    confidence : float
        Probability level of ``bound``.
    targets, failed : int
        Grid targets, and those the model's IK could not reach (not scored).
    """

    plane_z: float
    p50: float
    p95: float
    bound: float
    confidence: float
    targets: int
    failed: int

    def to_dict(self):
        """JSON-able dict (mm)."""
        return {'plane_z': self.plane_z, 'p50': self.p50, 'p95': self.p95,
                'bound': self.bound, 'confidence': self.confidence,
                'targets': self.targets, 'failed': self.failed}


@dataclass(frozen=True)
class AccuracyPrediction:
    """Per-plane predictions and how they were made."""

    planes: tuple
    samples: int

    @property
    def confidence(self):
        """Probability level of every plane's ``bound``."""
        return self.planes[0].confidence if self.planes else DEFAULT_CONFIDENCE

    @property
    def worst(self):
        """The figure a parameter set carries: the largest ``bound`` over the planes, mm.

        The accuracy proven at :attr:`confidence` on every plane (NaN without a plane).
        """
        return max((p.bound for p in self.planes), default=math.nan)

    def meets(self, target):
        """True when every plane's bound is at most ``target`` mm (and some target scored)."""
        return all(p.bound <= target and p.failed < p.targets for p in self.planes)

    def to_dict(self):
        """JSON-able dict (mm), with what the numbers mean."""
        return {'method': 'Monte Carlo over the fit posterior through the linearised score',
                'meaning': MEANING, 'confidence': self.confidence, 'samples': self.samples,
                'worst_bound': self.worst, 'planes': [p.to_dict() for p in self.planes]}


def sensitivity(model, planes=None, geometry=Geometry(), angles=None):
    """Linearised score per plane: list of (G, T, failed).

    G has shape (U, 3, 21) (mm per vector unit): the reached targets, with
    the grid's repeated targets (every azimuth of tilt 0 is one pose) once;
    T is the number of grid targets and ``failed`` those the model's IK could
    not reach. ``angles`` = (tilt, azimuth) (rad) replaces the scoring grid.
    """
    out = []
    for tilt, azimuth, jac, ok in error_sensitivity(model, planes, geometry=geometry,
                                                    angles=angles):
        axis = np.round(np.column_stack([np.sin(tilt) * np.cos(azimuth),
                                         np.sin(tilt) * np.sin(azimuth)]), 12)
        _, first = np.unique(axis, axis=0, return_index=True)
        keep = np.zeros(tilt.size, dtype=bool)
        keep[first] = True
        out.append((jac[keep & ok], int(ok.size), int((~ok).sum())))
    return out


def linear_max_errors(gains, deviations):
    """Grid maximum of |G δp| per plane and draw.

    Parameters
    ----------
    gains : list of ndarray (T, 3, 21)
        Linearised score of each plane (reached targets only).
    deviations : ndarray, shape (S, 21)
        Draws of δp, vector units.

    Returns
    -------
    ndarray, shape (planes, S)
        mm (0 for a plane with no reached target).
    """
    out = np.zeros((len(gains), deviations.shape[0]))
    for k, jac in enumerate(gains):
        if jac.shape[0] == 0:
            continue
        rows = np.concatenate([jac[:, 0], jac[:, 1], jac[:, 2]])
        n = jac.shape[0]
        for start in range(0, deviations.shape[0], _CHUNK):
            block = rows @ deviations[start:start + _CHUNK].T
            block *= block
            squared = block[:n] + block[n:2 * n] + block[2 * n:]
            out[k, start:start + _CHUNK] = np.sqrt(squared.max(axis=0))
    return out


def exact_max_errors(model, deviations, planes=None, geometry=Geometry()):
    """Grid maximum of the full score of the machines p̂ + δp under the model p̂ (ParameterSet).

    Full inverse/forward kinematics per draw (slow: ~30 ms a draw); for
    checking :func:`linear_max_errors`. Returns ndarray (planes, S), mm.
    """
    base = model.vector
    out = []
    for delta in deviations:
        truth = ParameterSet.from_vector(base + delta)
        out.append([np.nanmax(s.errors) for s in score_model(truth, model, planes,
                                                             geometry=geometry)])
    return np.array(out).T


def predict_max_error(posterior, planes=None, confidence=DEFAULT_CONFIDENCE,
                      samples=DEFAULT_SAMPLES, rng=None, geometry=Geometry(), gains=None):
    """Predicted p50, p95 and ``confidence`` quantile of each plane's grid maximum error.

    Parameters
    ----------
    posterior : Posterior
        Where the truth may be (:meth:`Posterior.from_fit`).
    planes : sequence of float, optional
        Target heights, mm (default: measuring and highest plane).
    confidence : float
        Level of the reported ``bound``, in (0, 1).
    samples : int
        Monte Carlo draws (>= 20).
    rng : numpy.random.Generator, optional
        Source of the draws (default seeded with 0: the same fit gives the
        same numbers).
    gains : list, optional
        :func:`sensitivity` of ``posterior.model`` on ``planes`` if already
        computed.

    Returns
    -------
    AccuracyPrediction
    """
    if not 0.0 < confidence < 1.0:
        raise ValueError(f'confidence: {confidence}, must be in (0, 1)')
    if int(samples) != samples or samples < 20:
        raise ValueError(f'samples: {samples}, must be an integer >= 20')
    planes = default_planes(geometry) if planes is None else tuple(float(z) for z in planes)
    rng = np.random.default_rng(0) if rng is None else rng
    gains = sensitivity(posterior.model, planes, geometry) if gains is None else gains
    maxima = linear_max_errors([g[0] for g in gains], posterior.draw(int(samples), rng))
    out = []
    for plane, (_, targets, failed), values in zip(planes, gains, maxima):
        p50, p95, bound = np.quantile(values, [0.5, 0.95, confidence])
        out.append(PlanePrediction(plane, float(p50), float(p95), float(bound),
                                   float(confidence), targets, failed))
    return AccuracyPrediction(tuple(out), int(samples))


def predict_fit(result, records=None, noise_std=None, z_weight=10.0, planes=None,
                confidence=DEFAULT_CONFIDENCE, samples=DEFAULT_SAMPLES, rng=None,
                geometry=Geometry()):
    """The predicted accuracy of an identification result, or None if it has none.

    :meth:`Posterior.from_fit` then :func:`predict_max_error`: the one way the suite
    predicts a fit's accuracy.

    Parameters
    ----------
    result : IdentificationResult
        The fit.
    records : MeasurementSet, optional
        The records fitted (for the noise degrees of freedom and the absorbed prior).
    noise_std : float, optional
        Qualified (known) table-alignment noise per axis, mm; default the fit's estimate.
    z_weight : float
        Weight of the z residuals in the fit (for the absorbed prior).
    planes, confidence, samples, rng
        As :func:`predict_max_error`.

    Returns
    -------
    AccuracyPrediction or None
        None when nothing was identified or the fit has no noise estimate.
    """
    if result.rank == 0 or not math.isfinite(result.sigma):
        return None
    posterior = Posterior.from_fit(result, records, noise_std=noise_std, z_weight=z_weight,
                                   geometry=geometry)
    return predict_max_error(posterior, planes, confidence, samples, rng, geometry)
