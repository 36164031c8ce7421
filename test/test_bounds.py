"""Physical bounds at every library entry point: BoundsError naming the field and bound."""
import math
import subprocess
import sys

import numpy as np
import pytest

from rps_calib.calibration.campaign.measurements import MeasurementSet, PoseDesign
from rps_calib.calibration.planning.design import random_design
from rps_calib.model.bounds import BoundsError, check_magnitude, LENGTH_MAX
from rps_calib.model.geometry import Geometry, MachineLimits
from rps_calib.model.kinematics import axis_from_tilt_azimuth, forward, home_legs, inverse
from rps_calib.model.parameters import ParameterSet

UP = [0.0, 0.0, 1.0]


@pytest.mark.parametrize('legs', [[1e200, 800.0, 800.0], [[800.0, 800.0, 800.0]] * 3
                                  + [[800.0, -1e200, 800.0]], [10 ** 400, 800, 800]])
def test_forward_refuses_huge_legs_naming_the_field(legs):
    with pytest.raises(BoundsError, match=r'legs.*bound ±10000 mm'):
        forward(None, legs)


def test_inverse_and_home_refuse_huge_heights_targets_and_params():
    with pytest.raises(BoundsError, match='height.*bound'):
        inverse(None, 1e200, UP)
    with pytest.raises(BoundsError, match='target_xy.*bound'):
        inverse(None, 1015.0, UP, [1e300, 0.0])
    with pytest.raises(BoundsError, match='axis.*bound'):
        inverse(None, 1015.0, [0.0, 1e300, 1.0])
    with pytest.raises(BoundsError, match='height.*bound'):
        home_legs(None, -1e18)
    vector = np.zeros(21)
    vector[12] = 1e163                       # dl1 = 1e160 m
    with pytest.raises(BoundsError, match="'dl1'.*bound ±1000 mm"):
        forward(vector, [800.0, 800.0, 800.0])


def test_parameter_sets_geometry_and_limits_are_bounded():
    with pytest.raises(BoundsError, match="'dl1'"):
        ParameterSet.from_dict({'dl1': 1e163})
    with pytest.raises(BoundsError, match="'a2'"):
        ParameterSet.from_dict({'a2': 1e6})              # degrees
    with pytest.raises(BoundsError, match='base_radius'):
        Geometry(base_radius=1e300)
    with pytest.raises(BoundsError, match='stroke_max'):
        MachineLimits(stroke_max=1e300)


def test_measurement_sets_and_designs_are_bounded():
    with pytest.raises(BoundsError, match='legs'):
        MeasurementSet.from_arrays([1015.0], ['home'], [[1e200] * 3], [[0.0, 0.0]])
    with pytest.raises(BoundsError, match='table_xy'):
        MeasurementSet.from_arrays([1015.0, 1015.0], ['home', 'pose'], [[800.0] * 3] * 2,
                                   [[0.0, 0.0], [1e200, 0.0]])
    with pytest.raises(BoundsError, match='azimuth'):
        PoseDesign([1015.0], [0.1], [1e300])
    with pytest.raises(BoundsError, match='plane'):
        random_design(3, planes=(1e200,))
    with pytest.raises(BoundsError, match='poses'):
        random_design(10 ** 12)


def test_values_in_bounds_still_work_and_messages_stay_short():
    assert forward(None, [800.0, 850.0, 900.0]).ok[0]
    assert inverse(None, 1015.0, axis_from_tilt_azimuth(math.radians(20.0), 0.0)).ok[0]
    with pytest.raises(BoundsError) as err:
        check_magnitude('legs', [1.2345678901234567e250], LENGTH_MAX, 'mm')
    assert len(str(err.value)) < 80


def test_cli_fk_of_huge_legs_exits_2_naming_the_field():
    run = subprocess.run([sys.executable, '-m', 'rps_calib.cli', 'fk', '1e200', '800', '800'],
                         capture_output=True, text=True, timeout=60)
    assert run.returncode == 2, run.stderr
    assert 'Traceback' not in run.stderr and 'legs' in run.stderr


def test_collect_measurements_goal_with_a_huge_azimuth_or_plane_is_invalid():
    from rps_calib_msgs.action import CollectMeasurements

    from rps_calib.nodes.campaign_action import check_campaign

    goal = CollectMeasurements.Goal(plane_z=[1.015], tilt=[0.1], azimuth=[1e300])
    assert 'azimuth[0] = 1e+300 rad is outside the bound' in check_campaign(
        goal, MachineLimits())
    goal = CollectMeasurements.Goal(plane_z=[1e200], tilt=[0.1], azimuth=[0.0])
    assert 'plane_z[0]' in check_campaign(goal, MachineLimits())
    goal = CollectMeasurements.Goal(plane_z=[1.015], tilt=[0.1], azimuth=[3.0])
    assert check_campaign(goal, MachineLimits()) == ''
