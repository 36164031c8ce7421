"""``rps-calib live ...``: drive a running suite (``rps-calib up``) over DDS.

A group of its own rather than ``--live`` flags on the offline commands: ``qualify``,
``calibrate`` and ``acceptance`` offline take a machine file, measurement files and
``--out`` that a live suite does not need, and one flag changing the meaning of half the
options reads badly. Every verb takes ``--namespace`` (the suite's), ``--wait`` (longest
wait for the suite's servers to appear, s) and ``--format text|json``.

Exit status (every verb): 0 done; 1 the machine said no (a goal rejected or failed, a
set refused, a target not proven, an acceptance not passed); 2 bad input (an option, a
file, a goal the server calls invalid); 3 the suite is not reachable within ``--wait``;
130 Ctrl-C (the running goal is canceled over DDS first; what was kept is said).

The ROS client (:mod:`rps_calib.demo.live`) is imported inside the commands: the CLI
starts fast and its offline commands work without ROS. Messages are SI; the options and
the output are mm and degrees.
"""
from contextlib import contextmanager
from datetime import datetime, timezone
import functools
import json
import math
from pathlib import Path
import re
import sys

import click
import numpy as np

from rps_calib.calibration.campaign.measurements import PoseDesign
from rps_calib.calibration.planning.design import METHODS, make_design
from rps_calib.cli.common import (echo_json, fail, FiniteFloatRange, FORCE_OPTION, OutputPath,
                                  parse_planes, SEED, staged_dir, staged_file)
from rps_calib.cli.progress_bar import ProgressBar
from rps_calib.handoff.parameter_store import atomic_write_text
from rps_calib import handoff
from rps_calib.model.parameters import ParameterSet
from rps_calib.model.units import M_PER_MM, MM_PER_M
from rps_calib.suite import names

#: Exit statuses (module docstring).
DONE, NO, BAD_INPUT, UNREACHABLE, INTERRUPTED = 0, 1, 2, 3, 130
#: What a canceled goal keeps, per verb.
KEPT = {
    'qualify': 'nothing is stored; the previous qualification stays',
    'calibrate': 'nothing is applied; the active set is unchanged',
    'acceptance': 'nothing is stored; the active set is unchanged',
}


def _options(command):
    """The options every live verb takes."""
    command = click.option('--format', 'fmt', type=click.Choice(['text', 'json']),
                           default='text', show_default=True,
                           help='text: a summary for a person; json: one JSON document '
                                '(mm, degrees).')(command)
    command = click.option('--wait', type=FiniteFloatRange(0.1, 600.0), default=10.0,
                           show_default=True, help='Longest wait for the suite to appear, '
                                                   's (then exit 3).')(command)
    return click.option('--namespace', default='/', show_default=True,
                        help='ROS namespace of the suite (rps-calib up --namespace).')(command)


class _Session:
    """What a verb's body gets: the client, the output format and the exit status."""

    def __init__(self, client, fmt):
        self.client, self.fmt, self.status = client, fmt, DONE

    def say(self, data, lines, status=DONE):
        """Print ``data`` as JSON or ``lines`` as text; set the exit status."""
        self.status = status
        if self.fmt == 'json':
            echo_json(dict(data, exit_status=status))
        else:
            for line in lines:
                click.echo(line)


@contextmanager
def _suite(namespace, wait, fmt, key=None):
    """A :class:`_Session` on the suite; maps its errors to the exit statuses."""
    try:
        namespace = names.normalize_namespace(namespace, field='--namespace')
    except ValueError as exc:
        fail(exc)
    from rps_calib.demo import client as demo_client
    from rps_calib.demo.client import DemoError
    from rps_calib.demo.live import Interrupted, LiveClient, Unreachable

    demo_client.init(sigint=False)
    client = LiveClient(namespace, wait, progress=lambda line: click.echo(line, err=True),
                        key=key)
    session = _Session(client, fmt)
    try:
        yield session
    except Interrupted as exc:
        _error(session, str(exc), INTERRUPTED, kept=getattr(exc, 'kept', ''))
    except KeyboardInterrupt:
        _error(session, 'Ctrl-C: stopped waiting (nothing sent, or a second Ctrl-C during '
                        'a cancel: rps-calib live status shows the suite)', INTERRUPTED)
    except Unreachable as exc:
        _error(session, str(exc), UNREACHABLE)
    except DemoError as exc:
        _error(session, str(exc), NO)
    finally:
        client.close()
        demo_client.shutdown()
    sys.exit(session.status)


