"""The paper's numerical study, reproduced, with the project's designed poses beside it.

Parts (``docs/model.md``, "The paper's numbers"):

(a) Random machines (docs/model.md tolerances), nominal model: the focus error
    the calibration has to remove (paper: up to about 12 mm at the top).
(b) The paper's practical machine (Table 1), 20 records at 0.5 / 0.2 / 0 mm
    noise, scored on both planes (paper Figs 10-11: about 10x better, max
    about 0.65 mm).
(c) Error against the number of records at 0.2 mm (paper Fig 12).
(d) 50 records at 0.2 mm, repeated (paper: 0.2748 ± 0.089 mm on the highest
    plane, 0.1945 ± 0.018 mm on the measuring plane).

"Paper" rows use the paper's procedure: random poses (tilt 0-20°, any
azimuth) on the measuring plane only. "Designed" rows use I-optimal poses
(minimum predicted focus error over the scoring grid) on the measuring plane
and on a gauge block 200 mm higher; part (d) also shows D-optimal and
one-plane designs. Noise is
``gauss:SIGMA`` per table axis (the paper's "no more than" is read as the
standard deviation; see the report). Each repeat draws new poses (random
designs), new noise and, in (c) and (d), a new random machine.
Every number is a grid maximum of the focus error (docs/model.md's score); a
"mean ± std" is over repeats.
"""
import dataclasses
from dataclasses import asdict, dataclass, field
import math
import time

import numpy as np

from rps_calib.calibration.planning.design import optimal_design, random_design
from rps_calib.calibration.accuracy.evaluation import default_planes, grid_angles, score_model
from rps_calib.model.geometry import Geometry
from rps_calib.calibration.identification.estimate import (CalibrationDataError,
                                                           IdentificationOptions, identify)
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import ParameterSet
from rps_calib.calibration.campaign.simulation import model_records

#: The paper's Table 1 "practical" machine (mm, deg; others 0).
PRACTICAL_MACHINE = {
    'd1x': 4.75, 'd1y': 1.15, 'd2x': 2.42, 'd2y': 4.45, 'd3x': 2.28, 'd3y': 0.09,
    'dr12': 2.22, 'dr23': 3.07, 'dr31': 3.95, 'dl1': 0.87, 'dl2': 0.82, 'dl3': 0.85,
    'a1': 0.03, 'a2': 0.08, 'a3': 0.08, 'xf': 5.0, 'yf': 5.0}

#: The paper's numbers (mm) as ``docs/model.md`` quotes them.
PAPER = {
    'nominal_max': 12.0,
    'calibrated_20_max': 0.65,
    'improvement': 10.0,
    'fifty_highest': (0.2748, 0.089),
    'fifty_measuring': (0.1945, 0.018),
    'enough_records': 50,
}

#: Study designs: label -> (method, planes).
DESIGNS = {
    'paper (random, 1 plane)': ('random', (1015.0,)),
    'designed (I-optimal, 2 planes)': ('ioptimal', (1015.0, 1215.0)),
}
#: The headline designed poses (the issue's targets are evaluated on them).
HEADLINE = 'designed (I-optimal, 2 planes)'
#: Extra designs compared in part (d) only.
EXTRA_DESIGNS = {
    'D-optimal, 2 planes': ('doptimal', (1015.0, 1215.0)),
    'D-optimal, 1 plane': ('doptimal', (1015.0,)),
    'I-optimal, 1 plane': ('ioptimal', (1015.0,)),
}
#: Part (d) also repeats the paper's design with z residuals weighted like x, y
#: (z_weight 1, as the paper's plain stacked least squares) to show that weight's share.
PAPER_WEIGHTS = 'paper (random, 1 plane), z_weight 1'


@dataclass(frozen=True)
class StudyConfig:
    """Sizes of the study.

    Attributes
    ----------
    machines : int
        Random machines of part (a).
    repeats : int
        Repeats per cell of parts (b)-(d).
    record_counts : tuple of int
        Pose counts of part (c).
    seed : int
        Master seed; every cell derives its own generator from it.
    """

    machines: int = 100
    repeats: int = 20
    record_counts: tuple = (5, 6, 8, 10, 12, 15, 20, 30, 40, 50, 75, 100)
    seed: int = 2024
    noise_levels: tuple = (0.5, 0.2, 0.0)
    options: dict = field(default_factory=dict)

    @classmethod
    def quick(cls, seed=2024):
        """A few-second version for tests (same parts, fewer repeats and counts)."""
        return cls(machines=8, repeats=2, record_counts=(5, 10, 20, 50), seed=seed)


class _Designs:
    """Designed pose sets are fixed per (method, planes, n): compute each once."""

    def __init__(self, z_weight):
        self._cache = {}
        self.z_weight = z_weight

    def get(self, method, planes, n, rng):
        if method == 'random':
            return random_design(n, planes, rng)
        key = (method, planes, n)
        if key not in self._cache:
            self._cache[key] = optimal_design(n, planes, method, z_weight=self.z_weight)
        return self._cache[key]


