"""Study: calibrated accuracy and the adequacy check against imperfection level.

For each *cell* (an imperfection level, :data:`CELLS`) and each repeat: a random machine
(docs/model.md tolerances) with that cell's imperfections and 0.2 mm alignment noise is
qualified (10 repeats of one pose), measured with 50 designed poses on two planes
(I-optimal, as the paper study's headline design), identified with the qualified
weights, checked for adequacy and refitted with the extended model (leg scale factors)
and, when the check finds a leg scale pattern, with a *targeted* extension (one scale
factor: of the leg whose single-leg fit leaves the smallest residual sum) and with the
extension the adequacy check *selects* (:func:`~rps_calib.calibration.quality.adequacy.
select_leg_scale`: factors added one at a time while the nested F-test says they help;
the product's extended model); every model
is scored on docs/model.md's grid (:func:`score_imperfect_model`: the legs' scale error
and backlash are in the true machine). Every cell uses the same machines and random
streams (common random numbers), so the *effect* of an imperfection is the paired
difference of the grid maximum from the clean cell's, per repeat.

Leg scale cells put the error on one leg drawn per repeat (the adequacy message should
name it); the realistic machine has ±100 ppm on every leg (random signs), repeatability
0.005 mm, backlash 0.02 mm and probe σ 0.01 mm. Backlash applies to legs and table axes.

The issue's targets, evaluated in :func:`_targets`: the realistic machine calibrates to
<= 0.2 mm max on both planes (mean and worst over repeats); every cell whose mean effect
exceeds 0.1 mm is flagged in >= 90 % of campaigns (and, per campaign, among campaigns
with an effect > 0.1 mm); the clean machine is flagged in <= 5 %; the extended model
brings the 2000 ppm machine within 1.2x of the clean machine's mean accuracy (full
extension, targeted one and selected one reported separately).
"""
from dataclasses import asdict, dataclass
import time

import numpy as np

from rps_calib.calibration.quality.adequacy import (check_adequacy, compare_extended,
                                                    DEFAULT_ALPHA, select_leg_scale)
from rps_calib.calibration.planning.design import optimal_design
from rps_calib.calibration.accuracy.evaluation import score_imperfect_model
from rps_calib.calibration.identification.estimate import CalibrationDataError, identify
from rps_calib.calibration.campaign.imperfections import Imperfections
from rps_calib.calibration.identification.leg_scale import identify_leg_scale
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import (identification_options, qualify,
                                                         simulate_qualification)
from rps_calib.calibration.campaign.simulation import simulate_campaign
from rps_calib.model.kinematics import KinematicsError
from rps_calib.model.parameters import ParameterSet

#: Cells: label -> imperfections as keyword arguments; ``leg_scale_one`` (ppm) goes on one
#: leg drawn per repeat, ``leg_scale_each`` (ppm) on every leg with a random sign. The
#: issue's levels plus 50, 100 and 500 ppm, to show where detection becomes possible.
CELLS = {
    'clean': {},
    'realistic': {'leg_repeatability': 0.005, 'table_repeatability': 0.005,
                  'leg_backlash': 0.02, 'table_backlash': 0.02, 'leg_scale_each': 100.0,
                  'probe_repeatability': 0.01},
    'backlash 0.02 mm': {'leg_backlash': 0.02, 'table_backlash': 0.02},
    'backlash 0.1 mm': {'leg_backlash': 0.1, 'table_backlash': 0.1},
    'leg scale 50 ppm': {'leg_scale_one': 50.0},
    'leg scale 100 ppm': {'leg_scale_one': 100.0},
    'leg scale 200 ppm': {'leg_scale_one': 200.0},
    'leg scale 500 ppm': {'leg_scale_one': 500.0},
    'leg scale 2000 ppm': {'leg_scale_one': 2000.0},
    'probe σ 0.01 mm': {'probe_repeatability': 0.01},
    'probe σ 0.05 mm': {'probe_repeatability': 0.05},
}
#: Alignment noise of every cell, mm (the paper's best case).
ALIGNMENT_NOISE = 0.2
#: Planes and size of the designed campaign.
PLANES = (1015.0, 1215.0)
POSES = 50
#: Effect on the grid maximum that "matters", mm (the issue's 0.1 mm).
MATTERS = 0.1


@dataclass(frozen=True)
class ImperfectionStudyConfig:
    """Sizes of the study: ``repeats`` per cell, master ``seed``."""

    repeats: int = 50
    seed: int = 2026

    @classmethod
    def quick(cls, seed=2026):
        """Two repeats per cell (a test-sized run)."""
        return cls(repeats=2, seed=seed)


