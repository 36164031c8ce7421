"""Studies of the predicted accuracy and of calibrating to a target.

``coverage``
    Does the predicted distribution of the grid maximum
    (:mod:`rps_calib.calibration.accuracy.prediction`) hold? Random machines (uniform in
    the docs/model.md tolerances) and the paper's Table-1 machine, measured
    with fixed I-optimal designs of a few sizes at the paper's noise; for
    each campaign the true grid maximum (known truth) against the predicted
    p50 and p95 of the fit. Coverage = share of campaigns whose true maximum
    is at most the predicted p95 (goal >= 95 %); the predicted p50 should be
    within 20 % of the true median.
``targets``
    Sequential campaigns (:mod:`rps_calib.calibration.planning.sequential`) to a target
    against fixed 50-pose designed campaigns, on the same machines and noise
    streams: share of campaigns whose *true* maximum meets the target, poses
    used.

Every number is a grid maximum of the focus error in mm (docs/model.md's score).
"""
from dataclasses import asdict, dataclass
import time

import numpy as np

from rps_calib.calibration.planning.design import optimal_design
from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.calibration.identification.estimate import (CalibrationDataError,
                                                           IdentificationOptions, identify)
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.accuracy.prediction import predict_fit
from rps_calib.calibration.planning.sequential import (SequentialOptions, SimulatedCollector,
                                                       calibrate_to_target)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.calibration.studies.paper_study import PRACTICAL_MACHINE
from rps_calib.model.parameters import ParameterSet

PLANES = (1015.0, 1215.0)
PLANE_NAMES = ('measuring', 'highest')


@dataclass(frozen=True)
class CoverageConfig:
    """Sizes of the coverage study.

    Attributes
    ----------
    machines : int
        Random machines (one campaign each per design size).
    practical_repeats : int
        Campaigns (new noise) on the paper's Table-1 machine per design size.
    sizes : tuple of int
        Pose counts of the I-optimal two-plane designs.
    noise : float
        Gaussian table-alignment noise per axis, mm.
    samples : int
        Monte Carlo draws per prediction.
    seed : int
    """

    machines: int = 100
    practical_repeats: int = 10
    sizes: tuple = (12, 20, 50)
    noise: float = 0.2
    samples: int = 500
    seed: int = 2024

    @classmethod
    def quick(cls, seed=2024):
        """A short version for tests."""
        return cls(machines=3, practical_repeats=1, sizes=(20,), samples=200, seed=seed)


def _coverage_campaign(truth, design, noise, rng, samples):
    """True grid max and predicted p50/p95 per plane of one campaign (dict, mm)."""
    campaign = simulate_campaign(truth, design, NoiseModel('gauss', noise), rng)
    try:
        fit = identify(campaign.measurements, IdentificationOptions(predict_accuracy=False))
    except CalibrationDataError as exc:
        return {'refused': str(exc)}
    prediction = predict_fit(fit, campaign.measurements, planes=PLANES, samples=samples,
                             rng=rng)
    true = [s.stats()['max'] for s in score_model(truth, fit.parameters, PLANES)]
    return {'true': true, 'p50': [p.p50 for p in prediction.planes],
            'p95': [p.p95 for p in prediction.planes], 'sigma': fit.sigma}


def _coverage_summary(campaigns):
    """Coverage figures of a list of campaign dicts (see :func:`_coverage_campaign`)."""
    good = [c for c in campaigns if 'refused' not in c]
    out = {'campaigns': len(campaigns), 'refused': len(campaigns) - len(good)}
    if not good:
        return out
    true = np.array([c['true'] for c in good])
    p50 = np.array([c['p50'] for c in good])
    p95 = np.array([c['p95'] for c in good])
    for k, name in enumerate(PLANE_NAMES):
        out[name] = {
            'coverage_p95': float(np.mean(true[:, k] <= p95[:, k])),
            'share_below_p50': float(np.mean(true[:, k] <= p50[:, k])),
            'true_median': float(np.median(true[:, k])),
            'predicted_p50_median': float(np.median(p50[:, k])),
            'median_ratio': float(np.median(true[:, k]) / np.median(p50[:, k])),
            'true_max': float(true[:, k].max()), 'predicted_p95_mean': float(p95[:, k].mean())}
    out['coverage_p95_both'] = float(np.mean(np.all(true <= p95, axis=1)))
    out['coverage_met'] = all(out[n]['coverage_p95'] >= 0.95 for n in PLANE_NAMES)
    out['median_met'] = all(abs(out[n]['median_ratio'] - 1.0) <= 0.2 for n in PLANE_NAMES)
    return out


