"""``rps-calib demo`` end to end at a small size: the node suite calibrates a simulated machine.

Runs the real command (which starts every node as its own process on a leased
ROS domain), then checks what it wrote: the before/after figures, the
activated parameter set, the recorded bag and the report. Also the offline
``--replay`` path on the sample bag, the non-zero exit when the target is
missed, and the refusal of a used ``--out`` before anything starts.
"""
import json
import os
from pathlib import Path
import signal
import subprocess
import sys

import node_harness
import pytest

from rps_calib.io.bag.campaign import read_measurements

ROOT = Path(__file__).resolve().parents[1]
#: Whole-run limit of one demo, s (a small live run takes about 30 s here).
DEMO_TIMEOUT = 300.0


def _run_demo(args, tmp_path, domain_id=None):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST')
    if domain_id is not None:
        env['ROS_DOMAIN_ID'] = str(domain_id)
    process = subprocess.Popen([sys.executable, '-m', 'rps_calib.cli', 'demo', *args],
                               cwd=ROOT, env=env, stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        out, err = process.communicate(timeout=DEMO_TIMEOUT)
    except subprocess.TimeoutExpired:
        process.send_signal(signal.SIGINT)   # the demo stops its nodes on SIGINT
        try:
            out, err = process.communicate(timeout=30.0)
        except subprocess.TimeoutExpired:
            process.kill()
            out, err = process.communicate()
        pytest.fail(f'demo did not finish within {DEMO_TIMEOUT} s\n{out}\n{err}')
    return process.returncode, out, err


@pytest.fixture(scope='module')
def live(tmp_path_factory):
    out_dir = tmp_path_factory.mktemp('demo') / 'report'
    lease = node_harness.DomainLease(offset=61)
    try:
        code, out, err = _run_demo(['--out', str(out_dir), '--auto-target', '0.5'],
                                   out_dir.parent, lease.domain_id)
    finally:
        lease.release()
    return code, out, err, out_dir


def test_live_demo_passes_and_gains_accuracy(live):
    code, out, err, out_dir = live
    assert code == 0, f'{out}\n{err}'
    summary = json.loads((out_dir / 'summary.json').read_text())
    table = {row['quantity']: row for row in summary['table']}
    for plane in (1015, 1215):
        row = table[f'true error max, plane {plane}']
        assert row['before'] > 1.0            # the nominal model misses by millimetres
        assert row['after'] < row['before'] / 5
        assert row['after'] <= summary['target_mm']
    # what the machine measured: the acceptance test's AP on its fixed poses
    accuracy = table['acceptance measured AP max, plane 1015']
    assert accuracy['before'] > 1.0 and accuracy['after'] < accuracy['before'] / 5
    assert not any(name.startswith('held-out') for name in table)   # no verification run
    assert 'verification before' not in summary['wall_time_s']
    assert summary['after_id'] != summary['before_id']
    assert 'demo PASSED' in out


def test_live_demo_writes_report_and_bag(live):
    _, _, err, out_dir = live
    for name in ('report.md', 'error_map.png', 'parameters.png'):
        assert (out_dir / name).stat().st_size > 0
    assert not (out_dir / 'residuals.png').exists()        # no verification campaign
    report = (out_dir / 'report.md').read_text()
    assert 'none (--verify-poses 0)' in report and '5 poses on plane(s) 1015 mm x 2' in report
    summary = json.loads((out_dir / 'summary.json').read_text())
    auto = summary['auto']
    assert auto['proven'] and auto['poses'] == auto['batches'][-1]['poses']
    records = read_measurements(summary['bag'], campaign_id=auto['campaign_id'])
    assert records.n_poses == auto['poses'] and len(records) == auto['records']
    assert records.n_homes == 2                 # one campaign: each plane homed once
    assert 'batch 0: 12 poses, predicted p50/p95' in err    # progress while it runs
    assert (out_dir / 'auto_calibration.png').stat().st_size > 0
    assert 'poses used' in (out_dir / 'report.md').read_text()
    acceptance = json.loads((out_dir / 'acceptance' / 'acceptance.json').read_text())
    before = acceptance['nominal model (before calibration)']
    after = acceptance['calibrated model (after calibration)']
    assert before['verdict'] == 'fail'
    assert all(p['true_verdict'] == 'pass' for p in after['poses'])
    assert (out_dir / 'acceptance' / 'acceptance.png').stat().st_size > 0


def test_replay_demo_on_the_sample_bag(tmp_path, sample_bag):
    code, out, err = _run_demo(['--replay', str(sample_bag), '--out', str(tmp_path)], tmp_path)
    assert code == 0, f'{out}\n{err}'
    summary = json.loads((tmp_path / 'summary.json').read_text())
    table = {row['quantity']: row for row in summary['table']}
    assert table['true error max, plane 1215']['after'] < (
        table['true error max, plane 1215']['before'] / 5)
    assert (tmp_path / 'report.md').is_file()


def test_replay_demo_fails_when_the_target_is_missed(tmp_path, sample_bag):
    code, out, err = _run_demo(['--replay', str(sample_bag), '--out', str(tmp_path),
                                '--target', '0.001'], tmp_path)
    assert code == 1, f'{out}\n{err}'
    assert 'demo FAILED' in out


def test_live_demo_refuses_a_used_out_dir_before_starting(tmp_path):
    (tmp_path / 'bags' / 'calibration').mkdir(parents=True)
    (tmp_path / 'bags' / 'calibration' / 'calibration_0.mcap').write_bytes(b'old')
    code, out, err = _run_demo(['--out', str(tmp_path)], tmp_path)
    assert code == 2, f'{out}\n{err}'
    assert '--out' in err and 'not an empty directory' in err
    assert sorted(p.name for p in tmp_path.iterdir()) == ['bags']     # nothing started


def test_live_demo_refuses_one_verification_pose(tmp_path):
    code, out, err = _run_demo(['--out', str(tmp_path / 'r'), '--verify-poses', '1'],
                               tmp_path)
    assert code == 2 and '--verify-poses' in err, f'{out}\n{err}'
    assert not (tmp_path / 'r').exists()


def test_live_demo_refuses_a_bad_machine_file_before_any_node_starts(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text((node_harness.ROOT / 'config' / 'machine_demo.yaml').read_text()
                   .replace('base_radius', 'base_raduis'))
    code, out, err = _run_demo(['--out', str(tmp_path / 'r'), '--machine', str(bad)],
                               tmp_path)
    assert code == 2, f'{out}\n{err}'
    assert "--machine: machine file" in err and "unknown key 'base_raduis'" in err
    assert 'Traceback' not in err
    assert not (tmp_path / 'r').exists()                               # nothing started


def test_ctrl_c_says_what_was_kept_and_how_to_rerun(tmp_path):
    out_dir = tmp_path / 'r'
    process = subprocess.Popen(
        [sys.executable, '-m', 'rps_calib.cli', 'demo', '--out', str(out_dir)], cwd=ROOT,
        env=dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE='LOCALHOST'),
        stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        seen = []
        while not seen or 'demo: auto calibration to' not in seen[-1]:
            seen.append(process.stderr.readline())
            assert seen[-1], ''.join(seen)                  # the demo ended before
        process.send_signal(signal.SIGINT)
        out, err = process.communicate(timeout=60.0)
    finally:
        if process.poll() is None:
            process.kill()
            process.communicate()
    assert process.returncode == 130, f'{out}\n{err}'
    assert 'Traceback' not in err and 'Aborted!' not in err, err
    assert (f'demo: interrupted (Ctrl-C); the nodes are stopped, no report was written. '
            f'Kept in {out_dir}: logs (the node logs), state') in err, err
    assert f'give a new --out, or remove {out_dir} first' in err
    assert not (out_dir / 'report.md').exists()
    logs = sorted(p.name for p in (out_dir / 'logs').iterdir())
    assert 'controller.log' in logs and not [n for n in logs if n.startswith('python_')]
