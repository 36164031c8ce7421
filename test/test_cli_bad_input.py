"""Bad input to the offline commands: exit 2, the field and its limit, no traceback.

Found by the QA pass over main after issues 10, 11, 13, 14 and 15: seeds < 0 and NaN in
float ranges slipped past click, unwritable output folders and unbounded noise scales
raised tracebacks, ``1e-3`` in a YAML file was refused as text, a tampered qualification
file was used, and the default machine file was looked up in the working directory.
"""
import copy
import json

from click.testing import CliRunner
import pytest

from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.quality.qualification import Qualification
from rps_calib.cli import main
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.parameters import load_yaml, ParameterSet


def run(*args):
    return CliRunner().invoke(main, [str(a) for a in args])


def assert_bad(result, *texts):
    assert result.exit_code == 2, result.output
    assert result.exception is None or isinstance(result.exception, SystemExit), \
        result.exception
    for text in texts:
        assert text in result.output, result.output


@pytest.fixture(scope='module')
def qualification_file(tmp_path_factory, repo_root):
    path = tmp_path_factory.mktemp('q') / 'q.json'
    result = run('qualify', '--machine', repo_root / 'config' / 'machine_realistic.yaml',
                 '--repeats', 6, '--out', path)
    assert result.exit_code == 0, result.output
    return path


@pytest.fixture(scope='module')
def measurements(tmp_path_factory):
    folder = tmp_path_factory.mktemp('m')
    assert run('design', '--poses', 30, '--method', 'doptimal', '--planes', '1015,1215',
               '--seed', 1, '--out', folder / 'poses.csv').exit_code == 0
    result = run('simulate', '--random-machine', 7, '--poses', folder / 'poses.csv',
                 '--seed', 1, '--out', folder / 'm.csv')
    assert result.exit_code == 0, result.output
    return folder / 'm.csv'


@pytest.mark.parametrize('args, text', [
    (['design', '--poses', 5, '--seed', -1, '--out', 'd.csv'], "'--seed': -1"),
    (['simulate', '--random-machine', -1, '--poses', 'p.csv', '--out', 's.csv'],
     "'--random-machine': -1"),
    (['qualify', '--seed', -2], "'--seed': -2"),
    (['qualify', '--azimuth', '1e300'], '-360.0<=x<=360.0'),
    (['qualify', '--plane', 'nan'], "'--plane'"),
    (['acceptance', '--quick', '--limit', 'nan'], 'nan is not a finite number'),
    (['acceptance', '--quick', '--seed', -1], "'--seed'"),
    (['study', '--quick', '--seed', -1], "'--seed'"),
    (['replay', '.', '--rate', 'nan'], 'nan is not a finite number'),
    (['up', '--probe-interval', 'inf'], "'--probe-interval'"),
    (['calibrate-to-target', '--random-machine', 1, '--target', 'nan'], "'--target'"),
    (['calibrate-to-target', '--random-machine', 1, '--target', 0.1, '--budget', 10 ** 7],
     '6<=x<=10000'),
    (['calibrate-to-target', '--random-machine', 1, '--target', 0.1, '--confidence', 1],
     '0.5<x<1.0'),
    (['calibrate-to-target', '--random-machine', 1, '--target', 0.1, '--budget', 8],
     'budget: 8 poses, must be an integer in [start (12), 10000]'),
])
def test_bad_option_values_exit_2_before_any_work(tmp_path, monkeypatch, args, text):
    monkeypatch.chdir(tmp_path)
    assert_bad(run(*args), text)
    assert list(tmp_path.iterdir()) == []


def test_an_output_that_cannot_be_written_fails_before_any_work(tmp_path, measurements):
    blocker = tmp_path / 'file'
    blocker.write_text('')
    assert_bad(run('acceptance', '--quick', '--cycles', 2, '--out', blocker / 'x'),
               "'--out'", 'is not a folder')
    out = tmp_path / 'params.yaml'
    assert_bad(run('calibrate', measurements, '--out', out, '--report', blocker / 'r'),
               "'--report'")
    assert not out.exists()
    assert_bad(run('calibrate-to-target', '--random-machine', 3, '--target', 0.3, '--out', out,
                   '--plot', tmp_path / 'absent' / 'p.png'), "'--plot'", 'no folder')
    assert not out.exists()
    assert run('calibrate', measurements, '--out', out, '--report',
               tmp_path / 'new' / 'report').exit_code == 0
    assert out.exists() and (tmp_path / 'new' / 'report' / 'report.md').exists()


def test_plane_heights_must_be_positive(tmp_path):
    truth = tmp_path / 't.yaml'
    truth.write_text('dl1: 0.5\n')
    assert_bad(run('evaluate', '--truth', truth, '--planes', '1015,-5'),
               'plane height -5 mm: heights must be finite and > 0')
    assert_bad(run('design', '--poses', 5, '--planes', 'nan', '--out', tmp_path / 'd.csv'),
               'finite and > 0')
    assert not (tmp_path / 'd.csv').exists()


