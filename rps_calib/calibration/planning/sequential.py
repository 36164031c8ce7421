"""Measure until the accuracy is proven: sequential pose selection with a stopping rule.

The loop (:func:`calibrate_to_target`):

1. Measure a small I-optimal start design on every configured plane
   (:func:`rps_calib.calibration.planning.design.optimal_design`; default 12 poses, enough
   for every direction the records can identify).
2. Fit (:func:`rps_calib.calibration.identification.estimate.identify`) and predict the
   distribution of the grid maximum focus error of every plane
   (:func:`rps_calib.calibration.accuracy.prediction.predict_fit`).
3. Stop when the predicted bound (the quantile at ``confidence``, p95 by
   default) is at most the target on every plane and the model explains the
   records: *proven*. A prediction is only as good as the model it is made
   with, so a fit whose residuals the adequacy check
   (:func:`rps_calib.calibration.quality.adequacy.check_adequacy`, against the
   qualification's noise, or without one the pattern test alone) flags is *not
   proven*: the loop stops with that verdict (more poses of the same model do
   not make it explain them) and says whether the extended model with leg scale
   factors (:func:`~rps_calib.calibration.quality.adequacy.select_leg_scale`)
   explains them; the 21-parameter set a controller applies cannot hold those
   factors. Stop at the pose budget: *not proven*, with the predicted bound.
4. Else choose the next batch (:func:`next_batch`) and measure it; go to 2.

Pose selection (:func:`next_batch`) works at the current estimate p̂ in the
tolerance-scaled parameter space: the information of the records so far,
M = Jᵀ J / σ² (J the record Jacobian at p̂), plus the prior precision 3 I of
parameters uniform in their tolerance bands. Greedy I-optimal augmentation
from the candidate pool inside the limits (all planes, poses not yet
measured) proposes one batch per weighting of the scoring targets: all of
them alike, the targets whose predicted variance is within a factor 2 of
the largest, and those of the plane farthest from the target only. Each
proposal's posterior covariance is pushed through the linearised score on a
coarse copy of the grid (azimuth step 4.4°) with common random draws; the
batch with the lowest predicted bound (relative to the target, worst plane)
is measured.

Measuring is left to a :class:`Collector`: :class:`SimulatedCollector` runs
the paper's procedure on a known machine; the calibration node drives the
controller's campaign action.
"""
from dataclasses import dataclass, field, replace
import math
import time

import numpy as np

from rps_calib.calibration.planning.design import candidate_pool, candidate_rows, optimal_design
from rps_calib.calibration.identification.estimate import IdentificationOptions, identify
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.campaign.measurements import PoseDesign
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.accuracy.prediction import (DEFAULT_CONFIDENCE, DEFAULT_SAMPLES,
                                                       linear_max_errors, predict_fit,
                                                       record_jacobian, sensitivity)
from rps_calib.calibration.accuracy.evaluation import GRID_TILTS_DEG
from rps_calib.calibration.campaign.simulation import (campaign_from_rows, measure,
                                                       simulated_machine)
from rps_calib.calibration.quality.adequacy import (check_adequacy, DEFAULT_ALPHA, FitNoise,
                                                    select_leg_scale)
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.parameters import TOLERANCES

#: Azimuth step of the coarse grid used to compare candidate batches, deg.
SELECTION_AZIMUTH_STEP_DEG = 4.4
#: Draws per candidate batch in the selection.
SELECTION_SAMPLES = 300
#: Prior precision of a parameter uniform in its tolerance band (scaled units: 1 / (1/3)).
PRIOR_PRECISION = 3.0
#: Largest batch a goal may ask for.
MAX_BATCH = 50
#: Largest pose budget: an unreachable target stops there (each step refits every record).
MAX_BUDGET = 10000


