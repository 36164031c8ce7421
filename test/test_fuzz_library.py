"""Fuzzing the library's entry points with hypothesis: only documented errors, no hang.

Inputs mix numbers a machine can have with NaN, infinities, 1e300 and integers of
hundreds of digits, wrong shapes and wrong types. Every entry point must answer or raise
its documented error type (ValueError, which BoundsError and KinematicsError are), never
an ``OverflowError``, ``TypeError``, ``IndexError`` or a floating-point trap; a hang is
caught by pytest-timeout. No hypothesis database is written (``database=None``).
"""
import math
import warnings

from hypothesis import HealthCheck, given, settings, strategies as st
import numpy as np
import pytest

from rps_calib.calibration.planning.design import make_design, random_design
from rps_calib.calibration.campaign.measurements import MeasurementSet, PoseDesign
from rps_calib.io.machine_file import machine_from_dict
from rps_calib.model.kinematics import forward, home_legs, inverse
from rps_calib.model.parameters import PARAM_NAMES, ParameterSet

#: Examples per test (the whole module is a few thousand cases, well under a minute).
EXAMPLES = 400
FUZZ = settings(max_examples=EXAMPLES, deadline=None, database=None,
                suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])

#: Numbers: mostly plausible (mm), with the extremes an attacker sends.
PLAUSIBLE = st.floats(-2000.0, 2000.0)
EXTREME = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                    st.sampled_from([1e200, -1e200, 1e308, 5e-324, 1e16, -0.0]),
                    st.integers(-10 ** 400, 10 ** 400))
NUMBER = st.one_of(PLAUSIBLE, PLAUSIBLE, st.floats(700.0, 1100.0), EXTREME)
JUNK = st.one_of(st.none(), st.text(max_size=8), st.booleans(),
                 st.lists(st.integers(), max_size=3))
VALUE = st.one_of(NUMBER, NUMBER, NUMBER, JUNK)


def rows(width, max_rows=6, element=NUMBER):
    """Lists of ``width``-lists of numbers, sometimes a single row, sometimes ragged."""
    good = st.lists(st.lists(element, min_size=width, max_size=width), min_size=1,
                    max_size=max_rows)
    return st.one_of(good, good, st.lists(element, min_size=width, max_size=width),
                     st.lists(st.lists(element, max_size=width + 1), max_size=3), JUNK)


def params_arg():
    """The ``params`` argument: None, a vector (sometimes extreme) or junk."""
    vector = st.lists(st.one_of(st.floats(-3.0, 3.0), st.floats(-0.01, 0.01), EXTREME),
                      min_size=21, max_size=21)
    return st.one_of(st.none(), st.none(), vector, st.lists(st.floats(), max_size=22), JUNK)


def _only_documented(call):
    """Run ``call``; a ValueError is documented, anything else fails the test."""
    with warnings.catch_warnings():
        warnings.simplefilter('ignore', RuntimeWarning)
        try:
            return call()
        except ValueError:
            return None


@FUZZ
@given(params=params_arg(), legs=rows(3))
def test_forward(params, legs):
    result = _only_documented(lambda: forward(params, legs))
    if result is not None:
        assert len(result.status) == len(result.focus)
        ok = result.status == 0
        assert np.isfinite(result.focus[ok]).all()


@FUZZ
@given(params=params_arg(), height=st.one_of(NUMBER, st.lists(NUMBER, max_size=4)),
       axis=rows(3, 4, st.one_of(st.floats(-1.5, 1.5), EXTREME)),
       target=st.one_of(st.none(), rows(2, 4)))
def test_inverse(params, height, axis, target):
    result = _only_documented(lambda: inverse(params, height, axis, target))
    if result is not None:
        ok = result.status == 0
        assert np.isfinite(result.legs[ok]).all()