def _error(session, message, status, kept=''):
    session.status = status
    click.echo(f'rps-calib live: {message}' + (f'; {kept}' if kept else ''), err=True)
    if session.fmt == 'json':
        echo_json({'error': message, 'kept': kept, 'exit_status': status})


def _interrupted(verb, kept):
    """Re-raise :class:`Interrupted` with what ``verb`` kept (``kept(result)`` -> text)."""
    def decorate(body):
        @functools.wraps(body)
        def wrapper(*args, **kwargs):
            from rps_calib.demo.live import Interrupted
            try:
                return body(*args, **kwargs)
            except Interrupted as exc:
                exc.kept = kept(exc.result) if callable(kept) else kept
                raise
        return wrapper
    return decorate


def _finish(session, kind, result, data, lines, informative=True):
    """Print a goal's outcome; the exit status from its error code (``outcome``).

    ``lines`` are shown after a failure only when ``informative`` (the result holds
    something: records made, a fit); the error line always."""
    from rps_calib.demo.live import outcome
    status, code = outcome(kind, result)
    data = dict(data, code=code, error=result.error_string)
    if status != DONE:
        lines = (list(lines) if informative else []) + [
            f'{kind}: {code}: {result.error_string}']
    session.say(data, lines, status)


def _succeeded(kind, result):
    from rps_calib.demo.live import outcome
    return outcome(kind, result)[0] == DONE


def _planes(text):
    """Plane heights of ``--planes``, mm; bad input names ``--planes``."""
    try:
        return parse_planes(text)
    except click.BadParameter as exc:
        fail(exc.message, '--planes')


def _mm(values):
    return [float(v) * MM_PER_M for v in values]


def _load_key(namespace, key_file):
    path = key_file or names.default_key_file(names.normalize_namespace(namespace))
    try:
        return handoff.load_key(path)
    except (handoff.KeyFileError, OSError) as exc:
        fail(exc, '--key-file')


_KEY_OPTION = click.option(
    '--key-file', type=click.Path(dir_okay=False), default=None,
    help="The hand-off key (the suite's; default $RPS_CALIB_HANDOFF_KEY, else the "
         "namespace's STATE_DIR/handoff.key as rps-calib up uses).")


@click.group('live')
def live():
    """Drive a running suite (rps-calib up): status, campaigns, calibration, hand-off.

    Exit status: 0 done, 1 the machine said no, 2 bad input, 3 suite not reachable within
    --wait, 130 Ctrl-C (the goal is canceled first; what was kept is said).
    """


# -- status and history -----------------------------------------------------------------------
@live.command('status')
@_options
def status(namespace, wait, fmt):
    """Nodes up, who serves the operator's align action, the active set and its age, the
    qualification, the last calibration, the driver's statistics."""
    with _suite(namespace, wait, fmt) as session:
        data = session.client.status()
        up = [n for n, ok in data['nodes'].items() if ok]
        down = [n for n, ok in data['nodes'].items() if not ok]
        lines = [f'suite in {data["namespace"]}: {len(up)} of {len(data["nodes"])} nodes '
                 f'up ({", ".join(up) or "none"})'
                 + (f'; not seen: {", ".join(down)}' if down else '')]
        if data['other_nodes']:
            lines.append(f'other nodes: {", ".join(data["other_nodes"])}')
        align = data['align_servers']
        lines.append('operator (align): ' + (
            'nobody serves it: start rps-calib operator, or up --operator sim' if not align
            else align[0] if len(align) == 1
            else f'{len(align)} servers ({", ".join(align)}): stop all but one'))
        active = data['active']
        lines.append('active set: ' + ('none received' if active is None else (
            f'{active["id"]} ({active["source"]}), {_age(active["age_s"])} old'
            + (f', predicted worst {active["predicted_max_error_mm"]:.3f} mm'
               if active['predicted_max_error_mm'] else ''))))
        last = data['last_calibration']
        lines.append(f'sets held: {data["sets"]}; last calibration: '
                     + ('none' if last is None else
                        f'{last["id"]} ({last["source"]}) at {_utc(last["created_ns"])}'))
        q = data['qualification']
        lines.append('qualification: ' + ('none (rps-calib live qualify)' if not q else
                                          _qualification_line(q)))
        lines.append('last acceptance test: not kept by the suite (rps-calib live '
                     'acceptance runs one)')
        if data['driver']:
            lines.append(f'driver: {_driver_line(data["driver"])}')
        session.say(data, lines)