def run_coverage(config=CoverageConfig(), progress=None):
    """Run the coverage study. Returns a JSON-able dict (mm).

    Per design size: ``random`` (one campaign per random machine),
    ``practical`` (the Table-1 machine, new noise each repeat) and ``all``.
    """
    say = progress or (lambda text: None)
    started = time.perf_counter()
    seeds = np.random.SeedSequence(config.seed)
    out = {'config': asdict(config), 'sizes': {}}
    practical = ParameterSet.from_dict(PRACTICAL_MACHINE)
    for size, child in zip(config.sizes, seeds.spawn(len(config.sizes))):
        design = optimal_design(size, PLANES, 'ioptimal')
        random_child, practical_child = child.spawn(2)
        cells = {'random': [], 'practical': []}
        for k, grandchild in enumerate(random_child.spawn(config.machines)):
            rng = np.random.default_rng(grandchild)
            truth = ParameterSet.random(rng)
            cells['random'].append(_coverage_campaign(truth, design, config.noise, rng,
                                                      config.samples))
            if (k + 1) % 20 == 0:
                say(f'    {size} poses: {k + 1} of {config.machines} machines')
        for grandchild in practical_child.spawn(config.practical_repeats):
            rng = np.random.default_rng(grandchild)
            cells['practical'].append(_coverage_campaign(practical, design, config.noise, rng,
                                                         config.samples))
        summary = {name: _coverage_summary(c) for name, c in cells.items()}
        summary['all'] = _coverage_summary(cells['random'] + cells['practical'])
        summary['campaigns'] = cells
        out['sizes'][str(size)] = summary
        a = summary['all']
        say(f'  {size} poses: coverage of p95 {a["measuring"]["coverage_p95"]:.0%} / '
            f'{a["highest"]["coverage_p95"]:.0%}, true median / predicted p50 '
            f'{a["measuring"]["median_ratio"]:.2f} / {a["highest"]["median_ratio"]:.2f} '
            '(measuring / highest)')
    out['elapsed_s'] = time.perf_counter() - started
    return out


@dataclass(frozen=True)
class TargetConfig:
    """Sizes of the target study (sequential against fixed 50-pose campaigns).

    Attributes
    ----------
    machines : int
        Random machines per target (the same machines and noise streams for
        both arms and every target).
    targets : tuple of float
        Accuracy targets, mm.
    noise : float
        Gaussian table-alignment noise per axis, mm.
    fixed_poses : int
        Poses of the fixed I-optimal two-plane design.
    budget, batch, start : int
        Sequential pose budget, batch size and start design.
    seed : int
    """

    machines: int = 100
    targets: tuple = (0.15, 0.10)
    noise: float = 0.2
    fixed_poses: int = 50
    budget: int = 100
    batch: int = 5
    start: int = 12
    seed: int = 2025

    @classmethod
    def quick(cls, seed=2025):
        """A short version for tests."""
        return cls(machines=2, targets=(0.3,), budget=22, fixed_poses=20, seed=seed)


def _fixed_campaign(truth, design, noise, rng):
    """True grid max (both planes) and predicted p95 of a fixed campaign (dict, mm)."""
    campaign = simulate_campaign(truth, design, NoiseModel('gauss', noise), rng)
    fit = identify(campaign.measurements, IdentificationOptions(predict_accuracy=False))
    prediction = predict_fit(fit, campaign.measurements, planes=PLANES, rng=rng)
    true = [s.stats()['max'] for s in score_model(truth, fit.parameters, PLANES)]
    return {'true': true, 'p95': [p.p95 for p in prediction.planes],
            'poses': int(campaign.measurements.n_poses)}


