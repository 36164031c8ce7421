"""The layers of the package, read from the source with ``ast`` (no module is imported).

- ``model/`` imports nothing of the rest of ``rps_calib``; ``calibration/`` only ``model/``;
  inside ``calibration/`` each concept imports only the ones before it (:data:`CONCEPTS`);
  the other library layers (``handoff/``, ``io/``, ``suite/``) nothing of ``nodes/``,
  ``cli/`` or ``demo/``.
- Only ``nodes/`` and ``demo/`` import ROS (rclpy, the interface packages).
- No function-local import of an ``rps_calib`` module, except one that defers a module
  which itself pulls in ROS or matplotlib (so that the CLI starts fast and its library
  commands, and the demo's replay mode, run without a ROS installation); the test works
  out which modules those are.
"""
import ast
import functools
import pathlib

import pytest

ROOT = pathlib.Path(__file__).resolve().parents[1]
PACKAGE = ROOT / 'rps_calib'

#: Subpackage -> the subpackages of ``rps_calib`` it may import (itself included).
ALLOWED = {
    'model': {'model'},
    'calibration': {'model', 'calibration'},
}
#: Concept of ``calibration/`` -> the concepts it may import (itself included), in order.
CONCEPTS = {
    'campaign': {'campaign'},
    'accuracy': {'campaign', 'accuracy'},
    'identification': {'campaign', 'accuracy', 'identification'},
    'quality': {'campaign', 'accuracy', 'identification', 'quality'},
    'planning': {'campaign', 'accuracy', 'identification', 'quality', 'planning'},
    'studies': {'campaign', 'accuracy', 'identification', 'quality', 'planning', 'studies'},
}
#: Subpackages no library layer imports.
APPLICATION = {'nodes', 'cli', 'demo'}
LIBRARY = ('model', 'calibration', 'handoff', 'io', 'suite')
#: Top-level packages that are ROS: rclpy and the message/service/action packages.
ROS = {'rclpy', 'rps_calib_msgs', 'std_msgs', 'std_srvs', 'geometry_msgs', 'sensor_msgs',
       'builtin_interfaces', 'rcl_interfaces', 'action_msgs', 'unique_identifier_msgs',
       'rosidl_runtime_py', 'rosidl_parser'}
#: Imports worth deferring to the function that needs them.
HEAVY = ROS | {'matplotlib'}
#: Where ROS may be imported.
ROS_LAYERS = {'nodes', 'demo'}


def _modules():
    """``{dotted name: path}`` of every module of the package."""
    out = {}
    for path in sorted(PACKAGE.rglob('*.py')):
        parts = path.relative_to(ROOT).with_suffix('').parts
        if parts[-1] == '__init__':
            parts = parts[:-1]
        out['.'.join(parts)] = path
    return out


MODULES = _modules()


def _imports(path):
    """(top-level, function-local) lists of ``(dotted name, line)`` imported by ``path``."""
    tree = ast.parse(path.read_text(), filename=str(path))
    local_nodes = set()
    for fn in ast.walk(tree):
        if isinstance(fn, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            local_nodes.update(id(n) for n in ast.walk(fn)
                               if isinstance(n, (ast.Import, ast.ImportFrom)))
    top, local = [], []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            names = [alias.name for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                pytest.fail(f'{path.relative_to(ROOT)}:{node.lineno}: relative import')
            # "from rps_calib.demo import client" imports the module rps_calib.demo.client.
            names = [f'{node.module}.{alias.name}'
                     if f'{node.module}.{alias.name}' in MODULES else node.module
                     for alias in node.names]
        else:
            continue
        (local if id(node) in local_nodes else top).extend((n, node.lineno) for n in names)
    return top, local


def _subpackage(module):
    """``'model'`` for ``rps_calib.model.kinematics``; None for ``rps_calib`` itself."""
    parts = module.split('.')
    return parts[1] if len(parts) > 1 and parts[0] == 'rps_calib' else None


def _own(name):
    """The package module that an import of ``name`` loads, or None if not ours."""
    while name and name not in MODULES:
        name = name.rpartition('.')[0]
    return name or None


@functools.lru_cache(maxsize=None)
def _heavy(module):
    """Heavy top-level packages that importing ``module`` loads, directly or through ours."""
    found = set()
    for name, _ in _imports(MODULES[module])[0]:
        own = _own(name)
        if own is None:
            if name.split('.')[0] in HEAVY:
                found.add(name.split('.')[0])
        elif own != module:
            found |= _heavy(own)
    return frozenset(found)


def _violations(check):
    out = []
    for module, path in MODULES.items():
        top, local = _imports(path)
        for name, line in top + local:
            problem = check(module, name)
            if problem:
                out.append(f'{path.relative_to(ROOT)}:{line}: imports {name}: {problem}')
    return out


def test_library_layers_import_only_the_layers_below():
    def check(module, name):
        layer, target = _subpackage(module), _subpackage(name)
        if target is None or name.split('.')[0] != 'rps_calib':
            return None
        if layer in ALLOWED and target not in ALLOWED[layer]:
            return f'{layer}/ may import only {sorted(ALLOWED[layer])}'
        if layer in LIBRARY and target in APPLICATION:
            return f'the library layer {layer}/ imports the application layer {target}/'
        return None

    assert _violations(check) == []


def _concept(module):
    """``'campaign'`` for ``rps_calib.calibration.campaign.noise``; else None."""
    parts = module.split('.')
    return parts[2] if len(parts) > 2 and parts[:2] == ['rps_calib', 'calibration'] else None


def test_calibration_concepts_import_only_the_concepts_before_them():
    assert {p.name for p in (PACKAGE / 'calibration').iterdir()
            if (p / '__init__.py').exists()} == set(CONCEPTS)

    def check(module, name):
        concept, target = _concept(module), _concept(_own(name) or '')
        if concept is None or target is None or target in CONCEPTS[concept]:
            return None
        return f'calibration/{concept}/ may import only {sorted(CONCEPTS[concept])}'

    assert _violations(check) == []


def test_only_nodes_and_demo_import_ros():
    def check(module, name):
        if name.split('.')[0] in ROS and _subpackage(module) not in ROS_LAYERS:
            return f'only {sorted(ROS_LAYERS)} import ROS'
        return None

    assert _violations(check) == []


def test_no_function_local_imports_of_the_package_except_deferred_heavy_ones():
    problems = []
    for module, path in MODULES.items():
        top, local = _imports(path)
        loaded_anyway = _heavy(module)
        for name, line in local:
            own = _own(name)
            if own is None:
                continue
            deferred = _heavy(own) - loaded_anyway
            if not deferred:
                problems.append(f'{path.relative_to(ROOT)}:{line}: function-local import of '
                                f'{name}, which loads nothing heavy: import it at the top')
    assert problems == []


def test_the_checks_see_what_they_check():
    """The reader finds the imports it must judge (so the tests above can fail)."""
    top, _ = _imports(MODULES['rps_calib.model.jacobians'])
    assert 'rps_calib.model.forward_kinematics' in [name for name, _ in top]
    assert 'rclpy' in _heavy('rps_calib.nodes.replay')
    assert 'matplotlib' in _heavy('rps_calib.io.report')
    assert not _heavy('rps_calib.calibration.identification.estimate')
    assert _subpackage('rps_calib.model.kinematics') == 'model'
    assert _concept('rps_calib.calibration.quality.acceptance') == 'quality'
    assert 'rps_calib.calibration.campaign.procedure' in [
        name for name, _ in _imports(MODULES['rps_calib.calibration.quality.acceptance'])[0]]