def _age(s):
    return f'{s:.0f} s' if s < 120 else f'{s / 60:.0f} min' if s < 7200 else f'{s / 3600:.1f} h'


def _utc(ns):
    return datetime.fromtimestamp(ns / 1e9, timezone.utc).strftime('%Y-%m-%d %H:%M:%S UTC')


def _qualification_line(q):
    try:
        return (f'{q["id"]}: alignment σ {q["alignment_noise"]:.4f} mm, probe σ '
                f'{q["probe_repeatability"]:.4f} mm, {q["repeats"]} repeats')
    except (KeyError, TypeError, ValueError):
        return str(q)[:200]


def _driver_line(stats):
    return ', '.join(f'{k} {v}' for k, v in stats.items()
                     if not isinstance(v, (dict, list))) or str(stats)[:200]


@live.command('history')
@_options
def history(namespace, wait, fmt):
    """The parameter sets the controller holds, oldest first, the active one marked (the
    controller's history service; rollback ID reactivates one)."""
    with _suite(namespace, wait, fmt) as session:
        rows, active_id = session.client.history()
        lines = [f'{"*" if r["id"] == active_id else " "} {_utc(r["created_ns"])}  '
                 f'{r["id"]}  ({r["source"]})' for r in rows]
        lines.append(f'{len(rows)} sets; * active: {active_id}')
        session.say({'sets': rows, 'active_id': active_id}, lines)


# -- campaign ---------------------------------------------------------------------------------
_ID = re.compile(r'[A-Za-z0-9_.:-]{1,128}\Z')


@live.command('campaign')
@_options
@click.option('--id', 'campaign_id', default=None,
              help='Campaign id (default: campaign-<UTC time>); with --resume the stored '
                   'campaign to continue.')
@click.option('--resume', is_flag=True, help='Continue campaign --id: a new home, then only '
                                             'its poses without a record (plus any given).')
@click.option('--design', 'design_csv', type=click.Path(exists=True, dir_okay=False),
              default=None, help='Pose-design CSV (plane_z,tilt_deg,azimuth_deg: rps-calib '
                                 'design).')
@click.option('--poses', type=click.IntRange(1, 10000), default=None,
              help='Or: design this many poses (--method, --planes, --seed).')
@click.option('--method', type=click.Choice(METHODS), default='random', show_default=True)
@click.option('--planes', default='1015,1215', show_default=True,
              help='Comma-separated plane heights of a --poses design, mm.')
