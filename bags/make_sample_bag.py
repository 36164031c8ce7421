"""Regenerate the sample bag ``bags/sample_campaign`` and its true parameters.

    python bags/make_sample_bag.py [--out DIR]        (after ``source env.sh``)

The campaign is simulated with the calibration core (``rps_calib.calibration.campaign.simulation``)
on a random machine drawn from docs/model.md's tolerances with seed ``MACHINE_SEED``:
its true parameters are written beside the bag as ``sample_campaign.truth.yaml``
(mm, degrees) and its pose design as ``sample_campaign.poses.csv``.  The
records follow the paper's procedure (home on the measuring plane, then
``POSES`` random poses, table-alignment noise ``NOISE``).  The bag is written
with the same :class:`rps_calib.io.bag.BagWriter` the ``recorder`` node uses,
with the topics and QoS of the node suite on a synthesized timeline (one
record every ``RECORD_PERIOD`` s, joint states at ``JOINT_STATE_RATE`` Hz, the
probe contact on change, the nominal parameter set latched at the start).  It
is not a recording over DDS; everything is seeded and the start time fixed,
so the output is the same on every run.
"""
import argparse
from pathlib import Path
import shutil

import numpy as np

from rps_calib.io.bag import BagWriter, DEFAULT, LATCHED, measurement_messages
from rps_calib.io.bag.campaign import (MEASUREMENT_TOPIC, MEASUREMENT_TYPE, PARAMETERS_TOPIC,
                                       PARAMETERS_TYPE)
from rps_calib.io.bag.codec import encode
from rps_calib.calibration.planning.design import random_design
from rps_calib.calibration.campaign.noise import NoiseModel
from rps_calib.model.parameters import ANGLE_PARAMS, PARAM_NAMES, ParameterSet
from rps_calib.calibration.campaign.simulation import simulate_campaign

NAME = 'sample_campaign'
MACHINE_SEED = 7
DESIGN_SEED = 11
NOISE_SEED = 13
POSES = 20
NOISE = 'gauss:0.2'
CAMPAIGN_ID = 'sample-0001'
START_NS = 1_767_225_600_000_000_000  # 2026-01-01T00:00:00Z
RECORD_PERIOD = 2.0  # s between records
JOINT_STATE_RATE = 5.0  # Hz
CONTACT_HOLD = 0.4  # s the probe touches the plane around each record


