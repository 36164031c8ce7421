"""launch/rps_calib.launch.py: the same suite as ``rps-calib up``, installed by setup.py.

The ``launch`` / ``launch_ros`` packages are not among this checkout's wheels, so the
file is imported and built only where they exist; its structure is checked everywhere.
"""
import ast
import importlib.util
from pathlib import Path
import runpy
import sys

import pytest
import setuptools

from rps_calib.suite.process_group import SYSTEM_NODES

ROOT = Path(__file__).resolve().parents[1]
LAUNCH_FILE = ROOT / 'launch' / 'rps_calib.launch.py'


def _setup_kwargs(monkeypatch):
    captured = {}
    monkeypatch.setattr(setuptools, 'setup', lambda **kwargs: captured.update(kwargs))
    monkeypatch.chdir(ROOT)
    namespace = runpy.run_path(str(ROOT / 'setup.py'))
    return captured, namespace


def _node_calls(tree):
    """(executable, parameter names) of every ``node('<exe>', name=...)`` call."""
    calls = []
    for item in ast.walk(tree):
        if (isinstance(item, ast.Call) and isinstance(item.func, ast.Name)
                and item.func.id == 'node' and item.args
                and isinstance(item.args[0], ast.Constant)):
            calls.append((item.args[0].value, [k.arg for k in item.keywords]))
    return calls


def test_launch_file_starts_the_suite_of_rps_calib_up(monkeypatch):
    tree = ast.parse(LAUNCH_FILE.read_text(), filename=str(LAUNCH_FILE))
    calls = _node_calls(tree)
    assert [exe for exe, _ in calls] == list(SYSTEM_NODES)
    _, setup_namespace = _setup_kwargs(monkeypatch)
    assert set(SYSTEM_NODES) <= set(setup_namespace['NODES'])
    params = dict(calls)
    assert params['driver'] == ['machine_file', 'time_scale']
    assert params['controller'] == ['state_dir', 'key_file']
    assert params['kinematics'] == ['key_file']
    assert params['calibration'] == ['key_file']
    assert params['recorder'] == ['output_dir']


def test_setup_installs_the_launch_file(monkeypatch):
    kwargs, _ = _setup_kwargs(monkeypatch)
    installed = dict(kwargs['data_files'])
    assert 'launch/rps_calib.launch.py' in installed['share/rps_calib/launch']


def test_launch_file_builds_a_launch_description():
    # (A spec without origin is a namespace package, e.g. this checkout's launch/ folder.)
    missing = [name for name in ('launch', 'launch_ros')
               if getattr(importlib.util.find_spec(name), 'origin', None) is None]
    if missing:
        pytest.skip(f'{", ".join(missing)} not installed here (no ros2 launch wheels); '
                    'the file is checked structurally above')
    spec = importlib.util.spec_from_file_location('rps_calib_launch', LAUNCH_FILE)
    module = importlib.util.module_from_spec(spec)
    sys.modules.pop('rps_calib_launch', None)
    spec.loader.exec_module(module)
    from launch import LaunchDescription
    from launch_ros.actions import Node
    description = module.generate_launch_description()
    assert isinstance(description, LaunchDescription)
    nodes = [e for e in description.entities if isinstance(e, Node)]
    assert len(nodes) == len(SYSTEM_NODES)
    names = {a.name for a in description.get_launch_arguments()}
    assert {'machine_file', 'time_scale', 'namespace', 'state_dir', 'key_file',
            'bag_dir'} <= names
