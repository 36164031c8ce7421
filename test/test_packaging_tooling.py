"""Set-up tooling: env.sh, the idempotent scripts/setup.sh and .ci/run's exit status."""
import os
import pathlib
import subprocess

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
VENV = ROOT / '.venv'
pypi_route = pytest.mark.skipif(not VENV.is_dir(), reason='no .venv: not the PyPI route')


def _source_env(script, **env):
    """Run ``script`` in bash after sourcing env.sh from another directory."""
    base = {k: v for k, v in os.environ.items() if k != 'ROS_AUTOMATIC_DISCOVERY_RANGE'}
    base.pop('RPS_CALIB_ROOT', None)
    run = subprocess.run(['bash', '-c', f'source {ROOT}/env.sh && {script}'],
                         cwd='/', env={**base, **env}, capture_output=True, text=True,
                         timeout=60)
    assert run.returncode == 0, run.stderr
    return run.stdout.strip()


def test_env_keeps_discovery_on_localhost_by_default():
    assert _source_env('echo $ROS_AUTOMATIC_DISCOVERY_RANGE') == 'LOCALHOST'


def test_env_respects_the_users_discovery_range():
    out = _source_env('echo $ROS_AUTOMATIC_DISCOVERY_RANGE',
                      ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET')
    assert out == 'SUBNET'


def test_env_puts_the_install_on_the_paths():
    prefixes = _source_env('echo $AMENT_PREFIX_PATH').split(':')
    assert str(ROOT / 'install' / 'rps_calib') in prefixes
    assert str(ROOT / 'install' / 'rps_calib_msgs') in prefixes
    out = _source_env('python -c "import rps_calib_msgs.msg, rps_calib; print(1)"')
    assert out == '1'


@pypi_route
def test_env_puts_the_venv_first_once():
    path = _source_env(f'source {ROOT}/env.sh && echo $PATH', PATH='/usr/bin:/bin').split(':')
    assert path[0] == str(VENV / 'bin')
    assert path.count(str(VENV / 'bin')) == 1
    assert str(VENV) in _source_env('echo $AMENT_PREFIX_PATH').split(':')


@pypi_route
def test_setup_second_run_skips_install():
    """After one set-up, the next skips pip and colcon (their stamps)."""
    for _ in range(2):
        run = subprocess.run([str(ROOT / 'scripts' / 'setup.sh')], capture_output=True,
                             text=True, timeout=1800)
        assert run.returncode == 0, run.stdout + run.stderr
    assert 'dependencies up to date' in run.stdout
    assert 'Installing collected packages' not in run.stdout
    assert 'build up to date' in run.stdout and 'packages finished' not in run.stdout


def _ci_run(pytest_args):
    env = dict(os.environ, PYTEST_ARGS=pytest_args)
    env.pop('MAKEFLAGS', None)
    env.pop('MAKELEVEL', None)
    return subprocess.run(['bash', str(ROOT / '.ci' / 'run')], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=1800)


def test_ci_run_fails_when_a_test_fails(tmp_path):
    (tmp_path / 'test_fails.py').write_text('def test_fails():\n    assert 1 == 2\n')
    run = _ci_run(str(tmp_path))
    assert run.returncode != 0
    assert '1 failed' in run.stdout


def test_ci_run_fails_when_no_tests_are_collected(tmp_path):
    run = _ci_run(str(tmp_path))  # an empty directory: pytest exits 5
    assert run.returncode != 0, run.stdout + run.stderr
    assert 'no tests ran' in run.stdout
