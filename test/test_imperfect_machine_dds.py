"""A campaign over DDS on an imperfect machine (config/machine_realistic.yaml: actuator
repeatability and backlash on legs and table, leg scale errors, probe scatter) agrees
record for record with the offline simulation of the same machine and seeds: the
procedure (:func:`procedure.run_campaign`) on
:class:`~rps_calib.calibration.campaign.machine_sim.SimulatedMachine` with the driver's
imperfection generator (``default_rng([noise_seed, 14])``) and the operator's
(``default_rng(noise_seed)``).

The driver applies the table's imperfections too (the ground truth and the probe see the
table where it really is, the encoders read the command), and the simulated operator
corrects its jog where the table lands off its command, like the offline operator.
"""
import node_harness
import numpy as np
from rps_calib_msgs.action import CollectMeasurements
from rps_calib_msgs.msg import Measurement

from rps_calib import handoff
from rps_calib.calibration.campaign import procedure
from rps_calib.calibration.planning.design import make_design
from rps_calib.calibration.campaign.machine_sim import SimulatedMachine
from rps_calib.io.machine_file import load_machine_file
from rps_calib.model.parameters import ParameterSet
from rps_calib.nodes.conversions import measurements_from_msgs

MACHINE = load_machine_file('config/machine_realistic.yaml')
POSES = make_design(6, 'doptimal', (1015.0, 1215.0))


def _offline(records, exact_machine=False):
    m = MACHINE
    sim = SimulatedMachine(m.parameters, m.geometry, m.limits, m.planes, m.contact_tolerance,
                           m.probe_travel, m.operator_noise,
                           np.random.default_rng(m.noise_seed), legs=m.initial_legs,
                           table=m.initial_table,
                           imperfections=None if exact_machine else m.imperfections,
                           actuator_rng=np.random.default_rng([m.noise_seed, 14]))
    poses = [procedure.PoseSpec(z, t, a)
             for z, t, a in zip(POSES.plane_z, POSES.tilt, POSES.azimuth)]
    out = procedure.run_campaign(sim, ParameterSet.nominal(), poses, m.geometry, m.limits,
                                 procedure.ProbeSettings(),
                                 lambda *row: records.append(row), legs=m.initial_legs)
    assert out.status == 'done' and not out.failed, out.reasons
    return sim


def test_dds_campaign_agrees_record_for_record_with_the_offline_simulation(tmp_path):
    assert not MACHINE.imperfections.is_zero
    assert any(MACHINE.imperfections.table_backlash)
    key_file = handoff.ensure_key(tmp_path / 'keys' / 'handoff.key')
    with node_harness.Harness(tmp_path, offset=59, timeout=60.0) as h:
        measurements = h.collect(Measurement, '/rps/measurements')
        machine_file = str(MACHINE.source)
        h.start('driver', machine_file=machine_file, time_scale=50.0)
        h.start('operator_sim', machine_file=machine_file)
        h.start('controller', state_dir=str(tmp_path / 'state'), key_file=str(key_file))
        collect = h.action_client(CollectMeasurements, '/rps/collect_measurements')
        goal = CollectMeasurements.Goal(campaign_id='imperfect',
                                        plane_z=[z * 1e-3 for z in POSES.plane_z],
                                        tilt=list(POSES.tilt), azimuth=list(POSES.azimuth))
        _, result, _ = h.run_goal(collect, goal, timeout=120.0)
        assert result.result.error_code == CollectMeasurements.Result.SUCCESSFUL, \
            result.result.error_string
        h.wait_for(lambda: len(measurements) >= result.result.records, 'the records')
        dds = measurements_from_msgs(list(measurements))
        h.check_alive()
    offline = []
    _offline(offline)
    assert len(offline) == len(dds) == len(POSES) + 2
    legs = np.array([row[3] for row in offline])
    table = np.array([row[4] for row in offline])
    # Legs on the encoder grid (0.1 µm): equal; the table through the SI messages.
    assert np.abs(dds.legs - legs).max() <= 1e-6, np.abs(dds.legs - legs).max()
    assert np.abs(dds.table_xy - table).max() <= 1e-6, np.abs(dds.table_xy - table).max()
    assert list(dds.plane_z) == [row[2] for row in offline]
    assert not np.isnan(dds.legs).any()
    # ... and the imperfections matter at that scale: the exact machine records otherwise.
    exact = []
    _offline(exact, exact_machine=True)
    assert np.abs(dds.table_xy - np.array([row[4] for row in exact])).max() > 1e-3


def test_the_offline_operator_corrects_the_table_it_sees_land_off_its_command():
    records = []
    sim = _offline(records)
    # The table's backlash and repeatability moved it off its command ...
    actual = sim.state.actual(sim.legs, sim.table)[1]
    assert 1e-3 < np.abs(actual - sim.table).max() < 0.1
    # ... and the last alignment still puts the mark within the tolerance of its aim.
    assert sim.goals > 0 and len(records) == len(POSES) + 2