def _stamp(ns):
    return {'sec': ns // 1_000_000_000, 'nanosec': ns % 1_000_000_000}


def _parameters_message(params, ns):
    return {'header': {'stamp': _stamp(ns), 'frame_id': 'base'}, 'id': 'nominal',
            'source': 'nominal', 'created': _stamp(ns), 'names': list(PARAM_NAMES),
            'values': [v if name in ANGLE_PARAMS else v / 1000.0
                       for name, v in zip(PARAM_NAMES, params.vector)],
            'std_devs': []}


def _joint_states(records, times):
    """Leg and table positions (m): at rest around each record, moving linearly between."""
    legs = records.legs / 1000.0
    table = records.table_xy / 1000.0
    hold = int(CONTACT_HOLD * 1e9)
    out = []
    for t in range(times[0], times[-1] + 1, int(1e9 / JOINT_STATE_RATE)):
        k = min(int(np.searchsorted(times, t, side='right')) - 1, len(times) - 2)
        span = times[k + 1] - times[k] - 2 * hold
        fraction = float(np.clip((t - times[k] - hold) / span, 0.0, 1.0))
        legs_t = legs[k] + fraction * (legs[k + 1] - legs[k])
        table_t = table[k] + fraction * (table[k + 1] - table[k])
        out.append((t, {'header': {'stamp': _stamp(t), 'frame_id': 'base'},
                        'name': ['leg1', 'leg2', 'leg3', 'table_x', 'table_y'],
                        'position': [*map(float, legs_t), *map(float, table_t)],
                        'velocity': [], 'effort': []}))
    return out


def _commanded_axes(design, campaign):
    """Commanded tilt and azimuth (rad) per record: 0 for home rows, the design's for poses."""
    skipped = {index for index, _ in campaign.skipped}
    tilt, azimuth = [], []
    for plane in design.planes:
        tilt.append(0.0)
        azimuth.append(0.0)
        for i in np.flatnonzero(design.plane_z == plane):
            if int(i) not in skipped:
                tilt.append(float(np.radians(design.tilt_deg[i])))
                azimuth.append(float(np.radians(design.azimuth_deg[i])))
    return np.array(tilt), np.array(azimuth)


def make_sample(out_dir):
    """Write the sample bag, its truth and its pose design into ``out_dir``; return the bag."""
    out_dir = Path(out_dir)
    truth = ParameterSet.random(np.random.default_rng(MACHINE_SEED))
    design = random_design(POSES, rng=np.random.default_rng(DESIGN_SEED))
    campaign = simulate_campaign(truth, design, NoiseModel.parse(NOISE),
                                 rng=np.random.default_rng(NOISE_SEED))
    records = campaign.measurements
    bag_dir = out_dir / NAME
    if bag_dir.exists():
        shutil.rmtree(bag_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    truth.to_yaml(out_dir / f'{NAME}.truth.yaml')
    design.to_csv(out_dir / f'{NAME}.poses.csv')
    tilt, azimuth = _commanded_axes(design, campaign)
    times = [START_NS + int((k + 1) * RECORD_PERIOD * 1e9) for k in range(len(records))]
    events = [(START_NS, PARAMETERS_TOPIC, PARAMETERS_TYPE,
               _parameters_message(ParameterSet.nominal(), START_NS))]
    for t, message in zip(times, measurement_messages(records, CAMPAIGN_ID, tilt, azimuth)):
        message['header'] = {'stamp': _stamp(t), 'frame_id': 'table'}
        events.append((t, MEASUREMENT_TOPIC, MEASUREMENT_TYPE, message))
        hold = int(CONTACT_HOLD * 1e9 / 2)
        events.append((t - hold, '/rps/probe/contact', 'std_msgs/msg/Bool', {'data': True}))
        events.append((t + hold, '/rps/probe/contact', 'std_msgs/msg/Bool', {'data': False}))
    for t, message in _joint_states(records, times):
        events.append((t + 1, '/joint_states', 'sensor_msgs/msg/JointState', message))
    events.sort(key=lambda e: (e[0], e[1]))
    custom = {'campaign_ids': CAMPAIGN_ID, 'machine': f'random machine, seed {MACHINE_SEED}',
              'truth': f'{NAME}.truth.yaml', 'design': f'random, {POSES} poses, seed '
              f'{DESIGN_SEED}', 'noise': f'{NOISE} mm, seed {NOISE_SEED}',
              'parameter_set_ids': 'nominal', 'generator': 'bags/make_sample_bag.py'}
    with BagWriter(bag_dir, custom_data=custom) as writer:
        writer.add_topic(PARAMETERS_TOPIC, PARAMETERS_TYPE, [LATCHED])
        writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE, [DEFAULT])
        writer.add_topic('/joint_states', 'sensor_msgs/msg/JointState', [DEFAULT])
        writer.add_topic('/rps/probe/contact', 'std_msgs/msg/Bool', [DEFAULT])
        for sequence, (t, topic, type_name, message) in enumerate(events, start=1):
            writer.write(topic, encode(type_name, message), t, t, sequence,
                         sync=topic == MEASUREMENT_TOPIC)
    return bag_dir


def main():
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--out', default=str(Path(__file__).resolve().parent),
                        help='directory receiving the bag (default: bags/)')
    bag_dir = make_sample(parser.parse_args().out)
    print(f'wrote {bag_dir}')


if __name__ == '__main__':
    main()