@click.option('--seed', type=SEED, default=None, help='Seed of a --poses random design.')
def campaign(namespace, wait, fmt, campaign_id, resume, design_csv, poses, method, planes,
             seed):
    """Measure a campaign (/rps/collect_measurements), a progress bar from its feedback.

    Exits 1 when some pose failed (PARTIAL; --resume measures the missing ones). Ctrl-C
    cancels: the records made are kept in the campaign, --resume continues it.
    """
    if design_csv and poses:
        fail('give --design or --poses, not both', '--design')
    if resume and not campaign_id:
        fail('--resume continues a stored campaign: give its --id', '--resume')
    if not resume and not (design_csv or poses):
        fail('give the poses: --design CSV or --poses N (or --id ID --resume)', '--design')
    if campaign_id is not None and not _ID.match(campaign_id):
        fail(f"{campaign_id!r} is not 1-128 letters, digits, '_', '.', ':', '-'", '--id')
    try:
        design = (PoseDesign.from_csv(design_csv) if design_csv else
                  make_design(poses, method, _planes(planes), np.random.default_rng(seed))
                  if poses else None)
    except (OSError, ValueError) as exc:
        fail(exc, '--design' if design_csv else '--poses')
    campaign_id = campaign_id or datetime.now(timezone.utc).strftime('campaign-%Y%m%dT%H%M%SZ')
    kept = (f'the records made are kept in campaign {campaign_id}; continue with rps-calib '
            f'live campaign --id {campaign_id} --resume')
    with _suite(namespace, wait, fmt) as session:
        bar = ProgressBar()
        result = _interrupted('campaign', kept)(session.client.run)(
            'campaign', feedback=bar.update, campaign_id=campaign_id, resume=resume,
            plane_z=None if design is None else [float(z) * M_PER_MM for z in design.plane_z],
            tilt=None if design is None else [float(t) for t in design.tilt],
            azimuth=None if design is None else [float(a) for a in design.azimuth])
        bar.close(len(result.missing_poses))
        failed = [{'pose': int(i), 'reason': r}
                  for i, r in zip(result.failed_poses, result.failure_reasons)]
        data = {'campaign_id': result.campaign_id, 'records': result.records,
                'missing_poses': list(result.missing_poses), 'failed': failed,
                'touch_resolution_mm': result.touch_resolution * MM_PER_M}
        lines = [f'campaign {result.campaign_id}: {result.records} records made '
                 f'(homes included), {len(result.missing_poses)} poses still without one']
        lines += [f'  pose {f["pose"]} failed: {f["reason"]}' for f in failed]
        if result.missing_poses:
            lines.append(f'  rps-calib live campaign --id {result.campaign_id} --resume '
                         'measures them')
        _finish(session, 'campaign', result, data, lines, bool(result.records))


# -- qualify, calibrate, auto-calibrate, acceptance ------------------------------------------
@live.command('qualify')
@_options
@click.option('--repeats', type=click.IntRange(4, 1000), default=None,
              help='Repeats of the pose (default: the action\'s, 10).')
@click.option('--plane', type=FiniteFloatRange(0.0, 10_000.0, min_open=True), default=None,
              help='Plane of the pose, mm (default 1015).')
@click.option('--tilt', type=FiniteFloatRange(0.0, 90.0), default=None,
              help='Tilt of the pose, deg (default 10).')
@click.option('--azimuth', type=FiniteFloatRange(-360.0, 360.0), default=None,
              help='Azimuth of the pose, deg (default 30).')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), default=None,
              help='Also write the qualification JSON here (calibrate --qualification).')
@FORCE_OPTION
def qualify(namespace, wait, fmt, repeats, plane, tilt, azimuth, output, force):
    """Qualify the measuring chain on the machine (/rps/qualify); the controller keeps it."""
    with _suite(namespace, wait, fmt) as session:
        result = _interrupted('qualify', KEPT['qualify'])(session.client.run)(
            'qualify', feedback=lambda fb: click.echo(f'  {fb.status}', err=True),
            repeats=repeats, plane_z=None if plane is None else plane * M_PER_MM,
            tilt=None if tilt is None else math.radians(tilt),
            azimuth=None if azimuth is None else math.radians(azimuth))
        data = {'qualification_id': result.qualification_id, 'repeats': result.repeats,
                'alignment_noise_mm': result.alignment_noise * MM_PER_M,
                'alignment_ci_mm': _mm(result.alignment_ci),
                'probe_repeatability_mm': result.probe_repeatability * MM_PER_M,
                'probe_ci_mm': _mm(result.probe_ci), 'reversal_mm': _mm(result.reversal),
                'z_weight': result.z_weight}
        lines = [f'qualification {result.qualification_id}: {result.repeats} repeats, '
                 f'alignment σ {data["alignment_noise_mm"]:.4f} mm '
                 f'[{data["alignment_ci_mm"][0]:.4f}, {data["alignment_ci_mm"][1]:.4f}], '
                 f'probe σ {data["probe_repeatability_mm"]:.4f} mm, reversal x/y '
                 f'{data["reversal_mm"][0]:+.4f}/{data["reversal_mm"][1]:+.4f} mm']
        if output and result.qualification_json:
            atomic_write_text(output, result.qualification_json)
            data['out'] = output
            lines.append(f'written to {output}')
        _finish(session, 'qualify', result, data, lines, informative=False)