@dataclass(frozen=True)
class SequentialOptions:
    """What to prove and how to measure.

    Attributes
    ----------
    target : float
        Required grid maximum focus error, mm (> 0), on every plane.
    confidence : float
        Probability with which the target must be proven, in (0.5, 1).
    planes : tuple of float
        Measuring planes and scoring planes, mm (default 1015, 1215).
    budget : int
        Most pose records to measure in total (start design included).
    batch : int
        Poses per batch after the start design (1 .. :data:`MAX_BATCH`).
    start : int
        Poses of the start design (>= 6).
    noise_std : float or None
        Qualified table-alignment noise per axis, mm (default: the fit's estimate).
    samples : int
        Monte Carlo draws of each reported prediction.
    identification : IdentificationOptions or None
        Fit options (default: the defaults without the built-in prediction).
    qualification : Qualification or None
        The qualified noise the adequacy check tests the residuals against (None: the
        fit's own estimate, pattern test only).
    adequacy_alpha : float
        Level of the adequacy check's tests.
    """

    target: float
    confidence: float = DEFAULT_CONFIDENCE
    planes: tuple = (1015.0, 1215.0)
    budget: int = 100
    batch: int = 5
    start: int = 12
    noise_std: float = None
    samples: int = DEFAULT_SAMPLES
    identification: IdentificationOptions = None
    qualification: object = None
    adequacy_alpha: float = DEFAULT_ALPHA

    def __post_init__(self):
        if not (isinstance(self.target, (int, float)) and math.isfinite(self.target)
                and self.target > 0):
            raise ValueError(f'target: {self.target} mm, must be finite and > 0')
        if not 0.5 < self.confidence < 1.0:
            raise ValueError(f'confidence: {self.confidence}, must be in (0.5, 1)')
        planes = tuple(float(z) for z in self.planes)
        if not planes or any(not math.isfinite(z) or z <= 0 for z in planes) \
                or len(set(planes)) != len(planes):
            raise ValueError(f'planes: {planes}, must be distinct finite heights > 0 mm')
        object.__setattr__(self, 'planes', planes)
        for name, low, high in (('start', 6, 10000), ('batch', 1, MAX_BATCH),
                                ('samples', 20, 100000)):
            value = getattr(self, name)
            if isinstance(value, bool) or int(value) != value or not low <= value <= high:
                raise ValueError(f'{name}: {value}, must be an integer in [{low}, {high}]')
        if isinstance(self.budget, bool) or int(self.budget) != self.budget \
                or not self.start <= self.budget <= MAX_BUDGET:
            raise ValueError(f'budget: {self.budget} poses, must be an integer in [start '
                             f'({self.start}), {MAX_BUDGET}]')
        if self.noise_std is not None and not (math.isfinite(self.noise_std)
                                               and self.noise_std > 0):
            raise ValueError(f'noise_std: {self.noise_std} mm, must be finite and > 0')
        if self.identification is None:
            object.__setattr__(self, 'identification',
                               IdentificationOptions(predict_accuracy=False))
        if not 0.0 < self.adequacy_alpha < 0.5:
            raise ValueError(f'adequacy_alpha: {self.adequacy_alpha}, must be in (0, 0.5)')


class Collector:
    """Where the poses are measured (interface).

    :meth:`measure` runs the poses of a design (home rows added by the
    collector where a plane has none yet) and returns *every* record of the
    campaign so far; :attr:`skipped` lists poses that could not be measured.
    """

    skipped = ()

    def measure(self, design):
        """Measure ``design`` (PoseDesign); return all records so far (MeasurementSet)."""
        raise NotImplementedError