def _trial(truth, design, noise, rng, options, rings=False):
    """Simulate, calibrate, score one campaign. Returns a JSON-able dict (mm).

    With ``rings``, the dict also holds the 20° tilt ring of errors per plane.
    """
    campaign = model_records(truth, design, NoiseModel('gauss', noise), rng)
    try:
        result = identify(campaign.measurements, options)
    except CalibrationDataError as exc:
        return {'refused': str(exc)}
    planes = score_model(truth, result.parameters)
    scores = [s.stats() for s in planes]
    out = {'measuring': scores[0]['max'], 'highest': scores[1]['max'],
           'rank': result.rank, 'iterations': result.iterations, 'time_s': result.elapsed,
           'skipped': len(campaign.skipped)}
    if result.predicted is not None:
        # The predicted median of the grid maximum (predict_fit's p50), per plane.
        out['predicted_measuring'] = result.predicted.planes[0].p50
        out['predicted_highest'] = result.predicted.planes[1].p50
    if rings:
        out['rings'] = [_tilt20(s) for s in planes]
    return out


def _summary(trials):
    """mean/std/max of the per-trial grid maxima of each plane (None if all refused)."""
    good = [t for t in trials if 'refused' not in t]
    out = {'trials': len(trials), 'refused': len(trials) - len(good)}
    if len(good) < len(trials):
        out['refusal'] = next(t['refused'] for t in trials if 'refused' in t)
    for key in ('measuring', 'highest', 'predicted_measuring', 'predicted_highest', 'rank',
                'iterations', 'time_s'):
        values = np.array([t[key] for t in good if key in t], dtype=float)
        if values.size:
            out[key] = {'mean': float(values.mean()), 'std': float(values.std()),
                        'min': float(values.min()), 'max': float(values.max())}
    return out


def run_study(config=StudyConfig(), progress=None, geometry=Geometry()):
    """Run parts (a)-(d). Returns a JSON-able dict (mm); see :func:`report.write_study`.

    Parameters
    ----------
    config : StudyConfig
    progress : callable, optional
        ``progress(text)`` for one line of progress (the CLI prints it on stderr).
    """
    say = progress or (lambda text: None)
    started = time.perf_counter()
    options = IdentificationOptions(**dict({'predict_accuracy': True}, **config.options))
    designs = _Designs(options.z_weight)
    seeds = np.random.SeedSequence(config.seed)
    seq_a, seq_b, seq_c, seq_d = seeds.spawn(4)
    out = {'config': asdict(config), 'paper': PAPER, 'options': {
        'z_weight': options.z_weight, 'std_limit': options.std_limit}}

    say(f'(a) {config.machines} random machines, nominal model')
    nominal = ParameterSet.nominal()
    rows = []
    for child in seq_a.spawn(config.machines):
        truth = ParameterSet.random(np.random.default_rng(child))
        rows.append([s.stats()['max'] for s in score_model(truth, nominal)]
                    + _absolute_max(truth, nominal, geometry))
    rows = np.array(rows)
    out['a'] = {'machines': config.machines, 'measuring': rows[:, 0].tolist(),
                'highest': rows[:, 1].tolist(),
                'max_measuring': float(rows[:, 0].max()), 'max_highest': float(rows[:, 1].max()),
                'mean_measuring': float(rows[:, 0].mean()),
                'mean_highest': float(rows[:, 1].mean()),
                'absolute_max_measuring': float(rows[:, 2].max()),
                'absolute_max_highest': float(rows[:, 3].max())}

    say(f'(b) practical machine, 20 records, noise {config.noise_levels} mm, '
        f'{config.repeats} repeats')
    practical = ParameterSet.from_dict(PRACTICAL_MACHINE)
    before = score_model(practical, nominal)
    out['b'] = {'nominal': {'measuring': before[0].stats()['max'],
                            'highest': before[1].stats()['max']},
                'curves': {'azimuth_deg': np.degrees(_ring(before[0], before[0].azimuth))
                           .tolist(),
                           'nominal': [_tilt20(s) for s in before]},
                'cells': {}}
    for label, (method, planes) in DESIGNS.items():
        for noise, child in zip(config.noise_levels, seq_b.spawn(len(config.noise_levels))):
            trials = []
            for r, grandchild in enumerate(child.spawn(config.repeats)):
                rng = np.random.default_rng(grandchild)
                design = designs.get(method, planes, 20, rng)
                trials.append(_trial(practical, design, noise, rng, options, rings=r == 0))
            if 'rings' in trials[0]:
                out['b']['curves'][f'{label} | {noise:g}'] = trials[0].pop('rings')
            out['b']['cells'][f'{label} | {noise:g}'] = _summary(trials)
            cell = out["b"]["cells"][f"{label} | {noise:g}"]
            say(f"    {label}, noise {noise:g}: {_brief(cell)}")

    say(f'(c) records {config.record_counts} at 0.2 mm, {config.repeats} random machines each')
    out['c'] = {'counts': list(config.record_counts), 'cells': {}}
    for label, (method, planes) in DESIGNS.items():
        for n, child in zip(config.record_counts, seq_c.spawn(len(config.record_counts))):
            trials = []
            for grandchild in child.spawn(config.repeats):
                rng = np.random.default_rng(grandchild)
                truth = ParameterSet.random(rng)
                trials.append(_trial(truth, designs.get(method, planes, n, rng), 0.2, rng,
                                     options))
            out['c']['cells'][f'{label} | {n}'] = _summary(trials)
            say(f'    {label}, {n} records: {_brief(out["c"]["cells"][f"{label} | {n}"])}')

    say(f'(d) 50 records at 0.2 mm, {config.repeats} repeats, practical and random machines')
    out['d'] = {'cells': {}}
    cells = [(label, method, planes, options) for label, (method, planes)
             in dict(DESIGNS, **EXTRA_DESIGNS).items()]
    cells.append((PAPER_WEIGHTS, 'random', (1015.0,), dataclasses.replace(options, z_weight=1.0)))
    for machine, child in zip(('practical', 'random'), seq_d.spawn(2)):
        # Common random numbers: every design sees the same machines and noise streams.
        streams = child.spawn(config.repeats)
        for label, method, planes, cell_options in cells:
            trials = []
            for grandchild in streams:
                rng = np.random.default_rng(grandchild)
                truth = practical if machine == 'practical' else ParameterSet.random(rng)
                trials.append(_trial(truth, designs.get(method, planes, 50, rng), 0.2, rng,
                                     cell_options))
            key = f'{machine} | {label}'
            out['d']['cells'][key] = _summary(trials)
            say(f'    {key}: {_brief(out["d"]["cells"][key])}')
    out['targets'] = _targets(out)
    out['elapsed_s'] = time.perf_counter() - started
    say(f'done in {out["elapsed_s"]:.1f} s')
    return out