def _imperfections(spec, rng):
    spec = dict(spec)
    kwargs = {}
    for key in ('leg_repeatability', 'leg_backlash'):
        if key in spec:
            kwargs[key] = (spec.pop(key),) * 3
    for key in ('table_repeatability', 'table_backlash'):
        if key in spec:
            kwargs[key] = (spec.pop(key),) * 2
    scale = np.zeros(3)
    if 'leg_scale_one' in spec:
        scale[rng.integers(3)] = spec.pop('leg_scale_one')
    if 'leg_scale_each' in spec:
        scale = spec.pop('leg_scale_each') * rng.choice([-1.0, 1.0], 3)
    kwargs['leg_scale_ppm'] = tuple(scale)
    kwargs.update(spec)
    return Imperfections(**kwargs)


def _grid_max(truth, params, imperfections, leg_scale=(0.0, 0.0, 0.0)):
    scores = score_imperfect_model(truth, params, imperfections, leg_scale)
    return [s.stats()['max'] for s in scores]


def _trial(spec, design, seed):
    """One campaign of one cell; JSON-able dict (mm)."""
    rng = np.random.default_rng(seed)
    truth = ParameterSet.random(rng)
    imperfections = _imperfections(spec, rng)
    noise = NoiseModel('gauss', ALIGNMENT_NOISE)
    q = qualify(simulate_qualification(truth, noise=noise, imperfections=imperfections,
                                       rng=rng))
    records = simulate_campaign(truth, design, noise, rng,
                                imperfections=imperfections).measurements
    try:
        result = identify(records, identification_options(q, predict_accuracy=False))
        extended = identify_leg_scale(records, result.parameters, q.campaign_noise,
                                      q.z_noise)
    except (CalibrationDataError, KinematicsError) as exc:
        return {'refused': str(exc)}
    base = check_adequacy(records, result.parameters, result.rank, q)
    after = check_adequacy(records, extended.parameters, extended.rank, q,
                           leg_scale=extended.leg_scale_ppm * 1e-6)
    verdict = compare_extended(base, after)
    named = base.candidates[0]['name'] if base.flagged and base.candidates else ''
    grid_targeted, targeted_leg = None, 0
    if base.flagged and any(c['name'].startswith('leg scale') and c['p_value'] < DEFAULT_ALPHA
                            for c in base.candidates):
        # One scale factor: the leg whose single-leg extension leaves the smallest sum.
        fits = [identify_leg_scale(records, result.parameters, q.campaign_noise, q.z_noise,
                                   legs=(leg,)) for leg in (1, 2, 3)]
        sums = [check_adequacy(records, f.parameters, f.rank, q,
                               leg_scale=f.leg_scale_ppm * 1e-6).statistic for f in fits]
        best = fits[int(np.argmin(sums))]
        targeted_leg = best.legs[0]
        grid_targeted = _grid_max(truth, best.parameters, imperfections,
                                  best.leg_scale_ppm * 1e-6)
    chosen, _ = select_leg_scale(records, result.parameters, result.rank, q)
    grid21 = _grid_max(truth, result.parameters, imperfections)
    grid_selected = grid21 if chosen is None else _grid_max(
        truth, chosen.parameters, imperfections, chosen.leg_scale_ppm * 1e-6)
    grid24 = _grid_max(truth, extended.parameters, imperfections,
                       extended.leg_scale_ppm * 1e-6)
    scaled = [i for i, k in enumerate(imperfections.leg_scale_ppm) if abs(k) > 0]
    return {'grid21': grid21, 'grid24': grid24,
            'grid_targeted': grid_targeted or grid21,
            'targeted_leg_right': bool(len(scaled) == 1 and targeted_leg == scaled[0] + 1),
            'grid_auto': grid24 if verdict['helps'] else grid21,
            'grid_selected': grid_selected,
            'selected_legs': [] if chosen is None else list(chosen.legs),
            'flagged': base.flagged, 'ratio': base.ratio, 'p_value': base.p_value,
            'message': base.message, 'named': named,
            'named_right': bool(len(scaled) == 1 and named
                                == f'leg scale error on leg {scaled[0] + 1}'),
            'extended_helps': verdict['helps'], 'extended_flagged': after.flagged,
            'leg_scale_true_ppm': list(imperfections.leg_scale_ppm),
            'leg_scale_fit_ppm': extended.leg_scale_ppm.tolist(),
            'extended_rank': extended.rank, 'rank': result.rank,
            'qualified_noise': q.alignment_noise, 'z_weight': q.z_weight}


