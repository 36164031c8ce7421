"""rps_calib.suite.names: relative interface names, namespaces, per-machine state (no DDS)."""
import ast
from pathlib import Path

import pytest

from rps_calib.suite import names

ROOT = Path(__file__).resolve().parents[1]
#: Modules that create the suite's publishers, subscriptions, services and actions.
NODE_MODULES = ('driver', 'controller', 'kinematics_server', 'calibration_server',
                'recorder', 'operator_sim', 'operator_console', 'machine_link')


def test_default_namespace_keeps_the_absolute_names():
    assert names.resolve(names.MEASUREMENTS) == '/rps/measurements'
    assert names.resolve(names.JOINT_STATES) == '/joint_states'
    assert names.resolve(names.DRIVER_MOVE, '') == '/rps/driver/move'
    assert names.resolve(names.COLLECT_MEASUREMENTS_STATUS, '/') == \
        '/rps/collect_measurements/_action/status'


@pytest.mark.parametrize('given, expected', [('hifu2', '/hifu2'), ('/hifu2', '/hifu2'),
                                             ('site_a/hifu_2', '/site_a/hifu_2'),
                                             (' ', '/'), ('/', '/')])
def test_namespaces_are_normalised(given, expected):
    assert names.normalize_namespace(given) == expected
    assert names.resolve(names.CALIBRATE, given) == expected.rstrip('/') + '/rps/calibrate'


@pytest.mark.parametrize('bad', ['2hifu', 'hifu-2', 'a//b', 'a/', '~/x', 'hifu 2', '{ns}'])
def test_bad_namespaces_are_refused_naming_the_field(bad):
    with pytest.raises(ValueError, match=r'--namespace: .* is not a ROS namespace'):
        names.normalize_namespace(bad, field='--namespace')


def test_state_is_separated_by_namespace(tmp_path):
    env = {'XDG_STATE_HOME': str(tmp_path)}
    assert names.state_root('/', env) == tmp_path / 'rps_calib'
    assert names.default_state_dir('', env) == tmp_path / 'rps_calib' / 'controller'
    assert names.default_key_file('/', env) == tmp_path / 'rps_calib' / 'handoff.key'
    hifu2 = tmp_path / 'rps_calib' / 'namespaces' / 'hifu2'
    assert names.state_root('hifu2', env) == hifu2
    assert names.default_state_dir('/hifu2', env) == hifu2 / 'controller'
    assert names.default_key_file('hifu2', env) == hifu2 / 'handoff.key'
    # An explicit key variable names one key for every machine.
    env['RPS_CALIB_HANDOFF_KEY'] = str(tmp_path / 'one.key')
    assert names.default_key_file('hifu2', env) == tmp_path / 'one.key'


def test_nodes_use_no_absolute_interface_name():
    """No string literal starting with '/rps' or '/joint_states' is left in the nodes."""
    for module in NODE_MODULES:
        path = ROOT / 'rps_calib' / 'nodes' / f'{module}.py'
        tree = ast.parse(path.read_text())
        docstrings = {id(n.body[0].value) for n in ast.walk(tree)
                      if isinstance(n, (ast.Module, ast.FunctionDef, ast.ClassDef))
                      and n.body and isinstance(n.body[0], ast.Expr)}
        literals = [n.value for n in ast.walk(tree) if isinstance(n, ast.Constant)
                    and isinstance(n.value, str) and id(n) not in docstrings]
        absolute = [s for s in literals if s.startswith(('/rps', '/joint_states'))]
        assert absolute == [], f'{path.name}: {absolute}'