class SimulatedCollector(Collector):
    """The measurement procedure on a machine with known parameters (offline), with its
    ``imperfections`` (:class:`~rps_calib.calibration.campaign.imperfections.Imperfections`):
    one :class:`~rps_calib.calibration.campaign.machine_sim.SimulatedMachine` for the whole
    loop, each plane homed once (its first batch), later batches only add poses (as the
    controller resumes the auto calibration's campaign).
    """

    def __init__(self, truth, noise=NoiseModel(), rng=None, geometry=Geometry(),
                 limits=MachineLimits(), imperfections=Imperfections()):
        self.truth = truth
        self.imperfections = imperfections
        self.noise = noise
        self.rng = np.random.default_rng() if rng is None else rng
        self.geometry = geometry
        self.limits = limits
        self.records = None
        self.skipped = []
        self.machine = simulated_machine(truth, (), noise, self.rng, geometry, limits,
                                         imperfections)
        self.homes = {}
        self.rows = []

    def measure(self, design):
        for plane in design.planes:
            self.machine.planes.setdefault(float(plane), float(plane))
        rows, outcome = measure(self.machine, design, self.geometry, self.limits,
                                homes=self.homes)
        self.homes.update({h.plane: h for h in outcome.homes})
        self.rows += rows
        self.records = campaign_from_rows(self.rows).measurements
        self.skipped.extend(sorted(zip(outcome.failed, outcome.reasons)))
        return self.records


@dataclass(frozen=True)
class BatchReport:
    """State after one fit of the loop.

    Attributes
    ----------
    batch : int
        0 for the start design, then 1, 2, ...
    poses, records : int
        Pose records and all records (with home rows) fitted.
    prediction : AccuracyPrediction
        Predicted p50 / p95 / bound of each plane's grid maximum, mm.
    rms_xy : float
        RMS x/y residual of the fit, mm.
    sigma : float
        Noise estimate of the fit, mm.
    proven : bool
        Every plane's bound at most the target.
    fit_s, select_s : float
        Wall time of the fit (with prediction) and of choosing the next batch, s.
    """

    batch: int
    poses: int
    records: int
    prediction: object
    rms_xy: float
    sigma: float
    proven: bool
    fit_s: float
    select_s: float = 0.0

    def to_dict(self):
        """JSON-able dict (mm, s)."""
        return {'batch': self.batch, 'poses': self.poses, 'records': self.records,
                'rms_xy_mm': self.rms_xy, 'sigma_mm': self.sigma, 'proven': self.proven,
                'planes': [p.to_dict() for p in self.prediction.planes],
                'fit_s': self.fit_s, 'select_s': self.select_s}


@dataclass(frozen=True)
class SequentialResult:
    """Outcome of :func:`calibrate_to_target`.

    Attributes
    ----------
    status : str
        ``'proven'``, ``'inadequate'`` (the bound met the target but the model does
        not explain the records: not proven), ``'budget'`` (not proven within the
        pose budget), ``'cancelled'``, ``'stalled'`` (a batch added no record) or
        ``'failed'`` (a fit did not converge).
    fit : IdentificationResult or None
        The last fit.
    records : MeasurementSet or None
        Every record measured.
    batches : tuple of BatchReport
    message : str
    adequacy : dict or None
        The adequacy check of the last fit where the bound met the target
        (:func:`adequacy_verdict`), else None.
    """

    status: str
    fit: object
    records: object
    batches: tuple
    message: str
    options: SequentialOptions = field(repr=False, default=None)
    adequacy: dict = None

    @property
    def proven(self):
        """True when the target was proven."""
        return self.status == 'proven'

    @property
    def prediction(self):
        """The last prediction (AccuracyPrediction) or None."""
        return self.batches[-1].prediction if self.batches else None

    def to_dict(self):
        """JSON-able summary (mm, deg, s)."""
        out = {'status': self.status, 'proven': self.proven, 'message': self.message,
               'poses': None if self.records is None else int(self.records.n_poses),
               'records': None if self.records is None else len(self.records),
               'batches': [b.to_dict() for b in self.batches]}
        if self.options is not None:
            out['target_mm'] = self.options.target
            out['confidence'] = self.options.confidence
            out['budget'] = self.options.budget
        if self.fit is not None:
            out['fit'] = self.fit.to_dict()
        if self.prediction is not None:
            out['predicted'] = self.prediction.to_dict()
        if self.adequacy is not None:
            out['adequacy'] = self.adequacy
        return out


