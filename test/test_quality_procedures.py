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


def test_procedure_and_batch_simulation_of_an_imperfect_machine_agree_in_distribution():
    """The procedure on SimulatedMachine (what the driver does, goal by goal) and the batch
    simulation (``simulate_campaign``) of config/machine_realistic.yaml draw differently,
    so they agree in distribution only: the records' x, y errors about the exact model
    (operator noise + imperfections) have the same spread (F-test at 1 %), the touch
    heights the same mean within 5 µm."""
    from scipy import stats

    from rps_calib.calibration.campaign import procedure
    from rps_calib.calibration.planning.design import make_design
    from rps_calib.calibration.campaign.simulation import simulate_campaign
    from rps_calib.model import forward
    m = load_machine_file('config/machine_realistic.yaml')
    design = make_design(40, 'doptimal', (1015.0, 1215.0))
    sim = SimulatedMachine(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                           m.probe_travel, m.operator_noise, np.random.default_rng(5),
                           legs=m.initial_legs, imperfections=m.imperfections,
                           actuator_rng=np.random.default_rng(6))
    rows = []
    poses = [procedure.PoseSpec(z, t, a)
             for z, t, a in zip(design.plane_z, design.tilt, design.azimuth)]
    procedure.run_campaign(sim, ParameterSet.nominal(), poses, m.geometry, m.limits,
                           SETTINGS, lambda *row: rows.append(row))
    batch = simulate_campaign(m.parameters, design, m.operator_noise,
                              np.random.default_rng(7), m.geometry, m.limits,
                              imperfections=m.imperfections).measurements

    def errors(plane, kind, legs, table):
        focus = forward(m.parameters, np.asarray(legs, float), m.geometry).focus
        home = {z: focus[i] for i, z in enumerate(plane) if kind[i] == 0}
        pose = [i for i in range(len(plane)) if kind[i] == 1]
        xy = [table[i] - (focus[i, :2] - home[plane[i]][:2]) for i in pose]
        return np.ravel(xy), np.array([focus[i, 2] - plane[i] for i in pose])

    xy_a, z_a = errors([r[2] for r in rows], [r[0] for r in rows],
                       [r[3] for r in rows], [r[4] for r in rows])
    xy_b, z_b = errors(batch.plane_z, (~batch.is_home).astype(int), batch.legs,
                       batch.table_xy)
    # the same design pose per record: the procedure's pose indices, the batch's order
    index_a = [r[1] for r in rows if r[0] == 1]
    index_b = [i for z in dict.fromkeys(design.plane_z) for i in
               np.flatnonzero(design.plane_z == z)]
    assert sorted(index_a) == sorted(index_b) == list(range(len(design)))
    f = np.var(xy_a, ddof=1) / np.var(xy_b, ddof=1)
    p = 2 * min(stats.f.cdf(f, xy_a.size - 1, xy_b.size - 1),
                stats.f.sf(f, xy_a.size - 1, xy_b.size - 1))
    assert p > 0.01, (f, p)
    assert 0.1 < np.std(xy_a) < 0.3                # the operator's 0.2 mm dominates
    # Touch heights: the leg scale errors give each pose its own (up to 0.1 mm); paired by
    # pose the two differ by the random parts only (probe 0.01 mm, legs 0.005 mm).
    dz = (np.array(z_a)[np.argsort(index_a)] - np.array(z_b)[np.argsort(index_b)])
    assert np.std(z_a) > 0.02 and np.std(dz) < 0.03, (np.std(z_a), np.std(dz))
    assert abs(dz.mean()) < 3 * dz.std(ddof=1) / np.sqrt(dz.size) + 1e-3, dz.mean()
