"""Markdown reports with PNG plots (matplotlib, Agg backend): calibration and study.

:func:`write_calibration_report` documents one identification (residuals per
record, parameter values with error bars, predicted error map);
:func:`write_study_report` puts the study's numbers beside the paper's.
"""
import json
import os

import numpy as np

from rps_calib.calibration.accuracy.evaluation import predicted_error_map
from rps_calib.calibration.studies.paper_study import DESIGNS, PAPER
from rps_calib.io.plots import figure, plot_parameters, plot_residual_bars, plot_rings, save
from rps_calib.model.parameters import ANGLE_PARAMS


def _save(fig, directory, name):
    save(fig, os.path.join(directory, name))
    return name


def _mm(value, digits=3):
    return '—' if value is None else f'{value:.{digits}f}'


# --------------------------------------------------------------------------------------
# Calibration report
# --------------------------------------------------------------------------------------
def write_calibration_report(result, records, directory, title='Calibration report'):
    """Write ``report.md``, ``result.json`` and three PNGs into ``directory``.

    Parameters
    ----------
    result : IdentificationResult
    records : MeasurementSet
        The records given to :func:`rps_calib.calibration.identification.estimate.identify`.
    directory : str or path
        Created if missing.

    Returns
    -------
    str
        Path of the markdown file.
    """
    os.makedirs(directory, exist_ok=True)
    data = result.to_dict()
    with open(os.path.join(directory, 'result.json'), 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=2)
    plots = [_plot_residuals(result, records, directory),
             _plot_parameters(result, directory),
             _plot_error_map(result, directory)]
    lines = [f'# {title}', '', f'- status: **{result.status}** ({result.message})',
             f'- records: {len(records)} ({records.n_poses} poses, {records.n_homes} homes), '
             f'used {result.n_records}',
             f'- iterations: {result.iterations}, wall time {result.elapsed * 1e3:.1f} ms',
             f'- residuals: RMS x/y {result.rms_xy:.4f} mm, max |xy| {result.max_xy:.4f} mm, '
             f'RMS z {result.rms_z:.4f} mm; noise sigma {result.sigma:.4f} mm',
             f'- identified directions: {result.rank} of {len(result.fitted)} '
             f'(condition number {result.condition_number:.3g}, tolerance-scaled)', '']
    if result.predicted is not None:
        pred = result.predicted
        lines += ['## Predicted accuracy', '',
                  f'Quantiles of the grid maximum |focus error| per plane, over '
                  f'{pred.samples} draws of where the true parameters may be given the fit '
                  f'(`rps-calib target-study` measures how often the p95 covers the truth). '
                  f'The bound is the quantile at {pred.confidence:.0%} confidence; the '
                  f'largest, {pred.worst:.3f} mm, is the figure the parameter set carries.',
                  '', '| plane (mm) | p50 (mm) | p95 (mm) | bound (mm) |', '|---|---|---|---|']
        lines += [f'| {p.plane_z:g} | {p.p50:.3f} | {p.p95:.3f} | {p.bound:.3f} |'
                  for p in pred.planes]
        lines.append('')
    lines += ['## Parameters', '', '| name | value | std | unit |', '|---|---|---|---|']
    std = result.std_dict()
    for name, value in result.parameters.to_dict().items():
        unit = 'deg' if name in ANGLE_PARAMS else 'mm'
        lines.append(f'| {name} | {value:.4f} | {std[name]:.4f} | {unit} |')
    lines += ['', '## Not identified (kept at the initial model)', '']
    for d in result.unidentifiable:
        lines.append(f'- **{d["name"]}**: `{d["expression"]}`: {d["reason"]}')
    lines += ['', '## Weakest identified directions', '']
    for d in result.weakest:
        lines.append(f'- `{d["expression"]}`: +-{d["std_bands"]:.3g} tolerance bands')
    lines += ['', '## Strongest correlations', '']
    lines += [f'- {c["a"]} / {c["b"]}: {c["rho"]:+.3f}' for c in result.correlations]
    if result.rejected:
        lines += ['', '## Rejected records', '']
        lines += [f'- {r["label"]} (record {r["index"]}): residual '
                  f'{np.linalg.norm(r["residual_mm"][:2]):.3f} mm, {r["score"]:.1f} robust std'
                  for r in result.rejected]
    lines += ['', '## Plots', ''] + [f'![{p}]({p})' for p in plots]
    path = os.path.join(directory, 'report.md')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines) + '\n')
    return path


