"""Shared by ``test/test_dead_peers.py`` and ``bench/bench_fault_detection.py``: a peer of a
long-running action is SIGKILLed mid-goal, and the time until the goal ends is measured.

Every scenario runs on a :class:`node_harness.Harness` whose nodes were started by
:func:`start_suite` (the killable ones not watched, so that their death is the test's, not a
harness failure) and returns a :class:`Detection`: seconds from the SIGKILL to the goal's
result in the test's hands, and that result.

The clients under test (each through :func:`rps_calib.nodes.compat.run_goal`):

* the calibration node's campaign collector (``/rps/auto_calibrate``) waiting on the
  controller's ``/rps/collect_measurements``;
* the controller's driver client (``/rps/collect_measurements`` waiting on
  ``/rps/driver/move`` / ``probe``);
* the controller's operator client (``/rps/collect_measurements`` waiting on
  ``/rps/operator/align``);
* the controller's driver client in ``/rps/qualify`` (the quality actions' machine).

A SIGKILLed process sends no DDS goodbye: its server leaves the ROS graph when Fast DDS drops
the participant after its lease duration (20 s), so detection takes about that long.
"""
from dataclasses import dataclass
import time

import numpy as np

from action_msgs.msg import GoalStatus
from rps_calib_msgs.action import AutoCalibrate, CollectMeasurements, Qualify
from rps_calib_msgs.msg import Measurement

from rps_calib.calibration.planning.design import make_design
from rps_calib.io.machine_file import random_machine

TIME_SCALE = 20.0
MACHINE = random_machine(31)
#: Longest a goal may take to end after a peer is SIGKILLed, s: the Fast DDS lease (20 s),
#: its announcement period (3 s) and a margin for a loaded 2-core host.
DETECTION_BOUND = 40.0


@dataclass
class Detection:
    """The end of a goal after a peer was SIGKILLed."""

    client: str
    peer: str
    seconds: float
    status: int
    error_code: int
    error_string: str


def start_suite(h, tmp, calibration=True):
    """Driver, operator_sim, kinematics, controller (and calibration) on ``h``; the action
    clients as ``h.collect_action`` / ``h.auto_action``; the records as ``h.records``."""
    MACHINE.to_yaml(tmp / 'machine.yaml')
    h.records = h.collect(Measurement, '/rps/measurements')
    h.start('driver', watched=False, machine_file=str(tmp / 'machine.yaml'),
            time_scale=TIME_SCALE)
    h.start('operator_sim', watched=False, machine_file=str(tmp / 'machine.yaml'))
    h.start('kinematics')
    h.start('controller', watched=False, state_dir=str(tmp / 'state'))
    h.collect_action = h.action_client(CollectMeasurements, '/rps/collect_measurements')
    h.qualify_action = h.action_client(Qualify, '/rps/qualify')
    if calibration:
        h.start('calibration', watched=False)
        h.auto_action = h.action_client(AutoCalibrate, '/rps/auto_calibrate')


def restart(h, key, **params):
    """Start ``key`` again (unwatched) after a kill; return once it answers (it has then
    matched the harness's clients, made before: keep using those)."""
    old = h.processes[key]
    process = h.start(key, watched=False, **{**_params(old), **params})
    h.wait_ready(key)
    return process


def _params(process):
    argv = list(process.argv)
    out = {}
    for i, a in enumerate(argv):
        if a == '-p':
            name, value = argv[i + 1].split(':=', 1)
            out[name] = value
    return out


def _design(n=12):
    d = make_design(n, 'random', (1015.0, 1215.0), rng=np.random.default_rng(3))
    return CollectMeasurements.Goal(plane_z=[z * 1e-3 for z in d.plane_z],
                                    tilt=list(d.tilt), azimuth=list(d.azimuth))


def _kill_and_time(h, handle, key, client, timeout=120.0, then=None):
    h.processes[key].signal(9)
    killed = time.monotonic()
    if then is not None:
        then()
    wrapped = h.wait_future(handle.get_result_async(), f'{client} after {key} died',
                            timeout)
    return Detection(client, key, time.monotonic() - killed, wrapped.status,
                     wrapped.result.error_code, wrapped.result.error_string)


def collect_while_killing(h, key, records=3):
    """A campaign; SIGKILL ``key`` (driver or operator_sim) after ``records`` records."""
    before = len(h.records)
    handle = h.send_goal(h.collect_action, _design())
    assert handle.accepted
    h.wait_for(lambda: len(h.records) >= before + records, f'{records} records', 120.0)
    return _kill_and_time(h, handle, key, 'controller')


def qualify_while_killing(h, key):
    """A qualification (20 repeats); SIGKILL ``key`` after its second feedback."""
    handle, _ = h.goal_under_way(h.qualify_action, Qualify.Goal(repeats=20),
                                 'qualification under way', until=lambda f: len(f) >= 2,
                                 timeout=120.0)
    return _kill_and_time(h, handle, key, 'controller (qualify)')


def auto_while_killing_controller(h, cancel=False):
    """An auto calibration; SIGKILL the controller during its first batch (after 2
    records); with ``cancel``, cancel the goal right after the kill."""
    before = len(h.records)
    handle = h.send_goal(h.auto_action, AutoCalibrate.Goal(target=1e-6, pose_budget=14,
                                                           batch_size=2))
    assert handle.accepted
    h.wait_for(lambda: len(h.records) >= before + 2, 'records of the first batch', 120.0)
    then = (lambda: h.wait_future(handle.cancel_goal_async(), 'cancel response')) \
        if cancel else None
    return _kill_and_time(h, handle, 'controller', 'calibration', then=then)


def ended_canceled(detection):
    """Whether the goal ended CANCELED (status and code)."""
    return (detection.status == GoalStatus.STATUS_CANCELED
            and detection.error_code == AutoCalibrate.Result.CANCELED)
