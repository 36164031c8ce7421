"""rps_calib.suite.process_group with plain Python child processes (no ROS)."""
import os
import signal
import subprocess
import sys

import pytest
import waiting

from rps_calib.suite.process_group import (CRASH_POLICY, find_executable, node_environment,
                                           NodeSpec, ProcessGroup, Restarts, SYSTEM_NODES)

#: A child that prints its environment, then runs until signalled (exit 0 on SIGINT).
SLEEPER = (
    'import os, signal, sys, time\n'
    'print("range", os.environ.get("ROS_AUTOMATIC_DISCOVERY_RANGE"), flush=True)\n'
    'print("domain", os.environ.get("ROS_DOMAIN_ID"), flush=True)\n'
    'print("log_dir", os.environ.get("ROS_LOG_DIR"), flush=True)\n'
    'signal.signal(signal.SIGINT, lambda *a: sys.exit(0))\n'
    'time.sleep(60)\n'
)
#: A child that ignores SIGINT and SIGTERM.
STUBBORN = (
    'import signal, time\n'
    'signal.signal(signal.SIGINT, signal.SIG_IGN)\n'
    'signal.signal(signal.SIGTERM, signal.SIG_IGN)\n'
    'print("ready", flush=True)\n'
    'time.sleep(60)\n'
)


def _spec(name, code, **env):
    return NodeSpec(name, (sys.executable, '-c', code), env=env)


def _wait_for_text(path, text, timeout=10.0):
    waiting.wait_for(lambda: path.exists() and text in path.read_text(), timeout,
                     f'{text!r} in {path}')


def _gone(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return False


def test_environment_defaults_to_localhost_and_passes_domain_through():
    env = node_environment({'ROS_DOMAIN_ID': '42', 'PATH': '/bin'})
    assert env['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'LOCALHOST'
    assert env['ROS_DOMAIN_ID'] == '42'
    assert env['PYTHONUNBUFFERED'] == '1'
    chosen = node_environment({'ROS_AUTOMATIC_DISCOVERY_RANGE': 'SUBNET'})
    assert chosen['ROS_AUTOMATIC_DISCOVERY_RANGE'] == 'SUBNET'
    assert 'ROS_DOMAIN_ID' not in chosen


def test_nodes_log_to_their_files_and_stop_on_sigint(tmp_path):
    group = ProcessGroup([_spec('a', SLEEPER), _spec('b', SLEEPER)], tmp_path / 'logs',
                         env={**os.environ, 'ROS_DOMAIN_ID': '17'}, stop_timeout=5.0)
    with group:
        nodes = group.start()
        for node in nodes:
            _wait_for_text(node.log_path, 'log_dir')
        assert group.poll() == []
    text = (tmp_path / 'logs' / 'a.log').read_text()
    assert 'domain 17' in text
    assert f'log_dir {tmp_path / "logs"}' in text
    assert all(node.returncode == 0 for node in nodes)
    assert all(_gone(node.pid) for node in nodes)


def test_stop_escalates_to_sigkill_for_a_node_ignoring_signals(tmp_path):
    group = ProcessGroup([_spec('stubborn', STUBBORN)], tmp_path, stop_timeout=0.5)
    node, = group.start()
    _wait_for_text(node.log_path, 'ready')
    outcome = group.stop()
    assert outcome == {'stubborn': (-signal.SIGKILL, 'SIGKILL')}
    assert _gone(node.pid)


def test_a_dying_node_is_reported_with_its_exit_status(tmp_path):
    group = ProcessGroup([_spec('ok', SLEEPER), _spec('bad', 'raise SystemExit(3)')], tmp_path,
                         stop_timeout=5.0)
    with group:
        group.start()
        dead = group.wait_any(timeout=10.0)
        assert [(n.name, n.returncode) for n in dead] == [('bad', 3)]
        outcome = group.stop()
    assert outcome['bad'] == (3, 'exited')
    assert outcome['ok'] == (0, 'SIGINT')


def test_bad_specs_are_refused(tmp_path):
    with pytest.raises(ValueError, match='duplicate names'):
        ProcessGroup([_spec('a', ''), _spec('a', '')], tmp_path)
    with pytest.raises(ValueError, match='no node'):
        ProcessGroup([], tmp_path)
    with pytest.raises(ValueError, match='stop_timeout'):
        ProcessGroup([_spec('a', '')], tmp_path, stop_timeout=0)


def test_find_executable_names_the_prefixes_searched(tmp_path):
    (tmp_path / 'lib' / 'rps_calib').mkdir(parents=True)
    exe = tmp_path / 'lib' / 'rps_calib' / 'driver'
    exe.write_text('#!/bin/sh\n')
    exe.chmod(0o755)
    env = {'AMENT_PREFIX_PATH': f'/nonexistent{os.pathsep}{tmp_path}'}
    assert find_executable('driver', env) == str(exe)
    with pytest.raises(FileNotFoundError, match='/nonexistent'):
        find_executable('controller', env)


@pytest.mark.skipif(not sys.platform.startswith('linux'), reason='PR_SET_PDEATHSIG is Linux')
def test_nodes_die_with_a_killed_supervisor(tmp_path):
    supervisor = (
        'import sys, time\n'
        'from rps_calib.suite.process_group import NodeSpec, ProcessGroup\n'
        f'spec = NodeSpec("a", (sys.executable, "-c", {SLEEPER!r}))\n'
        f'group = ProcessGroup([spec], {str(tmp_path)!r})\n'
        'node, = group.start()\n'
        'print(node.pid, flush=True)\n'
        'time.sleep(60)\n'
    )
    process = subprocess.Popen([sys.executable, '-c', supervisor], stdout=subprocess.PIPE,
                               text=True)
    try:
        pid = int(process.stdout.readline())
        _wait_for_text(tmp_path / 'a.log', 'log_dir')
        process.kill()
        process.wait(10)
        waiting.wait_for(lambda: _gone(pid), 10.0, f'the orphaned child {pid} exits')
    finally:
        process.kill()


def test_restarts_back_off_and_give_up_after_the_limit():
    restarts = Restarts(first=1.0, longest=5.0, limit=4, window=100.0)
    assert [restarts.delay('recorder', now=t) for t in (0, 1, 2, 3)] == [1.0, 2.0, 4.0, 5.0]
    assert restarts.delay('recorder', now=4) is None        # a fifth within the window
    assert restarts.delay('kinematics', now=4) == 1.0       # counted per node
    assert restarts.delay('recorder', now=200) == 1.0       # the window has passed


def test_the_suite_restarts_only_nodes_without_machine_state():
    assert CRASH_POLICY == {'driver': 'stop', 'operator_sim': 'stop', 'kinematics': 'restart',
                            'controller': 'stop', 'calibration': 'restart',
                            'recorder': 'restart'}
    assert set(CRASH_POLICY) == set(SYSTEM_NODES)


def test_a_dead_node_restarts_with_its_spec_and_log(tmp_path):
    with ProcessGroup([_spec('a', SLEEPER), _spec('b', SLEEPER)], tmp_path) as group:
        first, _ = group.start()
        _wait_for_text(tmp_path / 'a.log', 'range', 30.0)
        first.process.kill()
        first.process.wait(10)
        assert [n.name for n in group.poll()] == ['a'] and group.poll(ignore={'a'}) == []
        again = group.restart('a')
        assert again.pid != first.pid and group.poll() == []
        waiting.wait_for(lambda: (tmp_path / 'a.log').read_text().count('range') >= 2, 60.0,
                         'the restarted node writes its log')
        with pytest.raises(ValueError, match='still running'):
            group.restart('b')
