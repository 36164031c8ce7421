"""Acceptance report: AP and RP per test pose, measured beside true, with a plot.

:func:`write_acceptance_report` writes ``acceptance.md``, ``acceptance.json`` and
``acceptance.png`` for one or more acceptance tests (e.g. before and after calibration)
of :func:`rps_calib.calibration.acceptance.simulate_acceptance`.
"""
import json
import os

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402

from rps_calib.io.report import _save  # noqa: E402


def _label(pose):
    if pose['tilt_deg'] == 0.0:
        return 'centre'
    return f'{pose["tilt_deg"]:g}°/{pose["azimuth_deg"]:g}°'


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
                f'{p["u_ap"]:.3f} | {p["true"]["ap"]:.3f} | {p["measured"]["rp"]:.3f} | '
                f'{p["rp_noise"]:.3f} | {p["rp_corrected"]:.3f} | {p["true"]["rp"]:.3f} | '
                f'{p["verdict"]} | {p["true_verdict"]} |')
        lines.append('')
    lines += ['![AP and RP per pose](acceptance.png)', '']
    _plot(tests, directory)
    with open(os.path.join(directory, 'acceptance.json'), 'w', encoding='utf-8') as stream:
        json.dump(tests, stream, indent=2)
    path = os.path.join(directory, 'acceptance.md')
    with open(path, 'w', encoding='utf-8') as stream:
        stream.write('\n'.join(lines))
    return path


def _plot(tests, directory):
    fig, axes = plt.subplots(len(tests), 1, figsize=(11, 3.2 * len(tests)), squeeze=False)
    for ax, (label, test) in zip(axes[:, 0], tests.items()):
        poses = test['poses']
        x = np.arange(len(poses))
        width = 0.2
        ap = [p['measured']['ap'] for p in poses]
        ax.bar(x - 1.5 * width, ap, width, yerr=[2 * p['u_ap'] for p in poses],
               label='AP measured (±2u)', color='tab:blue')
        ax.bar(x - 0.5 * width, [p['true']['ap'] for p in poses], width,
               label='AP true', color='lightsteelblue')
        ax.bar(x + 0.5 * width, [p['measured']['rp'] for p in poses], width,
               label='RP measured', color='tab:orange')
        ax.bar(x + 1.5 * width, [p['true']['rp'] for p in poses], width, label='RP true',
               color='navajowhite')
        ax.plot(x, [p['rp_noise'] for p in poses], 'k_', markersize=14,
                label='RP of the measuring chain alone')
        ax.axhline(test['limit_mm'], color='red', linestyle='--', linewidth=1,
                   label=f'limit {test["limit_mm"]:g} mm')
        ax.set_xticks(x, [f'{p["plane_z"]:g}\n{_label(p)}' for p in poses], fontsize=7)
        ax.set_ylabel('mm')
        top = max(max(ap), test['limit_mm'] * 1.6)
        ax.set_ylim(0, min(top * 1.1, 3.0))
        ax.set_title(f'{label}: {test["verdict"]}', fontsize=9)
    axes[0, 0].legend(fontsize=7, ncol=3, loc='upper right')
    fig.tight_layout()
    return _save(fig, directory, 'acceptance.png')