def _absolute_max(truth, model, geometry):
    """Grid max of |F(p; s) - F(p̂; s)| per plane, mm: the error *without* home differencing.

    Not docs/model.md's score (which references x, y to the home touch point); shown
    in part (a) for comparison with the paper's ~12 mm.
    """
    tilt, azimuth = grid_angles()
    axis = axis_from_tilt_azimuth(tilt, azimuth)
    out = []
    for plane in default_planes(geometry):
        ik = inverse(model, np.full(tilt.size, plane), axis, geometry=geometry, limits=None)
        true = forward(truth, ik.legs[ik.ok], geometry=geometry)
        out.append(float(np.nanmax(np.linalg.norm(true.focus - ik.focus[ik.ok], axis=1))))
    return out


def _ring(score, values):
    """``values`` (T,) restricted to the 20° tilt ring of the grid, in azimuth order."""
    return np.asarray(values)[np.isclose(score.tilt, math.radians(20.0))]


def _tilt20(score):
    """Errors (mm) of the 20° tilt ring of a plane's score, in azimuth order."""
    return _ring(score, score.errors).tolist()


def _brief(cell):
    if 'measuring' not in cell:
        return 'refused: ' + cell.get('refusal', '')
    m, h = cell['measuring'], cell['highest']
    return (f'measuring {m["mean"]:.3f} ± {m["std"]:.3f} (worst {m["max"]:.3f}), '
            f'highest {h["mean"]:.3f} ± {h["std"]:.3f} (worst {h["max"]:.3f}) mm')


def _targets(out):
    """The issue's accuracy targets, evaluated on the study's numbers."""
    designed = HEADLINE
    fifty = [out['d']['cells'][f'{m} | {designed}'] for m in ('practical', 'random')]
    worst50 = max(max(c['measuring']['max'], c['highest']['max']) for c in fifty)
    mean50 = max(max(c['measuring']['mean'], c['highest']['mean']) for c in fifty)
    reach = worst_ok = None
    for n in out['c']['counts']:
        cell = out['c']['cells'][f'{designed} | {n}']
        if 'highest' not in cell:
            continue
        if reach is None and cell['highest']['mean'] <= PAPER['fifty_highest'][0]:
            reach = n
        if max(cell['measuring']['max'], cell['highest']['max']) > 0.15:
            worst_ok = None                 # from this count on, every larger one must meet it
        elif worst_ok is None:
            worst_ok = n
    return {'fifty_designed_mean_max_mm': mean50, 'fifty_designed_worst_mm': worst50,
            'fifty_designed_target_mm': 0.15, 'fifty_designed_met': worst50 <= 0.15,
            'fifty_designed_mean_met': mean50 <= 0.15,
            'records_for_worst_within_target': worst_ok,
            'records_to_paper_highest': reach, 'records_to_paper_highest_target': 20,
            'records_to_paper_highest_met': reach is not None and reach <= 20}
