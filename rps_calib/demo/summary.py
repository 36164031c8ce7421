"""The demo's before/after comparison and its report (ROS-free).

Collects what the demo measured — the acceptance test's measured pose accuracy before and
after (live runs), held-out residuals of verification campaigns (optional live, always in
replay), the calibration's prediction, and (the machine being simulated) the true focus
error over docs/model.md's grid — into a table, a markdown report and PNG plots.
Millimetres and degrees throughout.
"""
from dataclasses import dataclass, field
import json
from pathlib import Path

import numpy as np

from rps_calib.io.plots import figure, plot_parameters, plot_residual_bars, plot_rings, save
from rps_calib.io.sequential_plot import plot_predicted_bounds
from rps_calib.model.parameters import ParameterSet


@dataclass
class Stage:
    """One model's accuracy, as the demo measured it.

    Attributes
    ----------
    label : str
        ``'nominal'`` or ``'calibrated'``.
    parameter_set_id : str
        The controller's id of the model.
    holdout : HoldoutResiduals or None
        Residuals of the model on a verification campaign it was not fitted to (None: no
        verification campaign was run).
    scores : list of PlaneScore
        True focus error over the grid, one per plane (simulation only).
    acceptance : dict, optional
        The ``/rps/acceptance_test`` report of the model (mm; its ``planes`` give the
        measured ``ap_max`` per plane), None if none was run.
    predicted : list of dict, optional
        Predicted distribution of the grid maximum focus error per plane (``plane_z``,
        ``p50``, ``p95``; :func:`rps_calib.calibration.accuracy.prediction.predict_max_error`), mm.
    """

    label: str
    parameter_set_id: str
    holdout: object
    scores: list
    predicted: list = None
    acceptance: dict = None


@dataclass
class DemoSummary:
    """Everything the report shows.

    Attributes
    ----------
    before, after : Stage
    target_mm : float
        The demo's pass mark: calibrated max true error on every plane, mm.
    parameters : dict
        Identified parameters ``{name: value}`` (mm, deg).
    std : dict
        Their standard deviations (mm, deg).
    truth : dict
        The simulated machine's true parameters (mm, deg).
    calibration : dict
        Figures of the fit (iterations, RMS residual, condition number,
        unidentifiable directions, rejected records).
    bag : str
        Path of the recorded calibration bag ('' in replay mode).
    wall_time : dict
        Seconds per step.
    measured : dict
        What was measured on the machine, in words and counts (``{name: value}``; e.g. the
        poses and cycles of each step), shown in the report.
    auto : dict, optional
        The auto calibration (``/rps/auto_calibrate``): ``target_mm``, ``proven``,
        ``campaign_id``, ``poses``, ``records``, ``batch_size``, ``pose_budget``,
        ``wall_time_s`` and ``batches`` (one
        :meth:`~rps_calib.calibration.planning.sequential.BatchReport.to_dict` per fit, mm).
    """

    before: Stage
    after: Stage
    target_mm: float
    parameters: dict
    std: dict
    truth: dict
    calibration: dict
    bag: str = ''
    wall_time: dict = field(default_factory=dict)
    auto: dict = None
    measured: dict = field(default_factory=dict)

    @property
    def passed(self):
        """True when the calibrated max true error is within the target on every plane."""
        return all(s.stats()['max'] is not None and s.stats()['max'] <= self.target_mm
                   for s in self.after.scores)

    def rows(self):
        """The before/after table: list of (quantity, before, after) with numbers in mm."""
        rows = []
        for b, a in zip(self.before.scores, self.after.scores):
            sb, sa = b.stats(), a.stats()
            for key in ('max', 'mean', 'p95'):
                rows.append((f'true error {key}, plane {b.plane_z:g}', sb[key], sa[key]))
        ab, aa = self.before.acceptance, self.after.acceptance
        if ab and aa:
            for plane, figures in ab['planes'].items():
                after = aa['planes'].get(plane)
                rows.append((f'acceptance measured AP max, plane {float(plane):g}',
                             figures['ap_max'], after['ap_max'] if after else None))
        if self.before.holdout is not None and self.after.holdout is not None:
            hb, ha = self.before.holdout.stats(), self.after.holdout.stats()
            rows.append(('held-out residual RMS ‖r_xy‖', hb['xy_rms'], ha['xy_rms']))
            rows.append(('held-out residual max ‖r_xy‖', hb['xy_max'], ha['xy_max']))
        for p in self.after.predicted or []:
            for key in ('p50', 'p95'):
                rows.append((f'predicted {key} of the max, plane {p["plane_z"]:g}', None,
                             p[key]))
        return rows

    def table_text(self):
        """The table as aligned plain text."""
        lines = [f'{"mm":44s} {"before":>10s} {"after":>10s}']
        for name, before, after in self.rows():
            lines.append(f'{name:44s} {_num(before):>10s} {_num(after):>10s}')
        return '\n'.join(lines)

    def to_dict(self):
        """JSON-able summary."""
        return {
            'passed': self.passed, 'target_mm': self.target_mm,
            'table': [{'quantity': n, 'before': b, 'after': a} for n, b, a in self.rows()],
            'before_id': self.before.parameter_set_id, 'after_id': self.after.parameter_set_id,
            'parameters': self.parameters, 'std': self.std, 'truth': self.truth,
            'calibration': self.calibration, 'bag': self.bag, 'wall_time_s': self.wall_time,
            'auto': self.auto, 'measured': self.measured,
        }


