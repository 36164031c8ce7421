"""Tests of forward and hybrid inverse kinematics against docs/model.md."""
import math

import numpy as np
import pytest

from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import (
    STATUS_NAMES, Status, axis_from_tilt_azimuth, forward, home_legs, inverse, status_name,
    tilt_azimuth_from_axis)
from rps_calib.model.parameters import ParameterSet

NOMINAL = ParameterSet.nominal()
DEG = math.pi / 180.0


def _workspace_targets(rng, n, tilt_max_deg=20.0):
    """Random targets inside docs/model.md's working range: focus 1015-1215 mm, tilt 0-20 deg."""
    z = rng.uniform(1015.0, 1215.0, n)
    tilt = np.sqrt(rng.uniform(0.0, 1.0, n)) * tilt_max_deg * DEG
    azimuth = rng.uniform(0.0, 2.0 * np.pi, n)
    return z, axis_from_tilt_azimuth(tilt, azimuth)


# --- docs/model.md worked examples (nominal machine) -------------------------------------------
def test_fk_worked_example():
    res = forward(NOMINAL, [800.0, 850.0, 900.0])
    assert res.ok.tolist() == [True] and res.messages == ['']
    np.testing.assert_allclose(res.focus[0], [85.0204, 54.4414, 1069.4395], atol=1e-4)
    np.testing.assert_allclose(res.axis[0], [0.362049, 0.201236, 0.910178], atol=1e-6)
    np.testing.assert_allclose(res.vertices[0, 0], [127.0735, 0.0, 796.6691], atol=1e-4)


def test_home_worked_examples():
    np.testing.assert_allclose(home_legs(NOMINAL, 1015.0), [773.3311] * 3, atol=1e-4)
    np.testing.assert_allclose(home_legs(None, 1215.0), [972.8520] * 3, atol=1e-4)
    ik = inverse(NOMINAL, [1015.0, 1215.0], [0.0, 0.0, 1.0])
    np.testing.assert_allclose(ik.legs, [[773.3311] * 3, [972.8520] * 3], atol=1e-4)


@pytest.mark.parametrize('z, tilt, az, legs, fxy', [
    (1015.0, 20.0, 0.0, (741.4017, 811.8765, 811.8765), (79.2314, 0.0)),
    (1215.0, 20.0, 90.0, (987.2919, 946.7245, 1029.4605), (4.2215, 83.4529)),
])
def test_ik_worked_examples(z, tilt, az, legs, fxy):
    ik = inverse(NOMINAL, z, axis_from_tilt_azimuth(tilt * DEG, az * DEG))
    assert ik.ok.all(), ik.messages
    np.testing.assert_allclose(ik.legs[0], legs, atol=1e-4)
    np.testing.assert_allclose(ik.focus[0, :2], fxy, atol=1e-4)
    assert ik.focus[0, 2] == pytest.approx(z, abs=1e-9)
    np.testing.assert_allclose(ik.table_offset[0], fxy, atol=1e-4)


# --- frame conventions -----------------------------------------------------------------
def test_frame_is_orthonormal_and_follows_model_md():
    rng = np.random.default_rng(0)
    p = ParameterSet.random(rng)
    z, k = _workspace_targets(rng, 200)
    res = forward(p, inverse(p, z, k).legs)
    R = res.frame
    np.testing.assert_allclose(R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape),
                               atol=1e-12)
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    a = res.vertices
    np.testing.assert_allclose(res.centre, a.mean(axis=1), atol=1e-12)
    i_axis = (a[:, 0] - res.centre) / np.linalg.norm(a[:, 0] - res.centre, axis=1)[:, None]
    np.testing.assert_allclose(R[:, 0], i_axis, atol=1e-12)
    assert (R[:, 2, 2] > 0).all()
    v = p.values
    F = res.centre + v[18] * R[:, 0] + v[19] * R[:, 1] + (244.0 + v[20]) * R[:, 2]
    np.testing.assert_allclose(res.focus, F, atol=1e-9)
    # legs lean inwards and the spherical joints are above the base
    assert ((res.leg_angles > np.pi / 2) & (res.leg_angles < np.pi)).all()


