"""Qualification and acceptance test run on a machine interface (the controller's steps),
here the ROS-free simulated machine; the DDS runs are in test_nodes_quality.py."""
import numpy as np
import pytest

from rps_calib.calibration.quality.acceptance import run_acceptance
from rps_calib.calibration.campaign.machine_sim import SimulatedMachine, true_focus
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.calibration.campaign.procedure import ProbeSettings
from rps_calib.calibration.quality.qualification import qualify, run_qualification
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.parameters import ParameterSet

MACHINE = load_machine_file('config/machine_demo.yaml')
SETTINGS = ProbeSettings()


def _sim(noise=MACHINE.operator_noise, seed=3):
    m = MACHINE
    return SimulatedMachine(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                            m.probe_travel, noise, np.random.default_rng(seed))


def _truth(sim):
    """Ground truth after a move: the table point under the true focus and F_z (mm)."""
    def read(_moved):
        focus = true_focus(sim.parameters, sim.legs, sim.geometry)[0]
        return np.r_[focus[:2] - sim.table, focus[2]]
    return read


def test_qualification_on_a_machine_estimates_the_operator_noise():
    sim = _sim()
    data = run_qualification(sim, ParameterSet.nominal(), repeats=12,
                             geometry=MACHINE.geometry, limits=MACHINE.limits,
                             settings=SETTINGS)
    q = qualify(data, geometry=MACHINE.geometry)
    sigma = MACHINE.operator_noise.std
    assert q.alignment_ci[0] < sigma < q.alignment_ci[1]
    # exact probe: the touch-off resolution only (0.5 µm steps, 0.1 µm encoder)
    assert q.probe_repeatability < 0.002
    assert list(data.directions[:4]) == [1.0, -1.0, 1.0, -1.0]


def test_acceptance_on_a_machine_measures_the_true_accuracy_within_its_uncertainty():
    sim = _sim(NoiseModel('gauss', 0.01))
    data = run_qualification(sim, ParameterSet.nominal(), repeats=6,
                             geometry=MACHINE.geometry, limits=MACHINE.limits,
                             settings=SETTINGS)
    q = qualify(data, geometry=MACHINE.geometry)
    result = run_acceptance(sim, ParameterSet.nominal(), q, (1015.0,), 3, MACHINE.geometry,
                            MACHINE.limits, SETTINGS, truth=_truth(sim))
    assert len(result.poses) == 5 and result.verdict == 'fail'
    for pose in result.poses:
        assert pose['true']['ap'] > 1.0                      # the nominal model misses
        assert pose['measured']['ap'] == pytest.approx(pose['true']['ap'], abs=0.05)
    assert 'FAIL' in result.findings['summary']
    calibrated = run_acceptance(sim, MACHINE.parameters, q, (1015.0,), 3, MACHINE.geometry,
                                MACHINE.limits, SETTINGS, truth=_truth(sim))
    assert calibrated.verdict == 'pass'
    assert all(p['true']['ap'] < 1e-3 for p in calibrated.poses)


def test_simulate_campaign_records_what_the_procedure_records_with_the_same_seeds():
    """One simulated procedure: ``simulate_campaign`` (the studies' and the CLI's) gives
    record for record what :func:`procedure.run_campaign` records on
    :class:`SimulatedMachine` (what the driver does, goal by goal) for
    config/machine_realistic.yaml with the same generator, and the imperfections matter."""
    from rps_calib.calibration.campaign import procedure
    from rps_calib.calibration.campaign.simulation import simulate_campaign
    from rps_calib.calibration.planning.design import make_design
    m = load_machine_file('config/machine_realistic.yaml')
    design = make_design(12, 'doptimal', (1015.0, 1215.0))
    rng = np.random.default_rng(5)                    # one generator, as simulate_campaign
    sim = SimulatedMachine(m.parameters, m.geometry, m.limits,
                           [(z, z) for z in (1015.0, 1215.0)], m.contact_tolerance,
                           m.probe_travel, m.operator_noise, rng,
                           imperfections=m.imperfections, actuator_rng=rng)
    rows = []
    poses = [procedure.PoseSpec(z, t, a)
             for z, t, a in zip(design.plane_z, design.tilt, design.azimuth)]
    procedure.run_campaign(sim, ParameterSet.nominal(), poses, m.geometry, m.limits,
                           SETTINGS, lambda *row: rows.append(row), legs=sim.legs.copy())
    campaign = simulate_campaign(m.parameters, design, m.operator_noise,
                                 np.random.default_rng(5), m.geometry, m.limits,
                                 imperfections=m.imperfections)
    batch = campaign.measurements
    assert len(rows) == len(batch) == len(design) + 2 and campaign.skipped == ()
    np.testing.assert_array_equal(batch.legs, np.array([r[3] for r in rows]))
    np.testing.assert_array_equal(batch.table_xy, np.array([r[4] for r in rows]))
    assert list(batch.plane_z) == [r[2] for r in rows]
    assert list(campaign.pose_index) == [r[1] for r in rows]
    exact = simulate_campaign(m.parameters, design, m.operator_noise,
                              np.random.default_rng(5), m.geometry, m.limits).measurements
    assert np.abs(exact.table_xy - batch.table_xy).max() > 1e-3
