"""Measurement-set and pose-design records and CSV files."""
import numpy as np
import pytest

from rps_calib.calibration.campaign.measurements import MeasurementSet, PoseDesign
from rps_calib.calibration.campaign.noise import NoiseModel


def _sample_set():
    return MeasurementSet.from_arrays(
        plane_z=[1015.0, 1015.0, 1215.0, 1015.0, 1215.0],
        kind=['home', 'pose', 'home', 'pose', 'pose'],
        legs=[[773.3, 773.3, 773.3], [741.4, 811.9, 811.9], [972.85, 972.85, 972.85],
              [800.1, 790.2, 780.3], [987.3, 946.7, 1029.5]],
        table_xy=[[0, 0], [79.2314, 0.1 / 3], [0, 0], [-1.5, 2.25], [4.2215, 83.4529]],
        comments=['machine: test', 'operator: nobody'])


def test_csv_round_trip_is_exact(tmp_path):
    original = _sample_set()
    path = tmp_path / 'sub' / 'm.csv'
    original.to_csv(path)
    text = path.read_text()
    assert text.startswith('# machine: test\n# operator: nobody\nplane_z,kind,s1,s2,s3,x,y\n')
    loaded = MeasurementSet.from_csv(path)
    for name in ('plane_z', 'legs', 'table_xy'):
        np.testing.assert_array_equal(getattr(loaded, name), getattr(original, name))
    assert loaded.kind.tolist() == original.kind.tolist()
    assert loaded.comments == original.comments
    assert loaded.labels == ('line 4', 'line 5', 'line 6', 'line 7', 'line 8')
    np.testing.assert_array_equal(loaded.home_index, [0, 0, 2, 0, 2])


def test_pose_belongs_to_last_home_of_its_plane():
    records = MeasurementSet.from_arrays(
        plane_z=[1015, 1015, 1015, 1015], kind=['home', 'pose', 'home', 'pose'],
        legs=[[773.0] * 3, [780, 790, 800], [774.0] * 3, [781, 791, 801]],
        table_xy=[[0, 0], [1, 2], [0, 0], [3, 4]])
    np.testing.assert_array_equal(records.home_index, [0, 0, 2, 2])
    assert (records.n_homes, records.n_poses, records.planes) == (2, 2, (1015.0,))
    subset = records.select([0, 1])
    assert subset.labels == ('record 0', 'record 1')
    assert records.record(3) == {'index': 3, 'label': 'record 3', 'plane_z': 1015.0,
                                 'kind': 'pose', 'legs': [781.0, 791.0, 801.0],
                                 'x': 3.0, 'y': 4.0}


def test_arrays_are_read_only():
    records = _sample_set()
    with pytest.raises(ValueError):
        records.legs[0, 0] = 1.0


@pytest.mark.parametrize('change, message', [
    (dict(kind=['home', 'probe']), "kind 'probe'"),
    (dict(legs=[[773.0] * 3, [780.0, np.nan, 800.0]]), 'record 1: s1 s2 s3'),
    (dict(table_xy=[[0, 0], [np.inf, 0]]), 'record 1: x y'),
    (dict(legs=[[773.0, 773.0, 774.0], [780, 790, 800]]), 'home row legs'),
    (dict(table_xy=[[0.5, 0], [1, 2]]), 'must be 0 0'),
    (dict(kind=['pose', 'home'], legs=[[780, 790, 800], [773.0] * 3],
          table_xy=[[1, 2], [0, 0]]), 'record 0: pose row on plane_z = 1015.0 mm has no home'),
    (dict(plane_z=[1015.0, 1215.0]), 'no home row'),
    (dict(plane_z=[0.0, 0.0]), 'must be > 0'),
    (dict(legs=[[773.0] * 3]), 'legs: 1 rows'),
])
def test_bad_records_name_the_record(change, message):
    fields = dict(plane_z=[1015.0, 1015.0], kind=['home', 'pose'],
                  legs=[[773.0] * 3, [780, 790, 800]], table_xy=[[0, 0], [1, 2]])
    fields.update(change)
    with pytest.raises(ValueError, match=message):
        MeasurementSet.from_arrays(**fields)


@pytest.mark.parametrize('text, message', [
    ('plane_z,kind,s1,s2,s3,x\n', 'header'),
    ('plane_z,kind,s1,s2,s3,x,y\n1015,home,773,773,773,0\n', r'm.csv:2: 6 fields'),
    ('# c\nplane_z,kind,s1,s2,s3,x,y\n1015,home,773,7x3,773,0,0\n', r"m.csv:3: s2 = '7x3'"),
    ('plane_z,kind,s1,s2,s3,x,y\n', 'no records'),
    ('# only a comment\n', 'no header'),
    ('plane_z,kind,s1,s2,s3,x,y\n1015,home,773,773,773,0,0\n1015,pose,1,2,nan,0,0\n',
     'line 3'),
])
def test_bad_csv_names_line_and_field(tmp_path, text, message):
    path = tmp_path / 'm.csv'
    path.write_text(text)
    with pytest.raises(ValueError, match=message):
        MeasurementSet.from_csv(path)


def test_design_round_trip_and_axes(tmp_path):
    design = PoseDesign.from_degrees([1015, 1015, 1215], [0, 20, 7.5], [0, 90, 301.25],
                                     comments=['method: test'])
    path = tmp_path / 'poses.csv'
    design.to_csv(path)
    assert path.read_text().splitlines()[:2] == ['# method: test',
                                                 'plane_z,tilt_deg,azimuth_deg']
    loaded = PoseDesign.from_csv(path)
    np.testing.assert_allclose(loaded.tilt_deg, [0, 20, 7.5], rtol=0, atol=1e-12)
    np.testing.assert_allclose(loaded.azimuth_deg, [0, 90, 301.25], rtol=0, atol=1e-12)
    assert loaded.planes == (1015.0, 1215.0)
    np.testing.assert_allclose(np.linalg.norm(loaded.axes, axis=1), 1.0)
    np.testing.assert_allclose(loaded.axes[1], [0, np.sin(np.radians(20)),
                                                np.cos(np.radians(20))], atol=1e-15)


def test_design_rejects_bad_tilt():
    with pytest.raises(ValueError, match='pose 1: tilt = 95 deg'):
        PoseDesign.from_degrees([1015, 1015], [0, 95], [0, 0])


def test_noise_models():
    rng = np.random.default_rng(1)
    assert NoiseModel.parse('gauss:0.2') == NoiseModel('gauss', 0.2)
    assert str(NoiseModel.parse('uniform:0.5')) == 'uniform:0.5'
    assert NoiseModel.parse('none').sample(rng, (3, 2)).tolist() == [[0.0, 0.0]] * 3
    draws = NoiseModel.parse('uniform:0.5').sample(rng, (20000,))
    assert np.abs(draws).max() <= 0.5
    assert abs(draws.std() - NoiseModel('uniform', 0.5).std) < 0.01
    draws = NoiseModel.parse('gauss:0.2').sample(rng, (20000,))
    assert abs(draws.std() - 0.2) < 0.005
    for text in ('gauss', 'laplace:1', 'gauss:-1', 'uniform:x'):
        with pytest.raises(ValueError, match='noise'):
            NoiseModel.parse(text)