def test_closure_equations_hold_to_1e9():
    rng = np.random.default_rng(1)
    p = ParameterSet.random(rng)
    legs = inverse(p, *_workspace_targets(rng, 500)).legs
    res = forward(p, legs)
    a = res.vertices
    v = p.values
    sides = math.sqrt(3.0) * 140.0 + v[9:12]
    for k, (i, j) in enumerate([(0, 1), (1, 2), (2, 0)]):
        np.testing.assert_allclose(np.linalg.norm(a[:, i] - a[:, j], axis=1), sides[k],
                                   rtol=0, atol=1e-9)
    # each vertex is at distance L_i = s_i + dl_i from A_i, in the leg plane
    R = 200.0
    for i, th in enumerate([0.0, 120.0, 240.0]):
        A = np.array([R * math.cos(th * DEG) + v[3 * i], R * math.sin(th * DEG) + v[3 * i + 1],
                      v[3 * i + 2]])
        d = a[:, i] - A
        np.testing.assert_allclose(np.linalg.norm(d, axis=1), legs[:, i] + v[12 + i],
                                   rtol=0, atol=1e-9)
        normal = np.array([-math.sin(th * DEG + v[15 + i]), math.cos(th * DEG + v[15 + i]), 0])
        np.testing.assert_allclose(d @ normal, 0.0, atol=1e-9)


# --- round trips ------------------------------------------------------------------------
@pytest.mark.parametrize('seed', range(5))
def test_fk_of_ik_round_trip(seed):
    rng = np.random.default_rng(seed)
    p = ParameterSet.random(rng)
    z, k = _workspace_targets(rng, 1000)
    xy = rng.uniform(-50.0, 50.0, (1000, 2))
    ik = inverse(p, z, k, target_xy=xy)
    assert ik.ok.all(), [m for m in ik.messages if m][:3]
    np.testing.assert_allclose(ik.table_offset, ik.focus[:, :2] - xy, atol=1e-12)
    fk = forward(p, ik.legs, limits=MachineLimits())
    assert fk.ok.all()
    np.testing.assert_allclose(fk.focus, ik.focus, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fk.axis, k, rtol=0, atol=1e-11)
    np.testing.assert_allclose(fk.vertices, ik.vertices, rtol=0, atol=1e-9)
    np.testing.assert_allclose(fk.leg_angles, ik.leg_angles, rtol=0, atol=1e-11)


@pytest.mark.parametrize('seed', range(3))
def test_ik_of_fk_round_trip(seed):
    rng = np.random.default_rng(100 + seed)
    p = ParameterSet.random(rng)
    legs = rng.uniform(760.0, 1000.0, (1000, 1)) + rng.uniform(-40.0, 40.0, (1000, 3))
    fk = forward(p, legs)
    keep = fk.ok & (fk.tilt < 20 * DEG)
    assert keep.sum() > 900
    ik = inverse(p, fk.focus[keep, 2], fk.axis[keep], limits=None)
    assert ik.ok.all()
    np.testing.assert_allclose(ik.legs, legs[keep], rtol=0, atol=1e-9)
    np.testing.assert_allclose(ik.focus, fk.focus[keep], rtol=0, atol=1e-9)


def test_single_row_path_matches_batched_path():
    rng = np.random.default_rng(5)
    p = ParameterSet.random(rng)
    legs = inverse(p, *_workspace_targets(rng, 50)).legs
    batch = forward(p, legs)
    for r in range(0, 50, 7):
        one = forward(p, legs[r])
        np.testing.assert_allclose(one.focus[0], batch.focus[r], rtol=0, atol=1e-10)
        np.testing.assert_allclose(one.frame[0], batch.frame[r], rtol=0, atol=1e-12)


def test_params_as_vector_and_none_equal_parameterset():
    rng = np.random.default_rng(6)
    p = ParameterSet.random(rng)
    legs = [[800.0, 850.0, 900.0], [900.0, 880.0, 870.0]]
    np.testing.assert_array_equal(forward(p, legs).focus, forward(p.vector, legs).focus)
    np.testing.assert_array_equal(forward(None, legs).focus, forward(NOMINAL, legs).focus)