@FUZZ
@given(params=params_arg(), height=st.one_of(NUMBER, st.floats(900.0, 1300.0), JUNK))
def test_home_legs(params, height):
    legs = _only_documented(lambda: home_legs(params, height))
    if legs is not None:
        assert legs.shape == (3,) and np.isfinite(legs).all()


@FUZZ
@given(data=st.one_of(st.dictionaries(st.sampled_from(PARAM_NAMES + ('bogus',)), VALUE,
                                      max_size=6), JUNK),
       vector=st.lists(VALUE, max_size=22))
def test_parameter_sets(data, vector):
    made = _only_documented(lambda: ParameterSet.from_dict(data))
    if made is not None:
        assert np.isfinite(made.values).all()
        assert ParameterSet.from_dict(made.to_dict()) == made
    made = _only_documented(lambda: ParameterSet(vector))
    if made is not None:
        assert np.isfinite(made.values).all()


@FUZZ
@given(n=st.integers(1, 5), plane=st.one_of(st.just(1015.0), NUMBER),
       legs=rows(3, 5), table=rows(2, 5), kinds=st.lists(
           st.sampled_from(['home', 'pose', 'HOME', 'other', '']), min_size=1, max_size=5))
def test_measurement_sets(n, plane, legs, table, kinds):
    records = _only_documented(lambda: MeasurementSet.from_arrays(
        [plane] * len(kinds), kinds, legs, table))
    if records is not None:
        assert len(records) == len(kinds)
        assert np.isfinite(records.legs).all() and np.isfinite(records.table_xy).all()


@FUZZ
@given(plane=st.lists(NUMBER, min_size=1, max_size=4),
       tilt=st.lists(st.one_of(st.floats(0.0, 1.6), EXTREME), min_size=1, max_size=4),
       azimuth=st.lists(st.one_of(st.floats(-7.0, 7.0), EXTREME), min_size=1, max_size=4),
       n=st.one_of(st.integers(-3, 30), st.floats(allow_nan=True), st.integers(10 ** 7, 10 ** 30),
                   JUNK),
       planes=st.one_of(st.lists(NUMBER, max_size=3), JUNK))
def test_pose_designs(plane, tilt, azimuth, n, planes):
    design = _only_documented(lambda: PoseDesign(plane, tilt, azimuth))
    if design is not None:
        assert np.isfinite(design.axes).all()
    design = _only_documented(lambda: random_design(n, planes, np.random.default_rng(0)))
    if design is not None:
        assert len(design) == n


def test_an_optimal_design_refuses_bad_counts_and_planes():
    for n, planes in ((0, (1015.0,)), (10 ** 12, (1015.0,)), (3, (1e300,)), (3, ())):
        with pytest.raises(ValueError):
            make_design(n, 'doptimal', planes)


MACHINE_KEYS = ('parameters', 'random', 'geometry', 'limits', 'speeds', 'planes',
                'operator_noise', 'noise_seed', 'probe', 'initial', 'bogus')
SUB_KEYS = ('seed', 'scale', 'base_radius', 'platform_radius', 'stroke_min', 'stroke_max',
            'tilt_max_deg', 'table_travel', 'leg', 'table', 'nominal', 'true',
            'contact_tolerance', 'travel', 'legs', 'd1x', 'a1', 'zf')
LEAF = st.one_of(VALUE, st.lists(NUMBER, max_size=4))
NESTED = st.one_of(LEAF, st.dictionaries(st.sampled_from(SUB_KEYS), LEAF, max_size=4),
                   st.lists(st.dictionaries(st.sampled_from(('nominal', 'true')), NUMBER,
                                            max_size=2), max_size=3))


@FUZZ
@given(data=st.one_of(st.dictionaries(st.sampled_from(MACHINE_KEYS), NESTED, max_size=5),
                      JUNK))
def test_machine_files(data):
    machine = _only_documented(lambda: machine_from_dict(data))
    if machine is not None:
        assert np.isfinite(machine.parameters.values).all()
        assert all(math.isfinite(z) for plane in machine.planes for z in plane)