def _plot_residuals(result, records, directory):
    index = np.arange(len(records))
    norm = np.linalg.norm(result.residuals[:, :2], axis=1)
    rejected = np.zeros(len(records), bool)
    rejected[[r['index'] for r in result.rejected]] = True
    kept = records.is_pose & ~rejected
    series = [('|xy residual| (pose)', index[kept], norm[kept], 'tab:blue')]
    if rejected.any():
        series.append(('rejected', index[rejected], norm[rejected], 'tab:red'))
    plot_residual_bars(os.path.join(directory, 'residuals.png'), series, 'record index', 'mm',
                       'Residuals per record (model minus measurement)',
                       points=('|z residual|', index, np.abs(result.residuals[:, 2])))
    return 'residuals.png'


def _plot_parameters(result, directory):
    plot_parameters(os.path.join(directory, 'parameters.png'), result.parameters.vector,
                    result.std, fitted=result.fitted)
    return 'parameters.png'


def _plot_error_map(result, directory):
    maps = predicted_error_map(result.parameters, result.predictive_covariance)
    fig, axes = figure(1, len(maps), figsize=(10, 3.4), sharey=True, squeeze=False)
    for ax, (plane, tilt, azimuth, rms) in zip(axes[0], maps):
        plot_rings(ax, tilt, azimuth, rms, label='{:g}°')
        ax.set_title(f'plane {plane:g} mm')
    axes[0, 0].set_ylabel('predicted RMS focus error (mm)')
    axes[0, -1].legend(title='tilt', fontsize=8)
    fig.suptitle('Predicted focus error over the scoring grid', y=1.03)
    return _save(fig, directory, 'predicted_error.png')


# --------------------------------------------------------------------------------------
# Study report
# --------------------------------------------------------------------------------------
def _cell(cell, plane):
    if plane not in cell:
        return 'refused'
    c = cell[plane]
    return f'{c["mean"]:.3f} ± {c["std"]:.3f} (worst {c["max"]:.3f})'