def _prediction(result):
    return [{'plane_mm': z * MM_PER_M, 'p50_mm': a * MM_PER_M, 'p95_mm': b * MM_PER_M}
            for z, a, b in zip(result.planes, result.predicted_p50, result.predicted_p95)]


def _prediction_line(rows):
    return ', '.join(f'{r["plane_mm"]:g} mm: p50 {r["p50_mm"]:.3f} / p95 {r["p95_mm"]:.3f}'
                     for r in rows) or 'none'


def _write_set(result, output):
    """Write the result's identified set (YAML, mm/deg); return its path."""
    from rps_calib.demo.client import parameter_set_from_message
    with staged_file(output) as tmp:
        parameter_set_from_message(result.parameters).to_yaml(tmp)
    return output


@live.command('calibrate')
@_options
@click.argument('campaign_id')
@click.option('--apply', 'apply_', is_flag=True,
              help='Hand the identified set to the controller (signed) when the fit succeeds.')
@click.option('--robust', is_flag=True, help='Down-weight outlier records.')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), default=None,
              help='Write the identified set (YAML, mm/deg) here (rps-calib live apply takes '
                   'it).')
@FORCE_OPTION
def calibrate(namespace, wait, fmt, campaign_id, apply_, robust, output, force):
    """Identify the parameters from a campaign's live records (/rps/calibrate)."""
    with _suite(namespace, wait, fmt) as session:
        result = _interrupted('calibrate', KEPT['calibrate'])(session.client.run)(
            'calibrate', feedback=lambda fb: click.echo(
                f'  LM iteration {fb.iteration}: RMS residual '
                f'{fb.rms_residual * MM_PER_M:.4f} mm', err=True),
            campaign_id=campaign_id, robust=robust, apply=apply_)
        prediction = _prediction(result)
        data = {'campaign_id': campaign_id, 'set_id': result.parameters.id,
                'iterations': result.iterations,
                'rms_residual_mm': result.rms_residual * MM_PER_M,
                'max_residual_mm': result.max_residual * MM_PER_M,
                'condition_number': result.condition_number,
                'unidentifiable': list(result.unidentifiable),
                'rejected_records': list(result.rejected_records),
                'prediction': prediction, 'applied': apply_ and _succeeded('calibrate', result)}
        lines = [f'set {result.parameters.id or "(none)"} from campaign {campaign_id}: '
                 f'{result.iterations} iterations, RMS residual '
                 f'{data["rms_residual_mm"]:.4f} mm, predicted grid maximum '
                 f'{_prediction_line(prediction)} mm']
        if result.parameters.id and output:
            data['out'] = _write_set(result, output)
            lines.append(f'written to {output}')
        lines.append('applied: the controller made it active' if data['applied'] else
                     'not applied' + ('' if apply_ else ' (--apply hands it on)'))
        _finish(session, 'calibrate', result, data, lines, bool(result.parameters.id))


@live.command('auto-calibrate')
@_options
@click.option('--target', 'target_mm', required=True,
              type=FiniteFloatRange(0.0, 1000.0, min_open=True),
              help='Required grid maximum focus error on every plane, mm.')
@click.option('--confidence', type=FiniteFloatRange(0.5, 1.0, min_open=True, max_open=True),
              default=None, help='Probability of the proof (default 0.95).')
@click.option('--planes', default=None, help='Comma-separated planes, mm (default '
                                             '1015,1215).')
@click.option('--budget', type=click.IntRange(0, 100000), default=0,
              help='Most pose records (0: the node\'s, 100).')
