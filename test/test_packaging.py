"""Layout and install: the executables sit where ``ros2 run rps_calib <name>`` finds them.

``ros2 run`` (ros2cli, not available as a wheel) resolves ``<prefix>/lib/<package>/<name>``
with the package prefix from the ament index; the tests here do the same.
"""
import ast
import configparser
import importlib
import os
import pathlib
import subprocess

from ament_index_python.packages import get_package_prefix, get_package_share_directory
from catkin_pkg.package import parse_package
import pytest
import yaml

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = 'rps_calib'


def _setup_py_dict(name):
    """The literal dict assigned to ``name`` at the top level of setup.py."""
    tree = ast.parse((ROOT / 'setup.py').read_text())
    for node in tree.body:
        if isinstance(node, ast.Assign) and any(
                isinstance(t, ast.Name) and t.id == name for t in node.targets):
            return ast.literal_eval(node.value)
    raise AssertionError(f'setup.py has no top-level {name} = {{...}}')


NODES = _setup_py_dict('NODES')
SCRIPTS = _setup_py_dict('SCRIPTS')


def ros2_run_path(package, executable):
    """The file ``ros2 run <package> <executable>`` would start."""
    try:
        prefix = get_package_prefix(package)
    except LookupError as exc:
        pytest.fail(f'{package} not in the ament index ({exc}); source env.sh after '
                    f'`make setup`')
    return pathlib.Path(prefix, 'lib', package, executable)


def test_node_list_is_the_agreed_one():
    assert NODES == {
        'driver': 'rps_calib.nodes.driver:main',
        'kinematics': 'rps_calib.nodes.kinematics_server:main',
        'controller': 'rps_calib.nodes.controller:main',
        'calibration': 'rps_calib.nodes.calibration_server:main',
        'recorder': 'rps_calib.nodes.recorder:main',
        'replay': 'rps_calib.nodes.replay:main',
        'operator_sim': 'rps_calib.nodes.operator_sim:main',
    }
    assert SCRIPTS == {'rps-calib': 'rps_calib.cli:main'}


@pytest.mark.parametrize('name', sorted(NODES) + sorted(SCRIPTS))
def test_ros2_run_finds_the_executable(name):
    path = ros2_run_path(PACKAGE, name)
    assert path.is_file(), f'{path} missing: rebuild with `make build`'
    assert os.access(path, os.X_OK), f'{path} is not executable'


@pytest.mark.parametrize('name', sorted(NODES))
def test_node_answers_help(name):
    run = subprocess.run([str(ros2_run_path(PACKAGE, name)), '--help'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 0, run.stdout + run.stderr
    assert run.stdout.strip(), f'{name} --help printed nothing'


def test_cli_in_install_and_in_venv():
    installed = ros2_run_path(PACKAGE, 'rps-calib')
    shim = ROOT / '.venv' / 'bin' / 'rps-calib'
    commands = [[str(installed), '--help']]
    if (ROOT / '.venv').is_dir():  # the PyPI route; a real ROS install has no venv
        commands.append([str(shim), '--help'])
    for command in commands:
        run = subprocess.run(command, capture_output=True, text=True, timeout=60)
        assert run.returncode == 0, run.stdout + run.stderr
        assert 'Usage: rps-calib' in run.stdout


def test_package_metadata_agrees():
    package = parse_package(str(ROOT / 'package.xml'))
    assert package.name == PACKAGE
    assert package.get_build_type() == 'ament_python'
    tree = ast.parse((ROOT / 'setup.py').read_text())
    version = next(k.value.value for n in ast.walk(tree) if isinstance(n, ast.Call)
                   for k in n.keywords if k.arg == 'version')
    assert version == package.version
    assert 'rps_calib_msgs' in {d.name for d in package.exec_depends}
    assert (ROOT / 'resource' / PACKAGE).is_file()
    share = pathlib.Path(get_package_share_directory(PACKAGE))
    assert (share / 'package.xml').is_file()


def test_interface_package_metadata():
    package = parse_package(str(ROOT / 'msg_defs' / 'package.xml'))
    assert package.name == 'rps_calib_msgs'
    assert package.get_build_type() == 'ament_cmake'
    assert 'rosidl_interface_packages' in {g.name for g in package.member_of_groups}
    assert get_package_prefix('rps_calib_msgs')


def test_scripts_install_to_lib_package():
    config = configparser.ConfigParser()
    config.read(ROOT / 'setup.cfg')
    assert config['develop']['script_dir'] == '$base/lib/rps_calib'
    assert config['install']['install_scripts'] == '$base/lib/rps_calib'


def test_colcon_defaults_name_both_packages():
    defaults = yaml.safe_load((ROOT / 'colcon_defaults.yaml').read_text())
    assert set(defaults['build']['base-paths']) == {'.', 'msg_defs'}
    assert (ROOT / 'msg_defs' / 'package.xml').is_file()


def test_packages_carry_no_pypi_route():
    """The packages build on a real ROS install: no venv or wheel paths in them."""
    for name in ('package.xml', 'setup.py', 'setup.cfg', 'colcon_defaults.yaml',
                 'msg_defs/package.xml', 'msg_defs/CMakeLists.txt'):
        text = (ROOT / name).read_text()
        assert '.venv/' not in text, name
        assert str(ROOT) not in text, name


def test_every_cli_command_module_is_registered():
    """Each ``rps_calib/cli/*_cmds.py`` is imported by the CLI and all its commands exist."""
    import rps_calib.cli as cli

    cli_dir = ROOT / 'rps_calib' / 'cli'
    found = sorted(f'rps_calib.cli.{path.stem}' for path in cli_dir.glob('*_cmds.py'))
    assert sorted(cli._COMMAND_MODULES) == found
    for name in found:
        for command in importlib.import_module(name).COMMANDS:
            assert cli.main.commands.get(command.name) is command, (name, command.name)