def verdict_lines(summary):
    """The demo's verdict in two lines: what it checked and showed, and what a real machine
    could have shown instead (mm).

    The target is checked on the true focus error, which only a simulation knows (the
    simulated machine's true parameters, the driver's or a replay's truth file, over
    docs/model.md's grid); a real machine has the fit's predicted bound and the acceptance
    test's measured AP instead.
    """
    scores = [s.stats()['max'] for s in summary.after.scores]
    planes = [s.plane_z for s in summary.after.scores]
    missed = [f'{z:g}' for z, m in zip(planes, scores) if m is None or m > summary.target_mm]
    figures = ', '.join(f'{_num(m)} mm on plane {z:g}' for z, m in zip(planes, scores))
    first = (f'demo {"PASSED" if summary.passed else "FAILED"}: checked the target on the '
             f'true focus error (simulation only: the simulated machine\'s true parameters over '
             f'docs/model.md\'s grid): calibrated max {figures}, '
             + (f'within the target {summary.target_mm:g} mm' if not missed else
                f'over the target {summary.target_mm:g} mm on plane {", ".join(missed)}'))
    real = []
    if summary.after.predicted:
        auto = summary.auto
        real.append('the fit\'s predicted p95 of the grid maximum, ' + ', '.join(
            f'{p["p95"]:.4f} mm on plane {p["plane_z"]:g}' for p in summary.after.predicted)
            + ('' if not auto else f' (auto calibration target {auto["target_mm"]:g} mm: '
               + ('proven' if auto['proven'] else 'NOT proven') + ')'))
    if (summary.after.acceptance or {}).get('verdict'):
        real.append('the acceptance test after calibration: '
                    f'{summary.after.acceptance["verdict"].upper()} (its line says what it '
                    'showed and what would decide it)')
    second = ('a real machine has no true error; there the demo could have shown '
              + ('; '.join(real) if real else 'only the fit\'s prediction'))
    return [first, second]


def _num(value):
    return '-' if value is None or not np.isfinite(value) else f'{value:.4f}'