@click.option('--batch', type=click.IntRange(0, 1000), default=0,
              help='Poses per batch (0: the node\'s, 5).')
@click.option('--apply', 'apply_', is_flag=True,
              help='Hand the set to the controller when the target is proven.')
@click.option('--out', 'output', type=OutputPath(dir_okay=False), default=None,
              help='Write the last identified set (YAML, mm/deg) here.')
@FORCE_OPTION
def auto_calibrate(namespace, wait, fmt, target_mm, confidence, planes, budget, batch,
                   apply_, output, force):
    """Measure in batches until the target is proven (/rps/auto_calibrate).

    Exits 1 when the budget is spent without proof. Ctrl-C cancels between batches:
    every record is kept in its campaign, nothing is applied.
    """
    plane_list = None if planes is None else [z * M_PER_MM for z in _planes(planes)]

    def feedback(fb):
        bound = ', '.join(f'{z * MM_PER_M:g} mm {b * MM_PER_M:.3f}'
                          for z, b in zip(fb.planes, fb.predicted_bound))
        click.echo(f'  batch {fb.batch}: {fb.poses} poses, predicted bound {bound} mm'
                   + (' -> proven' if fb.proven else ''), err=True)

    with _suite(namespace, wait, fmt) as session:
        result = _interrupted('auto-calibrate', 'every record is kept in its campaign; '
                              'nothing is applied')(session.client.run)(
            'auto-calibrate', feedback=feedback, target=target_mm * M_PER_MM,
            confidence=confidence, planes=plane_list, pose_budget=budget, batch_size=batch,
            apply=apply_)
        bound = [{'plane_mm': z * MM_PER_M, 'bound_mm': b * MM_PER_M}
                 for z, b in zip(result.planes, result.predicted_bound)]
        data = {'target_mm': target_mm, 'proven': result.proven,
                'campaign_id': result.campaign_id, 'poses': result.poses,
                'records': result.records, 'set_id': result.parameters.id,
                'predicted_bound': bound, 'prediction': _prediction(result),
                'rms_residual_mm': result.rms_residual * MM_PER_M,
                'applied': apply_ and _succeeded('auto-calibrate', result)}
        lines = [f'target {target_mm:g} mm ' + ('proven' if result.proven else 'not proven')
                 + f' with {result.poses} poses (campaign {result.campaign_id}): bound '
                 + ', '.join(f'{b["plane_mm"]:g} mm {b["bound_mm"]:.3f} mm' for b in bound),
                 'applied: the controller made it active' if data['applied'] else
                 'not applied' + ('' if apply_ else ' (--apply hands a proven set on)')]
        if result.parameters.id and output:
            data['out'] = _write_set(result, output)
            lines.append(f'set {result.parameters.id} written to {output}')
        _finish(session, 'auto-calibrate', result, data, lines, bool(result.poses))


@live.command('acceptance')
@_options
@click.option('--planes', default=None, help='Comma-separated planes to test, mm (default: '
                                             'the measuring and the highest).')
@click.option('--cycles', type=click.IntRange(2, 1000), default=None,
              help='Cycles per pose (default 30, ISO 9283).')
@click.option('--quick', is_flag=True, help='5 cycles per pose.')
@click.option('--limit', type=FiniteFloatRange(0.0, 100.0, min_open=True), default=0.5,
              show_default=True, help='Requirement: attained focus within this, mm.')
@click.option('--out', 'output', type=OutputPath(file_okay=False), default=None,
              help='Write acceptance.md, acceptance.json and acceptance.png here.')
