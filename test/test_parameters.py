"""Tests of the parameter set, its YAML form and the geometry/limits objects."""
import math

import numpy as np
import pytest

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.parameters import (
    ANGLE_PARAMS, PARAM_INDEX, PARAM_NAMES, TOLERANCES, ParameterSet)


def test_names_and_order_follow_model_md():
    assert PARAM_NAMES == ('d1x', 'd1y', 'd1z', 'd2x', 'd2y', 'd2z', 'd3x', 'd3y', 'd3z',
                           'dr12', 'dr23', 'dr31', 'dl1', 'dl2', 'dl3', 'a1', 'a2', 'a3',
                           'xf', 'yf', 'zf')
    assert ANGLE_PARAMS == ('a1', 'a2', 'a3')
    assert [PARAM_INDEX[n] for n in PARAM_NAMES] == list(range(21))


def test_tolerances_in_vector_units():
    tol = dict(zip(PARAM_NAMES, TOLERANCES))
    assert tol['d1x'] == 2.0 and tol['d3y'] == 2.0 and tol['d2z'] == 0.5
    assert tol['dr23'] == 1.0 and tol['dl3'] == 1.0 and tol['zf'] == 5.0
    assert tol['a2'] == pytest.approx(math.radians(0.05))
    with pytest.raises(ValueError):
        TOLERANCES[0] = 1.0


def test_degrees_at_the_boundary_radians_in_the_vector():
    p = ParameterSet.from_dict({'a1': 0.03, 'd1x': 4.75})
    assert p.vector[PARAM_INDEX['a1']] == pytest.approx(math.radians(0.03))
    assert p['a1'] == pytest.approx(0.03)
    assert p.to_dict()['a1'] == pytest.approx(0.03)
    assert p.to_dict()['d1x'] == 4.75
    assert p.to_dict()['zf'] == 0.0


def test_immutable_and_vector_is_a_copy():
    p = ParameterSet.nominal()
    v = p.vector
    v[0] = 5.0
    assert p.values[0] == 0.0
    with pytest.raises(ValueError):
        p.values[0] = 1.0
    with pytest.raises(AttributeError):
        p.foo = 1


def test_yaml_round_trip(tmp_path):
    rng = np.random.default_rng(3)
    p = ParameterSet.random(rng)
    path = tmp_path / 'p.yaml'
    p.to_yaml(path)
    q = ParameterSet.from_yaml(path)
    np.testing.assert_allclose(q.values, p.values, rtol=0, atol=1e-15)
    assert list(q.to_dict()) == list(PARAM_NAMES)


def test_yaml_missing_keys_are_zero_and_empty_file_is_nominal(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('d2y: 4.45\na3: 0.08\n')
    p = ParameterSet.from_yaml(path)
    assert p['d2y'] == 4.45 and p['a3'] == pytest.approx(0.08) and p['d1x'] == 0.0
    path.write_text('')
    assert ParameterSet.from_yaml(path) == ParameterSet.nominal()


@pytest.mark.parametrize('text, key', [
    ('d1x: 1.0\nd4x: 2.0\n', 'd4x'),
    ('d1x: abc\n', 'd1x'),
    ('dl2: .nan\n', 'dl2'),
    ('a1: .inf\n', 'a1'),
    ('xf: true\n', 'xf'),
    ('yf: [1, 2]\n', 'yf'),
])
def test_yaml_bad_values_name_the_key(tmp_path, text, key):
    path = tmp_path / 'p.yaml'
    path.write_text(text)
    with pytest.raises(ValueError, match=key):
        ParameterSet.from_yaml(path)


def test_yaml_not_a_mapping(tmp_path):
    path = tmp_path / 'p.yaml'
    path.write_text('- 1\n- 2\n')
    with pytest.raises(ValueError, match='mapping'):
        ParameterSet.from_yaml(path)


def test_vector_checks():
    with pytest.raises(ValueError, match='shape'):
        ParameterSet.from_vector(np.zeros(20))
    v = np.zeros(21)
    v[PARAM_INDEX['dr31']] = np.nan
    with pytest.raises(ValueError, match='dr31'):
        ParameterSet.from_vector(v)


def test_random_within_tolerances_and_seeded():
    a = ParameterSet.random(np.random.default_rng(7))
    b = ParameterSet.random(np.random.default_rng(7))
    assert a == b
    assert np.all(np.abs(a.values) <= TOLERANCES)
    c = ParameterSet.random(np.random.default_rng(7), scale=0.5)
    np.testing.assert_allclose(c.values, 0.5 * a.values)


def test_replace():
    p = ParameterSet.nominal().replace(dl1=0.87, a2=0.08)
    assert p['dl1'] == 0.87 and p['a2'] == pytest.approx(0.08)
    with pytest.raises(ValueError, match='bogus'):
        p.replace(bogus=1.0)


def test_geometry_and_limits_defaults_and_checks():
    g = Geometry()
    assert (g.base_radius, g.platform_radius, g.focus_offset) == (200.0, 140.0, 244.0)
    assert (g.measuring_plane, g.highest_plane) == (1015.0, 1215.0)
    lim = MachineLimits()
    assert (lim.stroke_min, lim.stroke_max, lim.table_travel) == (730.0, 1040.0, 150.0)
    assert math.radians(20.0) < lim.tilt_max < math.radians(22.0)
    assert MachineLimits.from_dict(lim.to_dict()) == lim
    assert Geometry.from_dict(g.to_dict()) == g
    with pytest.raises(ValueError, match='stroke_min'):
        MachineLimits(stroke_min=1100.0)
    with pytest.raises(ValueError, match='platform_radius'):
        Geometry(platform_radius=float('nan'))
    with pytest.raises(ValueError, match='wheelbase'):
        Geometry.from_dict({'wheelbase': 3.0})