def adequacy_verdict(fit, records, options, geometry=Geometry()):
    """Does the model explain the records? The adequacy check of ``fit`` and, when it is
    flagged, the extended model the check selects.

    Returns
    -------
    dict
        ``flagged`` (bool), ``message`` (what was flagged), ``adequacy``
        (:meth:`Adequacy.to_dict`) and, when flagged, ``extension``: ``helps`` (leg scale
        factors explain the records), ``legs``, ``leg_scale_ppm`` and ``message``.
    """
    rejected = {r['index'] for r in fit.rejected}
    used = records.select(np.array([i for i in range(len(records)) if i not in rejected]))
    noise = options.qualification or FitNoise.of_fit(fit.sigma,
                                                     options.identification.z_weight)
    alpha = options.adequacy_alpha
    base = check_adequacy(used, fit.parameters, fit.rank, noise, alpha=alpha,
                          geometry=geometry)
    out = {'flagged': base.flagged, 'message': base.message, 'adequacy': base.to_dict()}
    if base.flagged:
        extended, after = select_leg_scale(used, fit.parameters, fit.rank, noise, alpha,
                                           geometry)
        if extended is None:
            out['extension'] = {'helps': False, 'legs': [], 'leg_scale_ppm': [],
                                'message': 'leg scale factors do not explain them'}
        else:
            ppm = ', '.join(f'leg {leg}: {extended.leg_scale_ppm[leg - 1]:.3g}'
                            for leg in extended.legs)
            out['extension'] = {
                'helps': True, 'legs': list(extended.legs),
                'leg_scale_ppm': extended.leg_scale_ppm.tolist(),
                'explains': not after.flagged,
                'message': f'leg scale factors ({ppm} ppm) help: {after.message}; the '
                           '21-parameter set cannot hold them'}
    return out


def _greedy(blocks, information, weight, count):
    """Greedy I-optimal choice of ``count`` distinct candidates.

    Each step adds the block A that most lowers trace(W Λ⁻¹), Λ the
    information so far (rank-3 update: the reduction is
    trace((I + A Λ⁻¹ Aᵀ)⁻¹ A Λ⁻¹ W Λ⁻¹ Aᵀ)).
    """
    chosen = []
    info = information.copy()
    for _ in range(count):
        inv = np.linalg.inv(info)
        am = blocks @ inv                                   # (C, 3, 21)
        inner = np.einsum('cik,cjk->cij', am, blocks) + np.eye(3)
        amw = am @ weight
        lhs = np.einsum('cik,cjk->cij', amw, am)
        gain = np.einsum('cij,cji->c', np.linalg.inv(inner), lhs)
        gain[chosen] = -np.inf
        best = int(np.argmax(gain))
        chosen.append(best)
        info = info + blocks[best].T @ blocks[best]
    return chosen, info


def _bounds(gains, information, draws, confidence):
    """Predicted quantile of each plane's grid maximum for the scaled information (mm)."""
    covariance = np.linalg.inv(information)
    values, vectors = np.linalg.eigh(0.5 * (covariance + covariance.T))
    root = (vectors * np.sqrt(np.clip(values, 0.0, None))) * TOLERANCES[:, None]
    maxima = linear_max_errors(gains, draws @ root.T)
    return np.quantile(maxima, confidence, axis=1)


