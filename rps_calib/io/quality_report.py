"""Reports on the machine's quality: acceptance test and imperfection study (with plots).

:func:`write_acceptance_report` writes ``acceptance.md``, ``acceptance.json`` and
``acceptance.png`` for one or more acceptance tests (e.g. before and after calibration)
of :func:`rps_calib.calibration.quality.acceptance.simulate_acceptance`;
:func:`write_imperfection_study_report` writes ``imperfections.md``, ``.json`` and
``.png`` for :func:`rps_calib.calibration.studies.imperfection_study.run_imperfection_study`.
"""
import json
import os

import numpy as np

from rps_calib.io.plots import figure
from rps_calib.io.report import _save


def _label(pose):
    if pose['tilt_deg'] == 0.0:
        return 'centre'
    return f'{pose["tilt_deg"]:g}°/{pose["azimuth_deg"]:g}°'


def _true(pose, key):
    """A true figure of a pose (mm) as text; '—' without ground truth."""
    return '—' if pose['true'] is None else f'{pose["true"][key]:.3f}'


def write_acceptance_report(tests, directory, notes=()):
    """Write the report of acceptance tests ``{label: AcceptanceResult.to_dict()}``.

    Parameters
    ----------
    tests : dict
        Label (e.g. ``'before calibration'``) -> acceptance dict (mm).
    directory : str
        Created if missing.
    notes : sequence of str
        Lines put under the title (machine, qualification, model).

    Returns
    -------
    str
        Path of ``acceptance.md``.
    """
    os.makedirs(directory, exist_ok=True)
    lines = ['# Acceptance test (ISO 9283-style)', '']
    lines += [f'- {note}' for note in notes]
    lines += ['', 'AP: distance from the target to the barycentre of the attained foci; RP: '
              'l̄ + 3 S_l (ISO 9283). *Measured* includes the measuring chain (operator '
              'alignment, probe); *true* is the ground truth of the simulation. u(AP): '
              'standard uncertainty; RP_noise: what the measuring chain alone shows; '
              'RP_c: RP corrected for it. Verdicts: `pass` / `fail` / `inconclusive` '
              '(the measuring chain cannot decide). mm.', '']
    for label, test in tests.items():
        lines += [f'## {label}: {test["verdict"]}', '',
                  f'{test["cycles"]} cycles per pose, limit ±{test["limit_mm"]:g} mm, '
                  f'measurement σ (x, y, z) '
                  f'{", ".join(f"{v:.4f}" for v in test["measurement_noise_mm"])} mm '
                  f'(qualification {test["qualification_id"]}).', '',
                  '| plane | pose | AP meas | u(AP) | AP true | RP meas | RP_noise | RP_c '
                  '| RP true | verdict | true verdict |',
                  '|---|---|---|---|---|---|---|---|---|---|---|']
        for p in test['poses']:
            lines.append(
                f'| {p["plane_z"]:g} | {_label(p)} | {p["measured"]["ap"]:.3f} | '
                f'{p["u_ap"]:.3f} | {_true(p, "ap")} | {p["measured"]["rp"]:.3f} | '
                f'{p["rp_noise"]:.3f} | {p["rp_corrected"]:.3f} | {_true(p, "rp")} | '
                f'{p["verdict"]} | {p["true_verdict"] or "—"} |')
        lines.append('')
        found = test.get('findings') or {}
        lines += [f'- {found[k]}' for k in ('proven', 'unresolved', 'true') if found.get(k)]
        lines.append('')
    lines += ['![AP and RP per pose](acceptance.png)', '']
    _plot(tests, directory)
    return _write(directory, 'acceptance', tests, lines, indent=2)


def _write(directory, name, data, lines, indent):
    """Write ``name``.json (``data``) and ``name``.md (``lines``); return the markdown path."""
    with open(os.path.join(directory, f'{name}.json'), 'w', encoding='utf-8') as stream:
        json.dump(data, stream, indent=indent)
    path = os.path.join(directory, f'{name}.md')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines))
    return path