# --- symmetry ---------------------------------------------------------------------------
def test_nominal_machine_is_symmetric_under_120_degree_rotation():
    rng = np.random.default_rng(7)
    legs = inverse(NOMINAL, *_workspace_targets(rng, 100)).legs
    res = forward(NOMINAL, legs)
    rolled = forward(NOMINAL, np.roll(legs, 1, axis=1))   # (s3, s1, s2): leg i -> i + 1
    c, s = math.cos(120 * DEG), math.sin(120 * DEG)
    Rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    np.testing.assert_allclose(rolled.focus, res.focus @ Rz.T, atol=1e-9)
    np.testing.assert_allclose(rolled.axis, res.axis @ Rz.T, atol=1e-12)
    np.testing.assert_allclose(rolled.vertices, np.roll(res.vertices @ Rz.T, 1, axis=1),
                               atol=1e-9)
    # IK: rotating the axis by 120 deg cycles the legs
    ik = inverse(NOMINAL, res.focus[:, 2], res.axis)
    ik_rot = inverse(NOMINAL, res.focus[:, 2], res.axis @ Rz.T)
    np.testing.assert_allclose(ik_rot.legs, np.roll(ik.legs, 1, axis=1), atol=1e-9)


def test_level_nominal_pose_has_no_parasitic_motion():
    res = forward(NOMINAL, [[850.0] * 3])
    np.testing.assert_allclose(res.axis[0], [0, 0, 1], atol=1e-15)
    np.testing.assert_allclose(res.focus[0, :2], [0, 0], atol=1e-12)


# --- edge poses and limits --------------------------------------------------------------
def test_tilt_20_deg_everywhere_is_reachable_on_both_planes():
    rng = np.random.default_rng(8)
    p = ParameterSet.random(rng)
    az = np.arange(0.0, 360.0, 1.1) * DEG
    for z in (1015.0, 1215.0):
        ik = inverse(p, z, axis_from_tilt_azimuth(20 * DEG, az))
        assert ik.ok.all(), [m for m in ik.messages if m][:3]
        assert (ik.legs > 730).all() and (ik.legs < 1040).all()
        fk = forward(p, ik.legs, limits=MachineLimits())
        assert fk.ok.all()
        np.testing.assert_allclose(fk.tilt, 20 * DEG, atol=1e-11)


def test_stroke_limits_are_flagged_but_the_pose_is_kept():
    lim = MachineLimits()
    res = forward(NOMINAL, [[730.0, 730.0, 730.0], [1040.0, 1040.0, 1040.0],
                            [729.9, 780.0, 780.0], [1000.0, 1040.5, 1010.0]], limits=lim)
    assert res.status.tolist() == [0, 0, Status.OUT_OF_STROKE, Status.OUT_OF_STROKE]
    assert 'leg 1 input 729.9000 mm below stroke_min 730 mm' in res.messages[2]
    assert 'leg 2' in res.messages[3] and 'stroke_max 1040' in res.messages[3]
    assert np.isfinite(res.focus).all()
    # without limits the same rows are plain geometry
    assert forward(NOMINAL, res.legs).ok.all()


def test_ik_flags_stroke_tilt_and_table_per_row():
    lim = MachineLimits()
    k = axis_from_tilt_azimuth(np.array([10.0, 25.0, 10.0, 5.0]) * DEG, 0.0)
    ik = inverse(NOMINAL, [1015.0, 1015.0, 1400.0, 1015.0], k,
                 target_xy=[[0, 0], [0, 0], [0, 0], [-200.0, 0.0]], limits=lim)
    assert ik.status[0] == 0
    assert ik.status[1] & Status.TILT_LIMIT and 'tilt 25.0000 deg' in ik.messages[1]
    assert ik.status[2] == Status.OUT_OF_STROKE and 'stroke_max' in ik.messages[2]
    assert ik.status[3] == Status.TABLE_TRAVEL and 'table offset x' in ik.messages[3]
    assert np.isfinite(ik.legs).all()
    assert inverse(NOMINAL, 1015.0, k[1], limits=None).ok.all()


