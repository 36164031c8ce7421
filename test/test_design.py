"""Pose designs: the paper's random poses and the information-optimal ones."""
import numpy as np
import pytest

from rps_calib.calibration.planning.design import (candidate_pool, information_blocks, make_design,
                                                   optimal_design, random_design)
from rps_calib.model.geometry import MachineLimits
from rps_calib.model.kinematics import inverse
from rps_calib.model.parameters import ParameterSet


def test_random_design_is_the_papers():
    design = random_design(1000, planes=(1015.0, 1215.0), rng=np.random.default_rng(0))
    assert len(design) == 1000
    assert design.plane_z[:4].tolist() == [1015.0, 1215.0, 1015.0, 1215.0]
    assert 0.0 <= design.tilt_deg.min() and design.tilt_deg.max() <= 20.0
    assert 0.0 <= design.azimuth_deg.min() and design.azimuth_deg.max() < 360.0
    assert abs(design.tilt_deg.mean() - 10.0) < 1.0
    assert design.comments[0].startswith('method: random, poses: 1000')


def _logdet(design, z_weight=10.0):
    blocks, home, _ = information_blocks(design, z_weight=z_weight)
    info = home.T @ home + np.einsum('cik,cil->kl', blocks, blocks)
    return np.linalg.slogdet(info)[1]


@pytest.mark.parametrize('method', ['doptimal', 'ioptimal'])
def test_optimal_designs_are_reachable_distinct_and_informative(method):
    planes = (1015.0, 1215.0)
    design = optimal_design(24, planes=planes, method=method)
    assert len(design) == 24 and set(design.planes) == set(planes)
    assert design.comments[0] == f'method: {method}, poses: 24, planes: 1015,1215'
    keys = set(zip(design.plane_z, np.round(design.tilt_deg, 6),
                   np.round(design.azimuth_deg, 6)))
    assert len(keys) == 24
    ik = inverse(ParameterSet.nominal(), design.plane_z, design.axes, limits=MachineLimits())
    assert ik.ok.all()
    assert design.tilt_deg.max() <= 20.0 + 1e-9
    # Much more information than the paper's random poses of the same count.
    randoms = [_logdet(random_design(24, planes, np.random.default_rng(s))) for s in range(5)]
    assert _logdet(design) > max(randoms) + 5.0


def test_candidate_pool_respects_limits():
    pool = candidate_pool((1015.0, 1215.0))
    assert len(pool) > 500
    ik = inverse(ParameterSet.nominal(), pool.plane_z, pool.axes, limits=MachineLimits())
    assert ik.ok.all()
    assert ik.legs.max() <= MachineLimits().stroke_max - 5.0


def test_bad_design_requests_are_refused():
    with pytest.raises(ValueError, match='poses'):
        random_design(0)
    with pytest.raises(ValueError, match='planes'):
        random_design(3, planes=())
    with pytest.raises(ValueError, match='method'):
        make_design(3, method='sobol')
    with pytest.raises(ValueError, match='only'):
        optimal_design(100000, planes=(1015.0,))
