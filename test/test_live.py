"""``rps-calib live ...`` against a running ``rps-calib up`` (one suite for the module).

The suite runs in namespace ``/live_ns`` on the module's leased domain; every verb runs as
its own ``rps-calib`` process (as a user runs it; Ctrl-C is a real SIGINT). Also here: the
one-align-server rule (a second ``operator_sim`` or ``rps-calib operator`` exits 1 naming
the first) and ``up --operator``.
"""
import json
import os
import signal
import subprocess

from click.testing import CliRunner
import node_harness
import pytest

from rps_calib import handoff
from rps_calib.cli import main as cli
from test_up import _Up

NS = 'live_ns'
MACHINE = node_harness.ROOT / 'config' / 'machine_demo.yaml'
RPS_CALIB = node_harness.BIN_DIR / 'rps-calib'
#: Longest run of one verb, s.
VERB_TIMEOUT = 240.0


@pytest.fixture(scope='module')
def harness(tmp_path_factory):
    with node_harness.Harness(tmp_path_factory.mktemp('live'), offset=79,
                              timeout=60.0) as h:
        yield h


@pytest.fixture(scope='module')
def suite(harness):
    """``rps-calib up --namespace live_ns``, ready (every node answers)."""
    up = _Up(harness, harness.tmp_dir, '--machine', str(MACHINE), '--time-scale', '50',
             '--namespace', NS)
    try:
        up.nodes()
        harness.wait_for(lambda: 'all nodes answer: ready' in up.text(), 'up: ready',
                         timeout=90.0)
        yield up
    finally:
        if up.process.poll() is None:
            os.kill(up.process.pid, signal.SIGINT)
        up.wait()


def _env(harness):
    env = dict(harness.env)
    env.pop('RPS_CALIB_HANDOFF_KEY', None)
    return env


def live(harness, *args, namespace=NS, timeout=VERB_TIMEOUT):
    """Run ``rps-calib live ARGS --namespace NS``; return the CompletedProcess."""
    return subprocess.run([str(RPS_CALIB), 'live', *args, '--namespace', namespace],
                          env=_env(harness), capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)


def live_json(harness, *args, expect=0):
    """Run a verb with ``--format json``; check its exit status; return its document."""
    done = live(harness, *args, '--format', 'json')
    assert done.returncode == expect, f'{done.returncode}\n{done.stdout}\n{done.stderr}'
    data = json.loads(done.stdout)
    assert data['exit_status'] == expect
    return data


def _key(harness):
    return str(harness.tmp_dir / 'state' / 'handoff.key')


@pytest.fixture(scope='module')
def campaign(harness, suite):
    """Campaign ``c12``: 12 random poses on both planes, measured through the CLI."""
    return live_json(harness, 'campaign', '--id', 'c12', '--poses', '12', '--seed', '4',
                     '--planes', '1015,1215')


# -- the suite not running, bad input (no DDS needed for the latter) --------------------------
def test_a_suite_not_running_exits_3_after_the_wait(harness):
    done = live(harness, 'status', '--wait', '1', namespace='nobody_here')
    assert done.returncode == 3, done.stderr
    assert ('/nobody_here/rps/controller/history did not appear within 1 s: is the suite '
            'running (rps-calib up --namespace /nobody_here)?') in done.stderr
    done = live(harness, 'history', '--wait', '1', '--format', 'json', namespace='nobody_here')
    assert done.returncode == 3
    assert json.loads(done.stdout)['exit_status'] == 3


@pytest.mark.parametrize('args, field', [
    (['campaign'], '--design'),
    (['campaign', '--resume'], '--resume'),
    (['campaign', '--poses', '3', '--id', 'a b'], '--id'),
    (['campaign', '--poses', '3', '--planes', '0'], '--planes'),
    (['acceptance', '--quick', '--cycles', '3'], '--cycles'),
    (['auto-calibrate'], '--target'),
])
def test_bad_input_exits_2_before_any_dds(args, field):
    result = CliRunner().invoke(cli, ['live', *args])
    assert result.exit_code == 2, result.output
    assert field in result.output