def next_batch(fit, records, options, count=None, measured=(), geometry=Geometry(),
               limits=MachineLimits(), rng=None):
    """The next poses to measure: the batch with the lowest predicted bound.

    Parameters
    ----------
    fit : IdentificationResult
        Current fit of ``records``.
    records : MeasurementSet
        Every record so far.
    options : SequentialOptions
    count : int, optional
        Batch size (default ``options.batch``).
    measured : sequence of PoseDesign
        Designs measured so far: their poses are not proposed again.
    rng : numpy.random.Generator, optional
        Source of the common draws (default seeded: repeatable).

    Returns
    -------
    design : PoseDesign
        The batch (distinct poses not measured before), comments naming the
        weighting that won and its predicted bounds (mm).
    predicted : list of float
        The selection's predicted bound per plane after the batch, mm.
    """
    count = options.batch if count is None else int(count)
    rng = np.random.default_rng(0) if rng is None else rng
    model = fit.parameters
    z_weight = options.identification.z_weight
    sigma = options.noise_std if options.noise_std is not None else fit.sigma
    pool = candidate_pool(options.planes, params=model, geometry=geometry, limits=limits)
    done = {_key(z, t, a) for d in measured for z, t, a in zip(d.plane_z, d.tilt, d.azimuth)}
    fresh = np.array([_key(z, t, a) not in done
                      for z, t, a in zip(pool.plane_z, pool.tilt, pool.azimuth)], dtype=bool)
    fresh_index = np.flatnonzero(fresh)
    if fresh_index.size < count:
        raise ValueError(f'batch: {count} poses requested, only {fresh_index.size} '
                         'unmeasured candidates are reachable')
    unmeasured = PoseDesign(pool.plane_z[fresh_index], pool.tilt[fresh_index],
                            pool.azimuth[fresh_index])
    blocks = candidate_rows(model, unmeasured, z_weight, geometry, limits)[0] / sigma
    jac = record_jacobian(model, records, z_weight, geometry) * TOLERANCES / sigma
    information = jac.T @ jac + PRIOR_PRECISION * np.eye(TOLERANCES.size)
    tilt, azimuth = _coarse_grid()
    gains_mm = [g[0] for g in sensitivity(model, options.planes, geometry,
                                          angles=(tilt, azimuth))]
    gains = [g * TOLERANCES for g in gains_mm]
    draws = rng.standard_normal((SELECTION_SAMPLES, TOLERANCES.size))
    now = _bounds(gains_mm, information, draws, options.confidence)
    covariance = np.linalg.inv(information)
    variance = [np.einsum('tik,kl,til->t', g, covariance, g) for g in gains]
    worst_plane = int(np.argmax(now / options.target))
    weights = {
        'all targets': sum(np.einsum('tik,til->kl', g, g) / g.shape[0] for g in gains),
        'worst targets': sum(np.einsum('tik,til->kl', g[v >= 0.5 * v.max()],
                                       g[v >= 0.5 * v.max()]) for g, v in zip(gains, variance)),
        f'worst targets of plane {options.planes[worst_plane]:g}': np.einsum(
            'tik,til->kl', gains[worst_plane][variance[worst_plane]
                                              >= 0.5 * variance[worst_plane].max()],
            gains[worst_plane][variance[worst_plane] >= 0.5 * variance[worst_plane].max()]),
    }
    best = None
    for label, weight in weights.items():
        weight = weight / max(np.trace(weight), 1e-300)
        chosen, info = _greedy(blocks, information, weight, count)
        bounds = _bounds(gains_mm, info, draws, options.confidence)
        score = float(np.max(bounds / options.target))
        if best is None or score < best[0]:
            best = (score, label, chosen, bounds)
    _, label, chosen, bounds = best
    index = fresh_index[sorted(chosen)]
    text = ', '.join(f'{b:.4g}' for b in bounds)
    design = PoseDesign(pool.plane_z[index], pool.tilt[index], pool.azimuth[index],
                        comments=[f'sequential batch: {count} poses, weighting: {label}, '
                                  f'selection bound per plane {text} mm'])
    return design, [float(b) for b in bounds]


def _key(plane_z, tilt, azimuth):
    """Lookup key of a pose (mm, rad), rounded."""
    return (round(float(plane_z), 6), round(float(tilt), 9), round(float(azimuth), 9))


def _coarse_grid():
    """Tilts of the scoring grid with a coarser azimuth step (rad)."""
    azimuth = np.radians(np.arange(0.0, 360.0 - 1e-9, SELECTION_AZIMUTH_STEP_DEG))
    tilt = np.radians(np.asarray(GRID_TILTS_DEG))
    return np.repeat(tilt, azimuth.size), np.tile(azimuth, tilt.size)