@FORCE_OPTION
def acceptance(namespace, wait, fmt, planes, cycles, quick, limit, output, force):
    """ISO 9283-style acceptance test of the active set (/rps/acceptance_test).

    Exits 0 on pass, 1 on fail or inconclusive (and when no qualification exists yet).
    """
    if quick and cycles is not None:
        fail('give --cycles or --quick (5 cycles), not both', '--cycles')
    plane_list = None if planes is None else [z * M_PER_MM for z in _planes(planes)]
    with _suite(namespace, wait, fmt) as session:
        result = _interrupted('acceptance', KEPT['acceptance'])(session.client.run)(
            'acceptance', feedback=lambda fb: click.echo(
                f'  {fb.cycle + 1}/{fb.cycle_count}: {fb.status}', err=True),
            plane_z=plane_list, cycles=cycles, quick=quick, limit=limit * M_PER_MM)
        poses = [{'plane_mm': z * MM_PER_M, 'tilt_deg': math.degrees(t),
                  'azimuth_deg': math.degrees(a), 'ap_mm': ap * MM_PER_M,
                  'u_ap_mm': u * MM_PER_M, 'rp_mm': rp * MM_PER_M, 'verdict': v}
                 for z, t, a, ap, u, rp, v in zip(result.plane_z, result.tilt, result.azimuth,
                                                  result.ap, result.u_ap, result.rp,
                                                  result.pose_verdicts)]
        data = {'verdict': result.verdict, 'summary': result.summary,
                'parameter_set_id': result.parameter_set_id,
                'qualification_id': result.qualification_id, 'cycles': result.cycles,
                'poses': poses}
        lines = [f'acceptance of {result.parameter_set_id}: {result.verdict.upper() or "-"}'
                 f' ({result.cycles} cycles per pose, limit {limit:g} mm)', result.summary]
        lines += [f'  {p["plane_mm"]:g} mm tilt {p["tilt_deg"]:4.1f} az {p["azimuth_deg"]:5.1f}'
                  f': AP {p["ap_mm"]:.3f} ± {p["u_ap_mm"]:.3f} mm, RP {p["rp_mm"]:.3f} mm, '
                  f'{p["verdict"]}' for p in poses]
        if output and result.report_json:
            from rps_calib.io.quality_report import write_acceptance_report
            with staged_dir(output) as tmp:
                data['report'] = tmp.moved(write_acceptance_report(
                    {f'active set {result.parameter_set_id}': json.loads(result.report_json)},
                    tmp.path, [f'live suite {session.client.get_namespace()}, qualification '
                               f'{result.qualification_id}']))
            lines.append(f'report: {data["report"]}')
        _finish(session, 'acceptance', result, data, lines, bool(result.verdict))
        if session.status == DONE and result.verdict != 'pass':
            session.status = NO


# -- the hand-off ---------------------------------------------------------------------------
@live.command('apply')
@_options
@click.argument('parameters', type=click.Path(exists=True, dir_okay=False))
@click.option('--id', 'set_id', default=None,
              help='Id of the new set (default: <file stem>-<UTC time>); it must be new.')
@_KEY_OPTION
def apply(namespace, wait, fmt, parameters, set_id, key_file):
    """Hand a parameter-set file (YAML, mm/deg: calibrate --out) to the controller, signed
    with the hand-off key like the calibration server's; it validates and activates it."""
    try:
        params = ParameterSet.from_yaml(parameters)
    except (OSError, ValueError) as exc:
        fail(exc, 'PARAMETERS')
    stem = re.sub(r'[^A-Za-z0-9_.:-]', '_', Path(parameters).stem)[:100]
    set_id = set_id or f'{stem}-{datetime.now(timezone.utc).strftime("%Y%m%dT%H%M%SZ")}'
    if not _ID.match(set_id):
        fail(f"{set_id!r} is not 1-128 letters, digits, '_', '.', ':', '-'", '--id')
    key = _load_key(namespace, key_file)
    with _suite(namespace, wait, fmt) as session:
        active = session.client.apply(params, set_id, f'file {parameters}', key)
        session.say({'set_id': set_id, 'active_id': active},
                    [f'the controller accepted {set_id}: active set {active}'])


@live.command('rollback')
@_options
@click.argument('set_id')
@_KEY_OPTION
def rollback(namespace, wait, fmt, set_id, key_file):
    """Make set SET_ID of the controller's history active again (signed request)."""
    key = _load_key(namespace, key_file)
    with _suite(namespace, wait, fmt) as session:
        active = session.client.rollback(set_id, key)
        session.say({'set_id': set_id, 'active_id': active},
                    [f'rolled back: active set {active}'])


COMMANDS = [live]