def _stats(values):
    values = np.asarray(values, dtype=float)
    return {'mean': float(values.mean()), 'std': float(values.std()),
            'max': float(values.max())}


def run_imperfection_study(config=ImperfectionStudyConfig(), progress=None):
    """Run every cell (module docstring). Returns a JSON-able dict (mm)."""
    say = progress or (lambda text: None)
    started = time.perf_counter()
    design = optimal_design(POSES, PLANES, 'ioptimal')
    seeds = np.random.SeedSequence(config.seed).spawn(config.repeats)
    trials = {}
    for label, spec in CELLS.items():
        trials[label] = [_trial(spec, design, seed) for seed in seeds]
        say(f'{label}: done ({time.perf_counter() - started:.0f} s)')
    clean = trials['clean']
    cells = {}
    for label, rows in trials.items():
        good = [(r, c) for r, c in zip(rows, clean) if 'refused' not in r and 'refused' not in c]
        worst21 = [max(r['grid21']) for r, _ in good]
        effect = [max(r['grid21']) - max(c['grid21']) for r, c in good]
        mattering = [r['flagged'] for (r, _), e in zip(good, effect) if e > MATTERS]
        cells[label] = {
            'spec': CELLS[label], 'trials': len(rows), 'refused': len(rows) - len(good),
            'grid21_measuring': _stats([r['grid21'][0] for r, _ in good]),
            'grid21_highest': _stats([r['grid21'][1] for r, _ in good]),
            'grid21': _stats(worst21),
            'grid24': _stats([max(r['grid24']) for r, _ in good]),
            'grid_auto': _stats([max(r['grid_auto']) for r, _ in good]),
            'grid_targeted': _stats([max(r['grid_targeted']) for r, _ in good]),
            'grid_selected': _stats([max(r['grid_selected']) for r, _ in good]),
            'selected_factors': _stats([len(r['selected_legs']) for r, _ in good]),
            'effect': _stats(effect),
            'flagged_rate': float(np.mean([r['flagged'] for r, _ in good])),
            'flagged_when_matters': (float(np.mean(mattering)) if mattering else None),
            'campaigns_mattering': len(mattering),
            'named_right_rate': float(np.mean([r['named_right'] for r, _ in good])),
            'targeted_leg_right_rate': float(np.mean([r['targeted_leg_right']
                                                      for r, _ in good])),
            'extended_helps_rate': float(np.mean([r['extended_helps'] for r, _ in good])),
            'ratio': _stats([r['ratio'] for r, _ in good]),
            'example_message': next((r['message'] for r, _ in good if r['flagged']),
                                    good[0][0]['message'] if good else ''),
        }
    out = {'config': asdict(config), 'alignment_noise_mm': ALIGNMENT_NOISE,
           'poses': POSES, 'planes': list(PLANES), 'cells': cells,
           'trials': trials}
    out['targets'] = _targets(cells)
    out['elapsed_s'] = time.perf_counter() - started
    return out


def _targets(cells):
    realistic = cells['realistic']
    worst = max(realistic['grid21_measuring']['max'], realistic['grid21_highest']['max'])
    mean = max(realistic['grid21_measuring']['mean'], realistic['grid21_highest']['mean'])
    mattering = {k: c['flagged_rate'] for k, c in cells.items()
                 if k != 'clean' and c['effect']['mean'] > MATTERS}
    per_campaign = {k: c['flagged_when_matters'] for k, c in cells.items()
                    if k != 'clean' and c['flagged_when_matters'] is not None}
    clean = cells['clean']['grid21']['mean']
    extended = cells['leg scale 2000 ppm']['grid24']['mean']
    targeted = cells['leg scale 2000 ppm']['grid_targeted']['mean']
    selected = cells['leg scale 2000 ppm']['grid_selected']['mean']
    selected_clean = cells['clean']['grid_selected']['mean']
    return {
        'realistic_worst_mm': worst, 'realistic_mean_mm': mean,
        'realistic_met': worst <= 0.2,
        'detection_cells': mattering,
        'detection_met': all(v >= 0.9 for v in mattering.values()),
        'detection_per_campaign': per_campaign,
        'clean_flagged_rate': cells['clean']['flagged_rate'],
        'clean_met': cells['clean']['flagged_rate'] <= 0.05,
        'extended_2000_over_clean': extended / clean,
        'extended_met': extended <= 1.2 * clean,
        'targeted_2000_over_clean': targeted / clean,
        'targeted_met': targeted <= 1.2 * clean,
        'selected_2000_over_clean': selected / clean,
        'selected_clean_over_clean': selected_clean / clean,
        'selected_met': selected <= 1.2 * clean,
    }