def run_targets(config=TargetConfig(), progress=None, partial=None):
    """Sequential campaigns to each target against fixed campaigns. JSON-able dict (mm).

    Parameters
    ----------
    config : TargetConfig
    progress : callable, optional
        ``progress(text)``.
    partial : callable, optional
        ``partial(out)`` with the results so far after every machine (long runs).
    """
    say = progress or (lambda text: None)
    started = time.perf_counter()
    fixed_design = optimal_design(config.fixed_poses, PLANES, 'ioptimal')
    start_design = optimal_design(config.start, PLANES, 'ioptimal')
    streams = np.random.SeedSequence(config.seed).spawn(config.machines)
    out = {'config': asdict(config), 'targets': {}}
    fixed = []
    for stream in streams:
        machine_seed, noise_seed = stream.spawn(2)
        truth = ParameterSet.random(np.random.default_rng(machine_seed))
        fixed.append(_fixed_campaign(truth, fixed_design, config.noise,
                                     np.random.default_rng(noise_seed)))
    out['fixed'] = fixed
    for target in config.targets:
        options = SequentialOptions(target=target, budget=config.budget, batch=config.batch,
                                    start=config.start)
        runs = []
        for k, stream in enumerate(streams):
            machine_seed, noise_seed = stream.spawn(2)
            truth = ParameterSet.random(np.random.default_rng(machine_seed))
            collector = SimulatedCollector(truth, NoiseModel('gauss', config.noise),
                                           np.random.default_rng(noise_seed))
            result = calibrate_to_target(collector, options, start_design=start_design)
            true = [s.stats()['max'] for s in score_model(truth, result.fit.parameters,
                                                          PLANES)]
            runs.append({'status': result.status, 'poses': int(result.records.n_poses),
                         'true': true, 'bound': [p.bound for p in result.prediction.planes]})
            out['targets'][f'{target:g}'] = _target_summary(runs, fixed[:k + 1], target)
            out['targets'][f'{target:g}']['runs'] = runs
            if partial:
                partial(out)
            if (k + 1) % 10 == 0:
                say(f'    target {target:g} mm: {k + 1} of {config.machines} machines')
        cell = out['targets'][f'{target:g}']
        say(f'  target {target:g} mm: sequential meets {cell["sequential"]["share_meeting"]:.0%}'
            f' with {cell["sequential"]["poses_mean"]:.1f} poses on average (max '
            f'{cell["sequential"]["poses_max"]}), fixed {config.fixed_poses} poses meets '
            f'{cell["fixed"]["share_meeting"]:.0%}')
    out['elapsed_s'] = time.perf_counter() - started
    return out


def _target_summary(runs, fixed, target):
    """Shares meeting ``target`` (true grid max, both planes) and poses of both arms."""
    meets = [max(r['true']) <= target for r in runs]
    proven = [r['status'] == 'proven' for r in runs]
    poses = [r['poses'] for r in runs]
    fixed_meets = [max(f['true']) <= target for f in fixed]
    fixed_proven = [max(f['p95']) <= target for f in fixed]
    return {
        'machines': len(runs),
        'sequential': {
            'share_meeting': float(np.mean(meets)), 'share_proven': float(np.mean(proven)),
            'share_meeting_when_proven': (float(np.mean([m for m, p in zip(meets, proven)
                                                         if p])) if any(proven) else None),
            'poses_mean': float(np.mean(poses)), 'poses_max': int(max(poses)),
            'poses_min': int(min(poses)),
            'coverage_at_stop': float(np.mean([np.all(np.array(r['true']) <= r['bound'])
                                               for r in runs])),
            'true_max_worst': float(max(max(r['true']) for r in runs))},
        'fixed': {
            'poses': fixed[0]['poses'] if fixed else None,
            'share_meeting': float(np.mean(fixed_meets)),
            'share_proven': float(np.mean(fixed_proven)),
            'true_max_worst': float(max(max(f['true']) for f in fixed))}}