def write_study_report(study, directory):
    """Write ``study.md``, ``study.json`` and the PNG plots of a :func:`run_study` result.

    Returns
    -------
    str
        Path of the markdown file.
    """
    os.makedirs(directory, exist_ok=True)
    with open(os.path.join(directory, 'study.json'), 'w', encoding='utf-8') as stream:
        json.dump(study, stream, indent=1)
    plots = [_plot_nominal(study, directory), _plot_rings(study, directory),
             _plot_counts(study, directory), _plot_fifty(study, directory)]
    cfg = study['config']
    a, b, c, d = study['a'], study['b'], study['c'], study['d']
    hi, hi_std = PAPER['fifty_highest']
    me, me_std = PAPER['fifty_measuring']
    lines = [
        '# Numerical study: the paper beside this project', '',
        f'Grid maxima of the focus error (docs/model.md score), mm; mean ± std over '
        f'{cfg["repeats"]} repeats (worst repeat in brackets). Noise: gauss, per table axis. '
        f'Identification: z_weight {study["options"]["z_weight"]:g}, std_limit '
        f'{study["options"]["std_limit"]}. Study time {study["elapsed_s"]:.0f} s.', '',
        '## Headline', '',
        '| quantity | paper | ours |', '|---|---|---|',
        f'| (a) nominal model, max over {a["machines"]} random machines, highest plane | '
        f'~{PAPER["nominal_max"]:g} | {a["max_highest"]:.2f} '
        f'(measuring {a["max_measuring"]:.2f}) |',
        f'| (a) same, absolute error without home differencing (not docs/model.md\'s score) | '
        f'~{PAPER["nominal_max"]:g} | {a["absolute_max_highest"]:.2f} |',
    ]
    for label in DESIGNS:
        cell = b['cells'][f'{label} | 0.2']
        lines.append(f'| (b) practical machine, 20 records, 0.2 mm, {label}: highest | '
                     f'~{PAPER["calibrated_20_max"]:g} max | {_cell(cell, "highest")} |')
    for label in DESIGNS:
        cell = d['cells'][f'practical | {label}']
        lines.append(f'| (d) 50 records, 0.2 mm, practical machine, {label}: highest | '
                     f'{hi} ± {hi_std} | {_cell(cell, "highest")} |')
        lines.append(f'| (d) same, measuring plane | {me} ± {me_std} | '
                     f'{_cell(cell, "measuring")} |')
    t = study['targets']
    lines += [
        f'| target: 50 designed records, worst max both planes ≤ 0.15 | — | '
        f'{t["fifty_designed_worst_mm"]:.3f} '
        f'({"met" if t["fifty_designed_met"] else "NOT met"}) |',
        f'| same target read as the mean over repeats | — | '
        f'{t["fifty_designed_mean_max_mm"]:.3f} '
        f'({"met" if t["fifty_designed_mean_met"] else "NOT met"}) |',
        f'| (c) designed records from which on the worst repeat is ≤ 0.15 on both planes, '
        f'random machines (a worst of {study["config"]["repeats"]} is itself noisy: compare '
        f'(d)) | — | {t["records_for_worst_within_target"] or "none of the counts"} |',
        f'| target: designed records to reach the paper\'s {hi} on the highest plane ≤ 20 | '
        f'50 (random) | {t["records_to_paper_highest"]} '
        f'({"met" if t["records_to_paper_highest_met"] else "NOT met"}) |', '',
        '## (b) Practical machine (paper Table 1), 20 records', '',
        f'Nominal model: measuring {b["nominal"]["measuring"]:.3f}, highest '
        f'{b["nominal"]["highest"]:.3f} mm.', '',
        '| design | noise (mm) | measuring plane | highest plane | improvement (highest) |',
        '|---|---|---|---|---|']
    for key, cell in b['cells'].items():
        label, noise = key.split(' | ')
        if 'highest' not in cell:
            ratio = '—'
        elif cell['highest']['max'] < 1e-6:
            ratio = 'exact (< 1e-6 mm)'
        else:
            ratio = f'{b["nominal"]["highest"] / cell["highest"]["mean"]:.0f}x'

        lines.append(f'| {label} | {noise} | {_cell(cell, "measuring")} | '
                     f'{_cell(cell, "highest")} | {ratio} |')
    lines += ['', f'Paper: about {PAPER["improvement"]:g}x better, max about '
              f'{PAPER["calibrated_20_max"]} mm (Figs 10-11).', '',
              '## (c) Error against the number of records, 0.2 mm, random machines', '',
              '| records | ' + ' | '.join(f'{lab}: measuring | {lab}: highest'
                                          for lab in DESIGNS) + ' |',
              '|---|' + '---|---|' * len(DESIGNS)]
    for n in c['counts']:
        row = [str(n)]
        for label in DESIGNS:
            cell = c['cells'][f'{label} | {n}']
            row += [_cell(cell, 'measuring'), _cell(cell, 'highest')]
        lines.append('| ' + ' | '.join(row) + ' |')
    refused = [cell.get('refusal') for cell in c['cells'].values() if cell.get('refused')]
    if refused:
        lines += ['', f'Refused cells: {refused[0]}']
    lines += ['', f'Paper (Fig 12): no gain beyond about {PAPER["enough_records"]} records.', '',
              '## (d) 50 records, 0.2 mm', '',
              '| machine | design | measuring plane | highest plane | predicted (measuring / '
              'highest) |', '|---|---|---|---|---|',
              f'| paper | random, 1 plane | {me} ± {me_std} | {hi} ± {hi_std} | — |']
    for key, cell in d['cells'].items():
        machine, label = key.split(' | ')
        predicted = ('—' if 'predicted_measuring' not in cell else
                     f'{cell["predicted_measuring"]["mean"]:.3f} / '
                     f'{cell["predicted_highest"]["mean"]:.3f}')
        lines.append(f'| {machine} | {label} | {_cell(cell, "measuring")} | '
                     f'{_cell(cell, "highest")} | {predicted} |')
    lines += ['', '"Predicted" is what the calibration reports without knowing the truth '
              '(covariance propagated to the grid maximum).', '', '## Plots', '']
    lines += [f'![{p}]({p})' for p in plots]
    path = os.path.join(directory, 'study.md')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines) + '\n')
    return path