def test_fk_flags_tilt_limit():
    res = forward(NOMINAL, [[760.0, 900.0, 900.0]], limits=MachineLimits())
    assert res.status[0] == Status.TILT_LIMIT
    assert 'exceeds tilt_max 21.0000 deg' in res.messages[0]


def test_crossed_assembly_mode_is_not_taken_for_the_machine_branch():
    # (700, 850, 900) closes only with every spherical joint past the machine axis
    # (psi ~ 110 deg, platform turned ~180 deg): legs lean inwards, K_z > 0, yet it is
    # another assembly mode; it must not be reported as a pose.
    res = forward(NOMINAL, [[700.0, 850.0, 900.0]] * 20)
    assert (res.status & (Status.NOT_CONVERGED | Status.OFF_BRANCH) != 0).all()
    assert np.isnan(res.focus).all()


def test_fk_without_assembly_is_flagged_with_nan_not_a_wrong_branch():
    res = forward(NOMINAL, [[850.0, 1200.0, 850.0], [800.0, 850.0, 900.0], [10.0, 10.0, 10.0]])
    assert res.status[0] & Status.NOT_CONVERGED and res.status[2] != 0
    assert res.status[1] == 0
    assert np.isnan(res.focus[[0, 2]]).all() and np.isfinite(res.focus[1]).all()
    assert 'no assembly' in res.messages[0]
    assert res.ok.tolist() == [False, True, False]