def _plot(tests, directory):
    fig, axes = figure(len(tests), 1, figsize=(11, 3.2 * len(tests)), squeeze=False)
    for ax, (label, test) in zip(axes[:, 0], tests.items()):
        poses = test['poses']
        x = np.arange(len(poses))
        width = 0.2
        ap = [p['measured']['ap'] for p in poses]
        ax.bar(x - 1.5 * width, ap, width, yerr=[2 * p['u_ap'] for p in poses],
               label='AP measured (±2u)', color='tab:blue')
        truth = poses[0]['true'] is not None
        if truth:
            ax.bar(x - 0.5 * width, [p['true']['ap'] for p in poses], width,
                   label='AP true', color='lightsteelblue')
        ax.bar(x + 0.5 * width, [p['measured']['rp'] for p in poses], width,
               label='RP measured', color='tab:orange')
        if truth:
            ax.bar(x + 1.5 * width, [p['true']['rp'] for p in poses], width,
                   label='RP true', color='navajowhite')
        ax.plot(x, [p['rp_noise'] for p in poses], 'k_', markersize=14,
                label='RP of the measuring chain alone')
        ax.axhline(test['limit_mm'], color='red', linestyle='--', linewidth=1,
                   label=f'limit {test["limit_mm"]:g} mm')
        ax.set_xticks(x, [f'{p["plane_z"]:g}\n{_label(p)}' for p in poses], fontsize=7)
        ax.set_ylabel('mm')
        top = max(max(ap), test['limit_mm'] * 1.6)
        ax.set_ylim(0, min(top * 1.1, 3.0))
        # The verdict's full line (shown, not shown, what would decide) is in the report.
        ax.set_title(f'{label}: {test["verdict"].upper()}', fontsize=9)
    axes[0, 0].legend(fontsize=7, ncol=3, loc='upper right')
    fig.tight_layout()
    return _save(fig, directory, 'acceptance.png')