def _plot_nominal(study, directory):
    a = study['a']
    fig, ax = figure(figsize=(6, 3.2))
    bins = np.linspace(0, max(max(a['highest']), max(a['measuring'])) * 1.05, 25)
    ax.hist(a['measuring'], bins=bins, alpha=0.6, label='measuring plane 1015 mm')
    ax.hist(a['highest'], bins=bins, alpha=0.6, label='highest plane 1215 mm')
    ax.axvline(PAPER['nominal_max'], color='k', ls='--', label='paper: up to ~12 mm')
    ax.set_xlabel('grid max focus error, nominal model (mm)')
    ax.set_ylabel('machines')
    ax.set_title(f'(a) {a["machines"]} random machines, uncalibrated')
    ax.legend(fontsize=8)
    return _save(fig, directory, 'a_nominal.png')


def _plot_rings(study, directory):
    curves = study['b']['curves']
    azimuth = curves['azimuth_deg']
    fig, axes = figure(2, 2, figsize=(10, 6), sharex=True)
    for row, label in enumerate(DESIGNS):
        for col, plane in enumerate(('measuring', 'highest')):
            ax = axes[row, col]
            for key, values in curves.items():
                if key == 'azimuth_deg' or (key != 'nominal' and not key.startswith(label)):
                    continue
                name = 'nominal' if key == 'nominal' else f'noise {key.split(" | ")[1]} mm'
                ax.semilogy(azimuth, np.maximum(values[col], 1e-6), label=name)
            ax.set_title(f'{label}: {plane} plane', fontsize=9)
            ax.set_ylabel('error at 20° tilt (mm)')
    for ax in axes[-1]:
        ax.set_xlabel('azimuth (deg)')
    axes[0, 1].legend(fontsize=8)
    fig.suptitle('(b) practical machine, 20 records (paper Figs 10-11), one realisation; '
                 'errors below 1e-6 mm drawn at 1e-6')
    return _save(fig, directory, 'b_practical_rings.png')


def _plot_counts(study, directory):
    c = study['c']
    fig, axes = figure(1, 2, figsize=(10, 3.6), sharey=True)
    for ax, plane in zip(axes, ('measuring', 'highest')):
        for label in DESIGNS:
            ns, mean, low, high = [], [], [], []
            for n in c['counts']:
                cell = c['cells'][f'{label} | {n}']
                if plane in cell:
                    ns.append(n)
                    mean.append(cell[plane]['mean'])
                    low.append(cell[plane]['min'])
                    high.append(cell[plane]['max'])
            line, = ax.plot(ns, mean, 'o-', label=f'{label} (mean)')
            ax.fill_between(ns, low, high, color=line.get_color(), alpha=0.2)
        paper = PAPER['fifty_highest' if plane == 'highest' else 'fifty_measuring']
        ax.errorbar([50], [paper[0]], yerr=[paper[1]], fmt='ks', capsize=4, label='paper, 50')
        ax.set_xscale('log')
        ax.set_yscale('log')
        ax.set_xlabel('records (poses)')
        ax.set_title(f'{plane} plane')
    axes[0].set_ylabel('grid max focus error (mm)')
    axes[1].legend(fontsize=8)
    fig.suptitle('(c) error against the number of records, 0.2 mm (paper Fig 12); '
                 'band: min-max over repeats', y=1.03)
    return _save(fig, directory, 'c_records.png')


def _plot_fifty(study, directory):
    cells = study['d']['cells']
    labels = ['paper'] + list(cells)
    fig, ax = figure(figsize=(10, 3.8))
    x = np.arange(len(labels))
    for offset, plane, paper in ((-0.2, 'measuring', PAPER['fifty_measuring']),
                                 (0.2, 'highest', PAPER['fifty_highest'])):
        means = [paper[0]] + [cells[k][plane]['mean'] if plane in cells[k] else np.nan
                              for k in cells]
        stds = [paper[1]] + [cells[k][plane]['std'] if plane in cells[k] else np.nan
                             for k in cells]
        ax.bar(x + offset, means, width=0.38, yerr=stds, capsize=3, label=f'{plane} plane')
    ax.axhline(0.15, color='k', ls=':', label='target 0.15 mm')
    ax.set_xticks(x, [lab.replace(' | ', '\n') for lab in labels], fontsize=7)
    ax.set_ylabel('grid max focus error (mm)')
    ax.set_title('(d) 50 records, 0.2 mm: mean ± std over repeats')
    ax.legend(fontsize=8)
    return _save(fig, directory, 'd_fifty.png')