def write_report(summary, out_dir):
    """Write ``report.md``, ``summary.json`` and the PNG plots into ``out_dir``.

    Returns
    -------
    Path
        The markdown report.
    """
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    _plot_error_maps(summary, out / 'error_map.png')
    verified = summary.before.holdout is not None and summary.after.holdout is not None
    if verified:
        _plot_residuals(summary, out / 'residuals.png')
    _plot_parameters(summary, out / 'parameters.png')
    (out / 'summary.json').write_text(json.dumps(summary.to_dict(), indent=2) + '\n')
    verdict = verdict_lines(summary)
    lines = [
        '# rps_calib demo: calibration of a simulated machine', '',
        f'Result: **{verdict[0].removeprefix("demo ")}**.', '',
        verdict[1][0].upper() + verdict[1][1:] + '.', '',
        f'Models: before `{summary.before.parameter_set_id}`, '
        f'after `{summary.after.parameter_set_id}`.', '',
        '| quantity (mm) | before | after |', '|---|---:|---:|',
    ]
    lines += [f'| {n} | {_num(b)} | {_num(a)} |' for n, b, a in summary.rows()]
    if summary.measured:
        lines += ['', '## What was measured', '']
        lines += [f'- {k}: {v}' for k, v in summary.measured.items()]
    cal = summary.calibration
    lines += ['', '## Calibration', '']
    for key, value in cal.items():
        if isinstance(value, (list, tuple)):
            lines.append(f'- {key}: {len(value)}')
            lines += [f'  - `{item}`' for item in value]
        elif isinstance(value, float):
            lines.append(f'- {key}: {value:.4g}')
        else:
            lines.append(f'- {key}: {value}')
    auto = summary.auto
    if auto:
        plot_predicted_bounds(auto['batches'], auto['target_mm'], out / 'auto_calibration.png',
                              title='Auto calibration: predicted accuracy per batch')
        last = auto['batches'][-1]['planes']
        lines += ['', '## Auto calibration (/rps/auto_calibrate)', '',
                  f'- target {auto["target_mm"]:g} mm (predicted p95 of the grid maximum on '
                  f'every plane): **{"proven" if auto["proven"] else "NOT proven"}**',
                  f'- poses used: {auto["poses"]} ({auto["records"]} records incl. homes) in '
                  f'campaign `{auto["campaign_id"]}`; {len(auto["batches"])} fits; start '
                  f'design 12 poses, then batches of {auto["batch_size"]}, budget '
                  f'{auto["pose_budget"]}',
                  f'- wall time: {auto["wall_time_s"]:.1f} s (measuring, fits and pose '
                  'selection)',
                  '- final prediction: ' + ', '.join(
                      f'plane {p["plane_z"]:g} mm p50 {p["p50"]:.4f} / p95 {p["p95"]:.4f} mm'
                      for p in last),
                  '', '| fit | poses | ' + ' | '.join(
                      f'p50 / p95 {p["plane_z"]:g}' for p in last) + ' | RMS xy |',
                  '|---:|---:|' + '---:|' * (len(last) + 1)]
        lines += [f'| {b["batch"]} | {b["poses"]} | ' + ' | '.join(
            f'{p["p50"]:.4f} / {p["p95"]:.4f}' for p in b['planes'])
            + f' | {b["rms_xy_mm"]:.4f} |' for b in auto['batches']]
        lines += ['', '![Predicted p50 and p95 of the grid maximum per batch]'
                  '(auto_calibration.png)']
    if summary.bag:
        lines += ['', f'Calibration bag: `{summary.bag}`']
    if summary.wall_time:
        lines += ['', '## Wall time (s)', '']
        lines += [f'- {k}: {v:.1f}' for k, v in summary.wall_time.items()]
    lines += ['', '## Plots', '',
              '![True focus error over the grid, before and after](error_map.png)', '']
    if verified:
        lines += ['![Held-out residuals per verification record](residuals.png)', '']
    if summary.before.acceptance:
        lines += ['![Acceptance test before and after](acceptance/acceptance.png)', '']
    lines += ['![Identified parameters with 2-std error bars, and the truth](parameters.png)',
              '']
    path = out / 'report.md'
    path.write_text('\n'.join(lines))
    return path


def _plot_error_maps(summary, path):
    planes = len(summary.before.scores)
    fig, axes = figure(planes, 2, figsize=(11, 3.6 * planes), squeeze=False, sharex=True)
    for row, (before, after) in enumerate(zip(summary.before.scores, summary.after.scores)):
        for col, (stage, score) in enumerate(((summary.before, before),
                                              (summary.after, after))):
            ax = axes[row, col]
            plot_rings(ax, score.tilt, score.azimuth, score.errors)
            if stage is summary.after:
                ax.axhline(summary.target_mm, color='k', ls='--', lw=0.8, label='target')
            ax.set_title(f'{stage.label}: plane {score.plane_z:g} mm, '
                         f'max {np.nanmax(score.errors):.3f} mm')
            ax.set_ylabel('|e| (mm)')
    axes[0, 0].legend(fontsize=7)
    fig.tight_layout()
    save(fig, path, dpi=90)


def _plot_residuals(summary, path):
    series = []
    for stage in (summary.before, summary.after):
        norm = stage.holdout.xy_norm
        series.append((f'{stage.label} (RMS {stage.holdout.stats()["xy_rms"]:.3f} mm)',
                       np.arange(norm.size), norm, None))
    plot_residual_bars(path, series, 'verification record', 'held-out |r_xy| (mm)',
                       'Held-out residuals per verification record', log=True)


def _plot_parameters(summary, path):
    std = ParameterSet.from_dict(summary.std).vector if summary.std else None
    plot_parameters(path, ParameterSet.from_dict(summary.parameters).vector, std,
                    truth=ParameterSet.from_dict(summary.truth).vector,
                    title='Identified parameters and the truth')
