"""The model table position and the focus-move targets (rps_calib.model.table)."""
import math

import numpy as np
import pytest

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, inverse
from rps_calib.model.parameters import ParameterSet, TOLERANCES
from rps_calib.model.table import (check_poses, focus_move, model_table, OutOfReach,
                                   predicted_home)

GEOMETRY, LIMITS = Geometry(), MachineLimits()
PLANE = GEOMETRY.measuring_plane


def _params(seed):
    rng = np.random.default_rng(seed)
    return ParameterSet.from_vector(rng.uniform(-1.0, 1.0, 21) * TOLERANCES)


def test_the_model_table_puts_the_mark_under_the_focus():
    params = _params(1)
    legs, table = predicted_home(params, PLANE, GEOMETRY)
    assert np.allclose(legs, legs[0]) and np.array_equal(table, [0.0, 0.0])
    home_focus = forward(params, legs, GEOMETRY).focus[0]
    assert home_focus[2] == pytest.approx(PLANE, abs=1e-6)
    home_table = np.array([1.25, -0.5])
    mark = home_focus[:2] - home_table                # where the mark is, base frame
    axes = [axis_from_tilt_azimuth(math.radians(t), math.radians(a))
            for t, a in ((0, 0), (10, 45), (20, 200))]
    ik = inverse(params, [PLANE + 5.0] * 3, axes, geometry=GEOMETRY)
    tables = model_table(params, legs, home_table, ik.legs, GEOMETRY)
    assert tables.shape == (3, 2)
    assert np.allclose(ik.focus[:, :2] - tables, mark, atol=1e-9)
    one = model_table(params, legs, home_table, ik.legs[1], GEOMETRY)
    assert one.shape == (2,) and np.allclose(one, tables[1], atol=1e-12)
    assert np.allclose(model_table(params, legs, home_table, legs, GEOMETRY), home_table)


def test_a_focus_move_puts_the_focus_on_the_target_in_table_coordinates():
    params = _params(2)
    home_legs, home_table = predicted_home(params, PLANE, GEOMETRY)
    home_table = home_table + [0.3, 0.2]
    mark = forward(params, home_legs, GEOMETRY).focus[0, :2] - home_table
    target = np.array([12.0, -30.0, PLANE + 20.0])
    axis = axis_from_tilt_azimuth(math.radians(15.0), math.radians(120.0))
    move = focus_move(params, target, axis, home_legs, home_table, GEOMETRY, LIMITS)
    fk = forward(params, move.legs, GEOMETRY)
    assert np.allclose(fk.focus[0, :2] - move.table, mark + target[:2], atol=1e-9)
    assert fk.focus[0, 2] == pytest.approx(target[2], abs=1e-9)
    assert np.allclose(fk.axis[0], axis, atol=1e-9)


@pytest.mark.parametrize('target, tilt_deg, text', [
    ((400.0, 0.0, PLANE), 0.0, 'beyond the travel ±150 mm'),
    ((0.0, -151.0, PLANE), 0.0, 'beyond the travel ±150 mm'),
    ((0.0, 0.0, PLANE), 40.0, 'tilt'),
    ((0.0, 0.0, 2000.0), 0.0, 'unreachable'),
])
def test_an_unreachable_focus_target_names_the_limit(target, tilt_deg, text):
    home_legs, home_table = predicted_home(None, PLANE, GEOMETRY)
    axis = axis_from_tilt_azimuth(math.radians(tilt_deg), 0.0)
    with pytest.raises(OutOfReach, match=text):
        focus_move(None, target, axis, home_legs, home_table, GEOMETRY, LIMITS)


def test_poses_out_of_reach_are_named_before_anything_moves():
    axes = [axis_from_tilt_azimuth(math.radians(t), math.radians(a))
            for t, a in ((0, 0), (20, 90), (10, 300))]
    check_poses(None, [PLANE, PLANE, GEOMETRY.highest_plane], axes, GEOMETRY, LIMITS)
    for planes, tilts, margin, text in (
            ([PLANE, 50.0], (0, 0), 0.0, r'pose 1: no home on plane 50 mm'),
            ([500.0, PLANE], (0, 0), 0.0, r'pose 0: the home on plane 500 mm .* outside'),
            ([PLANE, 1300.0], (0, 0), 0.0, r'pose 1: the home on plane 1300 mm .* outside '
                                           r'the stroke \[730, 1040\] mm'),
            ([PLANE, PLANE], (0, 25), 0.0, r'pose 1: unreachable: .*tilt'),
            ([PLANE, PLANE], (0, 20), 149.0, r'pose 1: unreachable: the table would need .* '
                                             r'beyond the travel ±150 mm less 149 mm')):
        axes = [axis_from_tilt_azimuth(math.radians(t), 0.0) for t in tilts]
        with pytest.raises(OutOfReach, match=text):
            check_poses(None, planes, axes, GEOMETRY, LIMITS, table_margin=margin)