def test_apply_refuses_a_bad_file_and_a_missing_key(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('d1x: [1, 2]\n')
    result = CliRunner().invoke(cli, ['live', 'apply', str(bad)])
    assert result.exit_code == 2 and 'PARAMETERS' in result.output
    good = tmp_path / 'good.yaml'
    good.write_text('d1x: 0.1\n')
    result = CliRunner().invoke(cli, ['live', 'apply', str(good), '--key-file',
                                      str(tmp_path / 'none.key')])
    assert result.exit_code == 2 and '--key-file' in result.output


# -- status ------------------------------------------------------------------------------------
def test_status_names_the_nodes_the_operator_and_the_active_set(harness, suite):
    done = live(harness, 'status')
    assert done.returncode == 0, done.stderr
    assert f'suite in /{NS}: 6 of 6 nodes up' in done.stdout
    assert 'operator (align): operator_sim' in done.stdout
    assert 'active set: nominal (nominal)' in done.stdout
    data = live_json(harness, 'status')
    assert all(data['nodes'].values())
    assert data['align_servers'] == ['operator_sim']
    assert data['active_id'] == 'nominal'


# -- campaign: Ctrl-C keeps the records, --resume finishes it ----------------------------------
def test_ctrl_c_cancels_a_campaign_and_resume_finishes_it(harness, suite, tmp_path):
    err_path = tmp_path / 'campaign.err'
    with open(err_path, 'w') as err_file:
        process = subprocess.Popen(
            [str(RPS_CALIB), 'live', 'campaign', '--id', 'cut', '--poses', '20', '--seed', '2',
             '--planes', '1015', '--namespace', NS], env=_env(harness),
            stdout=subprocess.DEVNULL, stderr=err_file, stdin=subprocess.DEVNULL,
            start_new_session=True, preexec_fn=_default_sigint)
    try:
        harness.wait_for(lambda: _poses_done(process, err_path) >= 2, 'two poses measured',
                         timeout=120)
        os.kill(process.pid, signal.SIGINT)
        process.wait(60)
    finally:
        if process.poll() is None:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait(10)
    err = err_path.read_text()
    assert process.returncode == 130, err
    assert 'campaign cut: canceled (Ctrl-C)' in err
    assert ('the records made are kept in campaign cut; continue with rps-calib live '
            'campaign --id cut --resume') in err
    data = live_json(harness, 'campaign', '--id', 'cut', '--resume')
    assert data['campaign_id'] == 'cut' and data['code'] == 'SUCCESSFUL'
    assert data['missing_poses'] == [] and data['failed'] == []
    assert 1 <= data['records'] - 1 < 20, data    # a new home, then only the missing poses


def _default_sigint():
    """SIGINT as a terminal gives it: a test run from a background job inherits SIGINT
    ignored (the shell's rule for ``&``), and Python then installs no KeyboardInterrupt."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def _poses_done(process, err_path):
    """Poses done on the campaign's progress bar (standard error, one line per update:
    ``[###...] k/N status``)."""
    lines = [line for line in err_path.read_text().splitlines() if line.startswith('[')]
    if process.poll() is not None:
        raise AssertionError(f'campaign ended early:\n{err_path.read_text()}')
    return int(lines[-1].split(']')[1].split('/')[0]) if lines else 0


def test_a_campaign_prints_its_records_and_a_progress_bar(harness, suite):
    done = live(harness, 'campaign', '--id', 'small', '--poses', '2', '--seed', '1',
                '--planes', '1015')
    assert done.returncode == 0, done.stderr
    assert '2/2' in done.stderr and '[' in done.stderr
    assert 'campaign small: 3 records made (homes included), 0 poses still without one' \
        in done.stdout


# -- calibrate, apply, history, rollback -------------------------------------------------------
def test_calibrate_a_live_campaign_then_apply_history_and_rollback(harness, suite, campaign,
                                                                   tmp_path):
    assert campaign['code'] == 'SUCCESSFUL' and campaign['records'] >= 12
    out = tmp_path / 'c12.yaml'
    data = live_json(harness, 'calibrate', 'c12', '--out', str(out))
    assert data['applied'] is False and out.is_file()
    assert 0 < data['rms_residual_mm'] < 0.5
    assert [round(p['plane_mm']) for p in data['prediction']] == [1015, 1215]
    # The file's set, signed with the suite's key: the controller makes it active.
    applied = live_json(harness, 'apply', str(out), '--id', 'c12-set', '--key-file',
                        _key(harness))
    assert applied['active_id'] == 'c12-set'
    history = live_json(harness, 'history')
    assert history['active_id'] == 'c12-set'
    assert [r['id'] for r in history['sets']][-1] == 'c12-set'
    assert live(harness, 'history').stdout.splitlines()[-2].startswith('* ')
    # The same id again: the machine says no (exit 1) with the controller's reason.
    again = live(harness, 'apply', str(out), '--id', 'c12-set', '--key-file', _key(harness))
    assert again.returncode == 1 and 'already in the history' in again.stderr
    # Signed with another key: refused.
    other = tmp_path / 'other.key'
    handoff.ensure_key(other)
    forged = live(harness, 'apply', str(out), '--id', 'forged', '--key-file', str(other))
    assert forged.returncode == 1 and 'the controller refused forged' in forged.stderr
    back = live_json(harness, 'rollback', 'nominal', '--key-file', _key(harness))
    assert back['active_id'] == 'nominal'
    unknown = live(harness, 'rollback', 'no-such-set', '--key-file', _key(harness))
    assert unknown.returncode == 1 and 'no-such-set' in unknown.stderr


# -- qualify, acceptance, auto-calibrate -------------------------------------------------------
def test_qualify_then_acceptance(harness, suite, tmp_path):
    q = live_json(harness, 'qualify', '--repeats', '4', '--out', str(tmp_path / 'q.json'))
    assert q['repeats'] == 4 and q['alignment_noise_mm'] > 0
    assert json.loads((tmp_path / 'q.json').read_text())['qualification']['repeats'] == 4
    done = live(harness, 'acceptance', '--cycles', '2', '--planes', '1015', '--format', 'json')
    data = json.loads(done.stdout)
    assert data['verdict'] in ('pass', 'fail', 'inconclusive')
    assert done.returncode == (0 if data['verdict'] == 'pass' else 1), done.stderr
    assert len(data['poses']) == 5 and all(p['plane_mm'] == pytest.approx(1015)
                                           for p in data['poses'])


def test_auto_calibrate_to_an_easy_target(harness, suite):
    data = live_json(harness, 'auto-calibrate', '--target', '5', '--budget', '13',
                     '--batch', '1', '--planes', '1015,1215')
    assert data['proven'] is True and data['applied'] is False
    assert all(b['bound_mm'] <= 5 for b in data['predicted_bound'])


def test_a_goal_the_server_calls_invalid_exits_2(harness, suite):
    done = live(harness, 'qualify', '--plane', '900')
    assert done.returncode == 2, done.stderr
    assert 'INVALID_GOAL' in done.stdout


# -- one align server --------------------------------------------------------------------------
def test_a_second_operator_sim_refuses_to_start(harness, suite):
    process = harness.start('operator_sim', key='second_operator', watched=False,
                            ros_args=['-r', f'__ns:=/{NS}', '-r', '__node:=operator_two'],
                            machine_file=str(MACHINE))
    assert harness.wait_exit(process, 'the second operator_sim exits') == 1
    assert (f'/{NS}/rps/operator/align is already served by /{NS}/operator_sim'
            in process.output())


def test_the_console_refuses_to_start_beside_operator_sim(harness, suite):
    done = subprocess.run([str(RPS_CALIB), 'operator', '--namespace', NS], env=_env(harness),
                          capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)
    assert done.returncode == 1
    assert (f'rps-calib operator: /{NS}/rps/operator/align is already served by '
            f'/{NS}/operator_sim') in done.stderr


def test_up_operator_person_with_operator_sim_named_is_refused():
    result = CliRunner().invoke(cli, ['up', '--operator', 'person', '--nodes',
                                      'driver,operator_sim'])
    assert result.exit_code == 2
    assert '--nodes names operator_sim but --operator is person' in result.output


def test_the_progress_bar_counts_poses_measured_plane_by_plane(capsys):
    from types import SimpleNamespace
    from rps_calib.cli.progress_bar import ProgressBar
    bar = ProgressBar()
    # Plane 1015 (poses 0, 2), then plane 1215 (poses 1, 3): indices out of order.
    for index, status in ((0, 'homing on plane 1015 mm'), (0, 'pose 1/4'), (2, 'pose 3/4'),
                          (1, 'homing on plane 1215 mm'), (1, 'pose 2/4'), (3, 'pose 4/4')):
        bar.update(SimpleNamespace(pose_index=index, pose_count=4, status=status))
    bar.close(0)
    done = [line.split(']')[1].split()[0] for line in capsys.readouterr().err.splitlines()]
    assert done == ['0/4', '0/4', '1/4', '2/4', '2/4', '3/4', '4/4']
