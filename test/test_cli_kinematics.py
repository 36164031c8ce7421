"""Tests of ``rps-calib fk`` and ``rps-calib ik`` (click, in process)."""
import csv
import io
import json

import numpy as np
import pytest
from click.testing import CliRunner

from rps_calib.cli import main
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse
from rps_calib.model.parameters import ParameterSet


@pytest.fixture
def run():
    runner = CliRunner()

    def invoke(*args, stdin=None):
        return runner.invoke(main, [str(a) for a in args], input=stdin)
    return invoke


@pytest.fixture
def params_file(tmp_path):
    p = ParameterSet.random(np.random.default_rng(4))
    path = tmp_path / 'machine.yaml'
    p.to_yaml(path)
    return p, path


def test_fk_single_pose_json(run):
    res = run('fk', 800, 850, 900)
    # the docs/model.md example tilts 24.5 deg: computed, flagged, exit status 1
    assert res.exit_code == 1
    out = json.loads(res.stdout)
    np.testing.assert_allclose(out['focus_mm'], [85.0204, 54.4414, 1069.4395], atol=1e-4)
    np.testing.assert_allclose(out['axis'], [0.362049, 0.201236, 0.910178], atol=1e-6)
    np.testing.assert_allclose(out['vertices_mm'][0], [127.0735, 0.0, 796.6691], atol=1e-4)
    assert out['legs_mm'] == [800.0, 850.0, 900.0]
    assert out['status'] == 'TILT_LIMIT' and 'tilt_max' in out['message']
    assert 'not OK (TILT_LIMIT)' in res.stderr


def test_fk_ok_pose_exits_0_and_uses_params(run, params_file):
    p, path = params_file
    legs = [850.0, 860.0, 870.0]
    res = run('fk', '--params', path, *legs)
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    assert out['status'] == 'OK' and out['status_code'] == 0 and out['message'] == ''
    expected = forward(p, legs)
    np.testing.assert_allclose(out['focus_mm'], expected.focus[0], atol=1e-12)
    np.testing.assert_allclose(out['tilt_deg'], np.degrees(expected.tilt[0]), atol=1e-12)


def test_ik_single_target_worked_example(run):
    res = run('ik', '--height', 1215, '--tilt', 20, '--azimuth', 90, '--target', 10, -5)
    assert res.exit_code == 0, res.output
    out = json.loads(res.stdout)
    np.testing.assert_allclose(out['legs_mm'], [987.2919, 946.7245, 1029.4605], atol=1e-4)
    np.testing.assert_allclose(out['focus_mm'], [4.2215, 83.4529, 1215.0], atol=1e-4)
    np.testing.assert_allclose(out['table_offset_mm'], [4.2215 - 10, 83.4529 + 5], atol=1e-4)
    assert out['target_mm'] == [10.0, -5.0, 1215.0]
    np.testing.assert_allclose(out['tilt_deg'], 20.0, atol=1e-9)
    np.testing.assert_allclose(out['azimuth_deg'], 90.0, atol=1e-9)


def test_ik_unreachable_single_target_exits_1(run):
    res = run('ik', '--height', 1400, '--tilt', 0, '--azimuth', 0)
    assert res.exit_code == 1
    assert json.loads(res.stdout)['status'] == 'OUT_OF_STROKE'
    assert 'stroke_max' in res.stderr


def test_fk_many_rows_csv_from_stdin(run, params_file):
    p, path = params_file
    legs = inverse(p, [1015.0, 1100.0, 1215.0],
                   axis_from_tilt_azimuth(np.radians([0.0, 10.0, 20.0]), 1.0)).legs
    text = 'plane_z,s1,s2,s3\n' + ''.join(f'0,{a:.17g},{b:.17g},{c:.17g}\n' for a, b, c in legs)
    text += '0,700,1300,700\n'
    res = run('fk', '--params', path, '--input', '-', stdin=text)
    assert res.exit_code == 0, res.output
    rows = list(csv.DictReader(io.StringIO(res.stdout)))
    assert len(rows) == 4
    assert [r['status'] for r in rows] == ['OK'] * 3 + ['NOT_CONVERGED|OUT_OF_STROKE']
    np.testing.assert_allclose([float(r['focus_z_mm']) for r in rows[:3]],
                               [1015.0, 1100.0, 1215.0], atol=1e-9)
    assert rows[3]['focus_x_mm'] == ''          # no pose: empty cell, and a reason
    assert 'no assembly' in rows[3]['message']
    assert '1 of 4 rows are not OK' in res.stderr


def test_ik_many_rows_jsonl_to_file(run, tmp_path):
    src = tmp_path / 'targets.csv'
    src.write_text('height,tilt,azimuth,target_x\n1015,20,0,5\n1215,20,90,0\n1015,30,0,0\n')
    out = tmp_path / 'out.jsonl'
    res = run('ik', '--input', src, '--format', 'jsonl', '-o', out)
    assert res.exit_code == 0, res.output
    recs = [json.loads(line) for line in out.read_text().splitlines()]
    assert [r['status'] for r in recs] == ['OK', 'OK', 'TILT_LIMIT']
    np.testing.assert_allclose(recs[0]['legs_mm'], [741.4017, 811.8765, 811.8765], atol=1e-4)
    np.testing.assert_allclose(recs[0]['table_offset_mm'], [79.2314 - 5, 0.0], atol=1e-4)


def test_ik_csv_with_axis_columns(run):
    k = axis_from_tilt_azimuth(np.radians(20.0), 0.0)
    text = 'height,axis_x,axis_y,axis_z\n' + f'1015,{k[0]:.17g},{k[1]:.17g},{k[2]:.17g}\n'
    res = run('ik', '--input', '-', stdin=text)
    assert res.exit_code == 0, res.output
    row = next(csv.DictReader(io.StringIO(res.stdout)))
    assert abs(float(row['s1_mm']) - 741.4017) < 1e-4


@pytest.mark.parametrize('args, stdin, match', [
    (('fk', 800, 'nan', 900), None, 'legs'),
    (('fk', 800, 850), None, 'expected 3 leg inputs'),
    (('fk',), None, 'either three leg inputs'),
    (('fk', '--input', '-'), 's1,s2\n1,2\n', 'lacks the column'),
    (('fk', '--input', '-'), 's1,s2,s3\n800,x,900\n', 'line 2, column s2'),
    (('fk', '--input', '-'), 's1,s2,s3\n800,inf,900\n', 'not finite'),
    (('ik', '--height', 1015, '--tilt', 5), None, 'missing --azimuth'),
    (('ik', '--input', '-'), 'height,tilt\n1015,5\n', 'tilt,azimuth or axis_x'),
    (('ik', '--input', '-'), 'height,axis_x,axis_y,axis_z\n1015,0,0.1,0.9\n', 'unit vector'),
])
def test_bad_input_is_a_usage_error_naming_the_field(run, args, stdin, match):
    res = run(*args, stdin=stdin)
    assert res.exit_code == 2
    assert match in res.output


def test_bad_params_file(run, tmp_path):
    path = tmp_path / 'bad.yaml'
    path.write_text('d1x: 1\nbogus: 2\n')
    res = run('fk', '--params', path, 800, 800, 800)
    assert res.exit_code == 2 and 'bogus' in res.output
