"""Bag benchmark: the cost of per-record durability, reading and recovery.

Writes bench/results/bag.json with, measured side by side in one run:
- write rate of Measurement records with a flush + fsync after every record (what the
  recorder does for /rps/measurements) and with one flush at close, and their ratio;
- reading the records back as a measurement set (rps_calib.io.bag) and with rosbags;
- recovering the same recording left unclosed (as after SIGKILL).
"""
import json
from pathlib import Path
import tempfile
import time

from rosbags.highlevel import AnyReader

from rps_calib.io.bag import BagWriter, DEFAULT, read_measurements, recover_bag
from rps_calib.io.bag.campaign import MEASUREMENT_TOPIC, MEASUREMENT_TYPE
from rps_calib.io.bag.codec import encode

RECORDS = 2000
START = 1_767_225_600_000_000_000
RESULTS = Path(__file__).resolve().parent / 'results' / 'bag.json'


def _messages():
    out = []
    for i in range(RECORDS):
        home = i % 50 == 0
        out.append(encode(MEASUREMENT_TYPE, {
            'campaign_id': 'bench', 'index': i, 'kind': 0 if home else 1, 'plane_z': 1.015,
            'legs': [0.7733311] * 3 if home else [0.74 + 1e-6 * i, 0.81, 0.82],
            'table_x': 0.0 if home else 1e-5 * i, 'table_y': 0.0 if home else -0.002}))
    return out


def _write(bag_dir, messages, sync, close=True):
    start = time.perf_counter()
    writer = BagWriter(bag_dir)
    writer.add_topic(MEASUREMENT_TOPIC, MEASUREMENT_TYPE, [DEFAULT])
    for i, data in enumerate(messages):
        writer.write(MEASUREMENT_TOPIC, data, START + i * 1_000_000, sync=sync)
    if close:
        writer.close()
    else:
        writer.flush()
        writer._stream.close()
    elapsed = time.perf_counter() - start
    size = sum(p.stat().st_size for p in Path(bag_dir).iterdir())
    return elapsed, size


def main():
    messages = _messages()
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        synced, synced_size = _write(tmp / 'synced', messages, sync=True)
        batched, batched_size = _write(tmp / 'batched', messages, sync=False)
        start = time.perf_counter()
        records = read_measurements(tmp / 'synced')
        read_ours = time.perf_counter() - start
        start = time.perf_counter()
        with AnyReader([tmp / 'synced']) as reader:
            count = sum(1 for c, _, raw in reader.messages()
                        if reader.deserialize(raw, c.msgtype) is not None)
        read_rosbags = time.perf_counter() - start
        _write(tmp / 'killed', messages, sync=True, close=False)
        start = time.perf_counter()
        report = recover_bag(tmp / 'killed')
        recover = time.perf_counter() - start
    result = {
        'records': RECORDS,
        'write_fsync_per_record_s': synced, 'write_fsync_per_record_rate_hz': RECORDS / synced,
        'write_fsync_per_record_bytes': synced_size,
        'write_one_flush_s': batched, 'write_one_flush_rate_hz': RECORDS / batched,
        'write_one_flush_bytes': batched_size,
        'fsync_slowdown_ratio': synced / batched,
        'read_measurement_set_s': read_ours, 'read_records': len(records),
        'read_rosbags_deserialize_s': read_rosbags, 'read_rosbags_messages': count,
        'recover_unclosed_s': recover, 'recover_kept': report.kept,
    }
    RESULTS.parent.mkdir(parents=True, exist_ok=True)
    RESULTS.write_text(json.dumps(result, indent=2) + '\n')
    print(json.dumps(result, indent=2))


if __name__ == '__main__':
    main()