def test_ik_unreachable_axis_is_flagged():
    ik = inverse(NOMINAL, 1015.0, [[0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    assert (ik.status != 0).all()
    assert (ik.status & (Status.NO_SOLUTION | Status.OFF_BRANCH) != 0).all()
    assert np.isnan(ik.legs).all()
    assert all(ik.messages)


# --- bad inputs -------------------------------------------------------------------------
@pytest.mark.parametrize('legs, match', [
    ([800.0, np.nan, 900.0], r'legs\[0, 1\] is nan'),
    ([[800.0, 850.0, np.inf]], r'legs\[0, 2\] is inf'),
    ([800.0, 850.0], r'shape \(N, 3\)'),
    (np.zeros((2, 3, 1)), r'shape \(N, 3\)'),
    ('abc', 'expected numbers'),
])
def test_fk_bad_legs(legs, match):
    with pytest.raises(ValueError, match=match):
        forward(NOMINAL, legs)


def test_bad_params_and_geometry():
    with pytest.raises(ValueError, match='params'):
        forward(np.zeros(20), [800.0, 800.0, 800.0])
    with pytest.raises(ValueError, match='dl1'):
        forward(np.r_[np.zeros(12), np.nan, np.zeros(8)], [800.0, 800.0, 800.0])
    with pytest.raises(ValueError, match='geometry'):
        forward(NOMINAL, [800.0, 800.0, 800.0], geometry={'base_radius': 200})


def test_ik_bad_inputs():
    with pytest.raises(ValueError, match='unit vector'):
        inverse(NOMINAL, 1015.0, [0.0, 0.1, 0.9])
    with pytest.raises(ValueError, match=r'height\[1\] is nan'):
        inverse(NOMINAL, [1015.0, np.nan], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match='row counts'):
        inverse(NOMINAL, [1015.0, 1100.0], [[0.0, 0.0, 1.0]] * 3)
    with pytest.raises(ValueError, match='target_xy'):
        inverse(NOMINAL, 1015.0, [0.0, 0.0, 1.0], target_xy=[1.0, 2.0, 3.0])


def test_broadcasting_of_ik_inputs():
    ik = inverse(NOMINAL, [1015.0, 1100.0, 1215.0], [0.0, 0.0, 1.0], target_xy=[5.0, -5.0])
    assert ik.legs.shape == (3, 3) and ik.table_offset.shape == (3, 2)
    np.testing.assert_allclose(ik.table_offset, [[-5.0, 5.0]] * 3, atol=1e-9)


def test_status_names():
    assert STATUS_NAMES[0] == 'OK' and STATUS_NAMES[8] == 'OUT_OF_STROKE'
    assert status_name(Status.OUT_OF_STROKE | Status.TILT_LIMIT) == 'OUT_OF_STROKE|TILT_LIMIT'
    assert status_name(0) == 'OK'


def test_tilt_azimuth_round_trip():
    t = np.array([0.0, 5.0, 20.0]) * DEG
    a = np.array([0.0, 181.0, 359.0]) * DEG
    tt, aa = tilt_azimuth_from_axis(axis_from_tilt_azimuth(t, a))
    np.testing.assert_allclose(tt, t, atol=1e-12)
    np.testing.assert_allclose(aa[1:], a[1:], atol=1e-12)


def test_other_machine_of_the_family():
    g = Geometry(base_radius=250.0, platform_radius=150.0, focus_offset=300.0)
    ik = inverse(NOMINAL, 1100.0, axis_from_tilt_azimuth(15 * DEG, 1.0), geometry=g,
                 limits=None)
    fk = forward(NOMINAL, ik.legs, geometry=g)
    np.testing.assert_allclose(fk.focus, ik.focus, atol=1e-9)
    assert fk.focus[0, 2] == pytest.approx(1100.0, abs=1e-9)


def test_row_by_row_and_block_paths_classify_alike():
    legs = np.array([[800.0, 850.0, 900.0], [729.0, 780.0, 780.0], [760.0, 900.0, 900.0],
                     [850.0, 1200.0, 850.0], [1000.0, 1045.0, 1000.0], [700.0, 1300.0, 700.0]])
    lim = MachineLimits()
    few = [forward(NOMINAL, row, limits=lim) for row in legs]
    many = forward(NOMINAL, np.tile(legs, (10, 1)), limits=lim)
    assert [int(r.status[0]) for r in few] == many.status[:6].tolist()

    def reasons(message):   # the last Newton step of a diverging row is not reproducible
        return message.split(' (last step')[0]

    assert [reasons(r.messages[0]) for r in few] == [reasons(m) for m in many.messages[:6]]
    assert many.status[5] == Status.NOT_CONVERGED | Status.OUT_OF_STROKE
    np.testing.assert_array_equal(np.isnan(many.focus[:6, 0]),
                                  [np.isnan(r.focus[0, 0]) for r in few])


def test_branch_verdicts_agree_with_a_multistart_generic_solver():
    """Where FK finds no pose, scipy from 40 random starts (psi 90-110 deg, every pose
    whose joints have not crossed the axis) finds none on the branch either;
    where it finds one, it is the only one on the branch."""
    from scipy.optimize import root

    rng = np.random.default_rng(11)
    p = ParameterSet.random(rng)
    v = p.values
    th = np.radians([0.0, 120.0, 240.0])
    A = np.stack([200 * np.cos(th) + v[0:9:3], 200 * np.sin(th) + v[1:9:3], v[2:9:3]], axis=1)
    phi = th + v[15:18]
    u = np.stack([np.cos(phi), np.sin(phi), np.zeros(3)], axis=1)
    side = math.sqrt(3.0) * 140.0 + v[9:12]
    legs = rng.uniform(730.0, 1040.0, (40, 3))
    res = forward(p, legs)

    def closure(psi, L):
        a = A + L[:, None] * (np.cos(psi)[:, None] * u + np.sin(psi)[:, None] * [0, 0, 1])
        return np.linalg.norm(a - np.roll(a, -1, axis=0), axis=1) - side, a

    for r in range(len(legs)):
        L = legs[r] + v[12:15]
        found = []
        for x0 in rng.uniform(np.radians(90.0), np.radians(110.0), (40, 3)):
            sol = root(lambda x: closure(x, L)[0], x0)
            g, a = closure(sol.x, L)
            h = ((a - A) * u).sum(axis=1)
            k_z = np.cross(a[1] - a[0], a[2] - a[0])[2]
            if (sol.success and np.abs(g).max() < 1e-6 and (h < 0).all() and k_z > 0
                    and ((a - A)[:, 2] > 0).all() and ((a * u).sum(axis=1) > 0).all()):
                found.append(a)
        if res.ok[r]:
            assert found, r
            for a in found:
                np.testing.assert_allclose(a, res.vertices[r], atol=1e-6)
        else:
            assert not found, (r, legs[r], res.messages[r])