def write_imperfection_study_report(study, directory):
    """Write the imperfection study's table, targets and plot; returns the markdown path."""
    os.makedirs(directory, exist_ok=True)
    t = study['targets']
    lines = ['# Calibrated accuracy against imperfection level', '',
             f'{study["config"]["repeats"]} random machines per cell (the same in every '
             f'cell), {study["poses"]} I-optimal poses on {study["planes"]} mm, alignment '
             f'noise {study["alignment_noise_mm"]} mm, qualification of 10 repeats, '
             'weights from it. Grid max: docs/model.md score over both planes, mm (mean / '
             'worst over machines). 21: the 21-parameter model; 24: with 3 leg scale '
             'factors; targeted: one scale factor (the best single leg) where the adequacy '
             'check finds a leg scale pattern; '
             'auto: 24 where the adequacy check says it helps; selected: the factors the '
             'adequacy check adds one at a time while they help (the product\'s extended '
             'model; mean number of factors in brackets). Effect: paired increase '
             'of the 21-model grid max over the clean machine.', '',
             '| cell | grid max 21 | grid max 24 | targeted | auto | selected | effect '
             '| flagged | flagged when effect > 0.1 | leg named right | targeted leg right '
             '| ratio |',
             '|---|---|---|---|---|---|---|---|---|---|---|---|']
    for label, c in study['cells'].items():
        when = c['flagged_when_matters']
        lines.append(
            f'| {label} | {c["grid21"]["mean"]:.3f} / {c["grid21"]["max"]:.3f} | '
            f'{c["grid24"]["mean"]:.3f} / {c["grid24"]["max"]:.3f} | '
            f'{c["grid_targeted"]["mean"]:.3f} / {c["grid_targeted"]["max"]:.3f} | '
            f'{c["grid_auto"]["mean"]:.3f} / {c["grid_auto"]["max"]:.3f} | '
            f'{c["grid_selected"]["mean"]:.3f} / {c["grid_selected"]["max"]:.3f} '
            f'({c["selected_factors"]["mean"]:.2f}) | '
            f'{c["effect"]["mean"]:+.3f} | {100 * c["flagged_rate"]:.0f} % | '
            + (f'{100 * when:.0f} % of {c["campaigns_mattering"]}' if when is not None
               else '—')
            + f' | {100 * c["named_right_rate"]:.0f} % | '
            f'{100 * c["targeted_leg_right_rate"]:.0f} % | {c["ratio"]["mean"]:.2f} |')
    lines += ['', '## Targets', '',
              f'- realistic machine <= 0.2 mm max: worst {t["realistic_worst_mm"]:.3f}, '
              f'mean {t["realistic_mean_mm"]:.3f} mm: '
              f'{"met" if t["realistic_met"] else "MISSED"}',
              f'- cells whose mean effect > 0.1 mm flagged >= 90 %: {t["detection_cells"]}: '
              f'{"met" if t["detection_met"] else "MISSED"}; per campaign with an effect '
              f'> 0.1 mm: {t["detection_per_campaign"]}',
              f'- clean machine flagged <= 5 %: {100 * t["clean_flagged_rate"]:.0f} %: '
              f'{"met" if t["clean_met"] else "MISSED"}',
              f'- extended model, 2000 ppm within 1.2x of clean: '
              f'{t["extended_2000_over_clean"]:.2f}x '
              f'({"met" if t["extended_met"] else "MISSED"}); targeted extension '
              f'{t["targeted_2000_over_clean"]:.2f}x '
              f'({"met" if t["targeted_met"] else "MISSED"}); selected extension (the '
              f'product\'s) {t["selected_2000_over_clean"]:.2f}x '
              f'({"met" if t["selected_met"] else "MISSED"}; on the clean machine '
              f'{t["selected_clean_over_clean"]:.2f}x)', '',
              '![accuracy and detection](imperfections.png)', '']
    _plot_study(study, directory)
    return _write(directory, 'imperfections', study, lines, indent=1)


def _plot_study(study, directory):
    cells = study['cells']
    labels = list(cells)
    fig, (left, right) = figure(1, 2, figsize=(12, 4))
    x = np.arange(len(labels))
    for offset, key, name in ((-0.25, 'grid21', '21 parameters'),
                              (0.0, 'grid24', '24 (leg scales)'),
                              (0.25, 'grid_targeted', 'targeted')):
        means = [cells[k][key]['mean'] for k in labels]
        worst = [cells[k][key]['max'] - cells[k][key]['mean'] for k in labels]
        left.bar(x + offset, means, 0.25, yerr=[np.zeros(len(labels)), worst], label=name,
                 capsize=2)
    left.set_yscale('log')
    left.set_xticks(x, labels, rotation=35, ha='right', fontsize=7)
    left.set_ylabel('calibrated grid max, mm (mean, bar to worst)')
    left.legend(fontsize=7)
    effect = [cells[k]['effect']['mean'] for k in labels]
    rate = [100 * cells[k]['flagged_rate'] for k in labels]
    right.scatter(effect, rate)
    for e, r, name in zip(effect, rate, labels):
        right.annotate(name, (e, r), fontsize=7, xytext=(3, 3), textcoords='offset points')
    right.axvline(MATTERS_MM, color='red', linestyle='--', linewidth=1)
    right.axhline(90, color='grey', linestyle=':', linewidth=1)
    right.set_xscale('symlog', linthresh=0.01)
    right.set_xlim(left=-0.002)
    right.set_xlabel('effect on the grid max (paired, mean), mm')
    right.set_ylabel('flagged by the adequacy check, %')
    fig.tight_layout()
    return _save(fig, directory, 'imperfections.png')


#: Effect that matters, mm (as the study's MATTERS).
MATTERS_MM = 0.1
