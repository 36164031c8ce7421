"""Machine files of the simulated driver: format, defaults, random machines, checks."""
from pathlib import Path

import numpy as np
import pytest

from rps_calib.calibration.accuracy.evaluation import score_model
from rps_calib.io.machine_file import load_machine_file, Machine, machine_from_dict, random_machine
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import ParameterSet, TOLERANCES

CONFIG = Path(__file__).resolve().parents[1] / 'config'


@pytest.mark.parametrize('path', sorted(CONFIG.glob('machine_*.yaml')), ids=lambda p: p.name)
def test_shipped_machine_files_load(path):
    machine = load_machine_file(path)
    assert machine.source == str(path)
    assert machine.plane_height(1015.0) == 1015.0


def test_demo_machine_is_a_seeded_random_machine_within_the_tolerances():
    demo = load_machine_file(CONFIG / 'machine_demo.yaml')
    np.testing.assert_allclose(demo.parameters.values, random_machine(29).parameters.values,
                               rtol=0, atol=1e-12)
    assert np.all(np.abs(demo.parameters.values) <= TOLERANCES)
    worst = max(np.linalg.norm(s.vectors, axis=1).max()
                for s in score_model(demo.parameters, ParameterSet.nominal()))
    assert worst > 5.0        # the nominal model misses by millimetres on it
    assert demo.operator_noise == NoiseModel('gauss', 0.2)


def test_random_key_draws_from_the_seed():
    data = {'random': {'seed': 7, 'scale': 0.5}}
    a, b = machine_from_dict(data), machine_from_dict(data)
    assert a.parameters == b.parameters
    assert np.all(np.abs(a.parameters.values) <= 0.5 * TOLERANCES)
    assert a.noise_seed == 7
    assert machine_from_dict({'random': {'seed': 8}}).parameters != a.parameters


def test_defaults():
    machine = machine_from_dict({})
    assert machine.parameters == ParameterSet.nominal()
    assert machine.planes == ((1015.0, 1015.0), (1215.0, 1215.0))
    assert machine.leg_speed > 0 and machine.table_speed > 0
    assert machine.contact_tolerance < machine.probe_travel


def test_to_yaml_round_trips(tmp_path):
    machine = random_machine(3, leg_speed=4.0, planes=((1015.0, 1015.2),),
                             operator_noise=NoiseModel.parse('uniform:0.3'),
                             initial_table=(1.0, -2.0))
    machine.to_yaml(tmp_path / 'm.yaml', header='a test machine')
    text = (tmp_path / 'm.yaml').read_text()
    assert text.startswith('# a test machine\n')
    back = load_machine_file(tmp_path / 'm.yaml')
    np.testing.assert_allclose(back.parameters.values, machine.parameters.values, atol=1e-15)
    assert (back.leg_speed, back.planes, str(back.operator_noise), back.initial_table) == \
        (4.0, ((1015.0, 1015.2),), 'uniform:0.3', (1.0, -2.0))


def test_probe_contact_band():
    machine = Machine(ParameterSet.nominal(), planes=((1015.0, 1015.5),),
                      contact_tolerance=0.01, probe_travel=5.0)
    assert machine.plane_height(1015.0) == 1015.5
    assert not machine.contact(1015.48)
    assert machine.contact(1015.49) and machine.contact(1015.5) and machine.contact(1020.5)
    assert not machine.contact(1020.6)
    with pytest.raises(KeyError, match='no measuring plane with nominal height 1215'):
        machine.plane_height(1215.0)


@pytest.mark.parametrize('data, match', [
    ({'bogus': 1}, "unknown key 'bogus'"),
    ({'parameters': {'d9x': 1.0}}, "unknown key 'd9x'"),
    ({'geometry': {'base_raduis': 200.0}},
     r"geometry: unknown key 'base_raduis' \(known: base_radius, platform_radius, "),
    ({'parameters': {}, 'random': {'seed': 1}}, 'either parameters or random'),
    ({'random': {}}, 'seed is required'),
    ({'random': {'seed': -1}}, 'random.seed'),
    ({'speeds': {'leg': 0.0}}, 'speeds.leg: must be > 0'),
    ({'speeds': {'leg': 'fast'}}, 'speeds.leg: expected a number'),
    ({'planes': [{'nominal': 1015.0}, {'nominal': 1015.0}]}, 'must be distinct'),
    ({'planes': [{'nominal': 1015.0}, {'nominal': 1020.0}]}, 'closer than the probe band'),
    ({'planes': []}, 'at least one measuring plane'),
    ({'planes': [{'true': 1015.0}]}, 'nominal is required'),
    ({'probe': {'contact_tolerance': 5.0, 'travel': 1.0}}, 'must exceed the contact'),
    ({'initial': {'legs': [700.0, 800.0, 800.0]}}, 'initial legs'),
    ({'initial': {'legs': [800.0, 800.0]}}, 'list of 3 numbers'),
    ({'initial': {'table': [200.0, 0.0]}}, 'initial table'),
    ({'operator_noise': 'loud'}, 'noise'),
    ({'limits': {'stroke_min': 900.0, 'stroke_max': 800.0}}, 'stroke_min'),
    ({'noise_seed': 1.5}, 'noise_seed'),
])
def test_bad_machine_files_name_the_key(tmp_path, data, match):
    with pytest.raises(ValueError, match=match):
        machine_from_dict(data)


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('speeds: [1, 2\n')
    with pytest.raises(ValueError, match=f'machine file {path}: not valid YAML'):
        load_machine_file(path)
    path.write_text('probe: {travel: -1}\n')
    with pytest.raises(ValueError, match=f'machine file {path}: probe.travel'):
        load_machine_file(path)