def calibrate_to_target(collector, options, progress=None, should_stop=None,
                        start_design=None, geometry=Geometry(), limits=MachineLimits()):
    """Measure, fit and choose poses until the target is proven or the budget is spent.

    Parameters
    ----------
    collector : Collector
        Measures designs; returns every record so far.
    options : SequentialOptions
    progress : callable, optional
        ``progress(report)`` with a :class:`BatchReport` after every fit.
    should_stop : callable, optional
        ``should_stop()`` -> True to cancel; asked before every measurement
        and fit. A cancelled loop keeps every record (in the collector and
        the result) and returns the last fit.
    start_design : PoseDesign, optional
        The start design (default: I-optimal, ``options.start`` poses on
        ``options.planes``).

    Returns
    -------
    SequentialResult
    """
    stop = should_stop or (lambda: False)
    say = progress or (lambda report: None)
    if start_design is None:
        start_design = optimal_design(options.start, options.planes, 'ioptimal',
                                      z_weight=options.identification.z_weight,
                                      geometry=geometry, limits=limits)
    if len(start_design) > options.budget:
        raise ValueError(f'budget: {options.budget} poses, the start design has '
                         f'{len(start_design)}')
    batches, fit, records = [], None, None

    verdict = None

    def finish(status, message):
        return SequentialResult(status, fit, records, tuple(batches), message, options,
                                verdict)

    if stop():
        return finish('cancelled', 'cancelled before the first measurement')
    records = collector.measure(start_design)
    measured = [start_design]
    design_rng = np.random.default_rng(0)
    while True:
        if stop():
            return finish('cancelled', f'cancelled after {records.n_poses} poses; every '
                          'record is kept')
        started = time.perf_counter()
        fit = identify(records, options.identification, geometry=geometry, limits=limits)
        if not fit.success:
            return finish('failed', f'the fit of {records.n_poses} poses did not converge: '
                          f'{fit.message}')
        prediction = predict_fit(fit, records, options.noise_std,
                                 options.identification.z_weight, options.planes,
                                 options.confidence, options.samples, geometry=geometry)
        if prediction is None:
            return finish('failed', f'the fit of {records.n_poses} poses identified nothing '
                          f'or has no noise estimate (sigma {fit.sigma} mm)')
        proven = prediction.meets(options.target)
        if proven:
            verdict = adequacy_verdict(fit, records, options, geometry)
            proven = not verdict['flagged']
        report = BatchReport(len(batches), int(records.n_poses), len(records), prediction,
                             fit.rms_xy, fit.sigma, proven, time.perf_counter() - started)
        bounds = ', '.join(f'{p.plane_z:g} mm: {p.bound:.4f}' for p in prediction.planes)
        if verdict is not None and verdict['flagged']:
            batches.append(report)
            say(report)
            return finish('inadequate', f'target {options.target:g} mm not proven: the '
                          f'model does not explain the measurements ({verdict["message"]}; '
                          f'{verdict["extension"]["message"]}); predicted bound {bounds} mm '
                          f'with {records.n_poses} poses')
        if proven:
            batches.append(report)
            say(report)
            return finish('proven', f'target {options.target:g} mm proven at confidence '
                          f'{options.confidence:g} with {records.n_poses} poses '
                          f'(predicted bound {bounds} mm)')
        remaining = options.budget - int(records.n_poses)
        if remaining <= 0:
            batches.append(report)
            say(report)
            return finish('budget', f'target {options.target:g} mm NOT proven within the '
                          f'budget of {options.budget} poses (predicted bound at '
                          f'confidence {options.confidence:g}: {bounds} mm)')
        started = time.perf_counter()
        design, _ = next_batch(fit, records, options, min(options.batch, remaining),
                               measured, geometry, limits, design_rng)
        report = replace(report, select_s=time.perf_counter() - started)
        batches.append(report)
        say(report)
        if stop():
            return finish('cancelled', f'cancelled after {records.n_poses} poses; every '
                          'record is kept')
        before = len(records)
        records = collector.measure(design)
        measured.append(design)
        if len(records) == before:
            return finish('stalled', f'batch {len(batches)} added no record (every pose '
                          'skipped); predicted bound ' + bounds + ' mm')