def test_noise_scales_are_bounded():
    with pytest.raises(ValueError, match=r'scale 1e\+300 mm is outside the bound \[0, 100\]'):
        NoiseModel.parse('gauss:1e300')
    assert NoiseModel.parse('gauss:100').scale == 100.0


def test_a_machine_file_with_huge_noise_is_refused(tmp_path):
    path = tmp_path / 'm.yaml'
    path.write_text('operator_noise: uniform:1e300\n')
    assert_bad(run('qualify', '--machine', path), 'operator_noise', 'bound [0, 100] mm')


def test_yaml_numbers_without_a_dot_are_numbers(tmp_path):
    assert load_yaml('a: 1e-3\nb: -2E+5\nc: "1e3"\nd: 1e\n') == \
        {'a': 0.001, 'b': -200000.0, 'c': '1e3', 'd': '1e'}
    path = tmp_path / 'p.yaml'
    path.write_text('dl1: 1e-1\n')
    assert ParameterSet.from_yaml(path)['dl1'] == pytest.approx(0.1)
    machine = tmp_path / 'm.yaml'
    machine.write_text('imperfections:\n  backlash: {legs: 1e100, table: 0.02}\n')
    with pytest.raises(ValueError, match=r'backlash.legs\[0\]: 1e\+100 exceeds the limit 10'):
        load_machine_file(machine)


def _tampered(path, tmp_path, edit):
    data = json.loads(path.read_text())
    edited = copy.deepcopy(data)
    edit(edited)
    out = tmp_path / 'tampered.json'
    out.write_text(json.dumps(edited))
    return out


@pytest.mark.parametrize('edit, text', [
    (lambda d: d['qualification'].update(alignment_noise_mm=-1),
     'alignment_noise_mm: -1, expected a finite number in (0, 100)'),
    (lambda d: d['qualification'].update(alignment_noise_mm=1e300), 'alignment_noise_mm'),
    (lambda d: d['qualification'].update(alignment_noise_mm='x'), 'alignment_noise_mm'),
    (lambda d: d['qualification'].update(confidence=7), 'confidence: 7'),
    (lambda d: d['qualification'].update(repeats=True), 'repeats: True'),
    (lambda d: d['qualification'].update(id='x' * 10000), 'at most 64 characters'),
    (lambda d: d['qualification'].update(alignment_ci_mm=[5, 1]), 'lower end is above'),
    (lambda d: d['qualification'].update(z_weight=50), 'z_weight: 50 does not agree'),
    (lambda d: d['qualification'].update(probe_repeatability_mm=0.5), 'z_noise_mm'),
    (lambda d: d['records']['legs'][0].__setitem__(0, d['records']['legs'][0][0] + 1e-3),
     'is not the digest of its records'),
    (lambda d: d.__setitem__('qualification', [1]), 'expected a mapping, got list'),
])
def test_a_tampered_qualification_is_refused_and_nothing_is_written(
        qualification_file, measurements, tmp_path, edit, text):
    tampered = _tampered(qualification_file, tmp_path, edit)
    out = tmp_path / 'params.yaml'
    assert_bad(run('calibrate', measurements, '--out', out, '--qualification', tampered),
               'qualification file', text)
    assert not out.exists()


def test_an_untouched_qualification_is_read_back_equal(qualification_file):
    q = Qualification.from_json(qualification_file)
    again = Qualification.from_dict(q.to_dict())
    assert again == q


def test_a_json_array_is_not_a_qualification(tmp_path):
    path = tmp_path / 'q.json'
    path.write_text('[]')
    with pytest.raises(ValueError, match='expected a mapping, got list'):
        Qualification.from_json(path)


def test_the_default_machine_does_not_depend_on_the_working_directory(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    result = run('qualify', '--repeats', 4)
    assert result.exit_code == 0, result.output
    assert 'machine_demo.yaml' in json.loads(result.output)['qualification']['source']


def test_calibrating_a_folder_that_is_not_a_bag_says_so(tmp_path):
    assert_bad(run('calibrate', tmp_path, '--out', tmp_path / 'p.yaml'), 'MEASUREMENTS',
               'is a folder but not a bag (no metadata.yaml or .mcap file in it)')
    assert not (tmp_path / 'p.yaml').exists()


def test_legs_given_in_metres_get_a_units_hint():
    result = run('fk', 0.8, 0.8, 0.8)
    assert 'leg 1 input 0.8000 mm below stroke_min 730 mm' in result.output
    assert 'leg inputs are in mm: these look like metres' in result.output
    assert 'look like metres' not in run('fk', 700, 800, 800).output
