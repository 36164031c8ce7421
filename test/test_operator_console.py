"""``rps-calib operator`` through a pseudo-terminal, with the driver over DDS.

Keys in (typed increments, arrow keys, a step change, a bare number, Enter), the Align
result out: the confirmed table position is the driver's encoder reading after the jogs,
and the bare typed number is refused and never becomes the measurement.
"""
import os
import pty
import re
import shutil
import subprocess
import threading

import node_harness
import numpy as np
import pytest
from rps_calib_msgs.action import Align, MoveActuators
from sensor_msgs.msg import JointState

from rps_calib.io.machine_file import random_machine

MACHINE = random_machine(13)
ANSI = re.compile(r'\x1b\[[0-9;]*[A-Za-z]')


class _Terminal:
    """A process on a pseudo-terminal; its output collected in the background."""

    def __init__(self, argv, env):
        self.master, slave = pty.openpty()
        self.process = subprocess.Popen(argv, stdin=slave, stdout=slave, stderr=slave,
                                        env=env, start_new_session=True)
        os.close(slave)
        self.output = ''
        self._lock = threading.Lock()
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        while True:
            try:
                data = os.read(self.master, 4096)
            except OSError:
                return
            if not data:
                return
            with self._lock:
                self.output += data.decode(errors='replace')

    def screen(self):
        """The last full frame drawn, without escape codes."""
        with self._lock:
            frame = self.output.rsplit('\x1b[H\x1b[2J', 1)[-1]
        return ANSI.sub('', frame).replace('\r', '')

    def tail(self, chars=3000):
        """The end of everything written to the terminal (stderr too), escape codes kept."""
        with self._lock:
            return self.output[-chars:]

    def type(self, text):
        os.write(self.master, text.encode())

    def close(self):
        if self.process.poll() is None:
            self.process.kill()
        self.process.wait(timeout=10)
        os.close(self.master)


@pytest.fixture
def system(tmp_path):
    MACHINE.to_yaml(tmp_path / 'machine.yaml')
    with node_harness.Harness(tmp_path, offset=6) as h:
        h.joints = h.collect(JointState, '/joint_states', node_harness.SENSOR)
        h.start('driver', machine_file=str(tmp_path / 'machine.yaml'), time_scale=50.0)
        h.move = h.action_client(MoveActuators, '/rps/driver/move')
        terminal = _Terminal([shutil.which('rps-calib'), 'operator'], h.env)
        h.terminal = terminal
        try:
            yield h
        finally:
            terminal.close()


def test_keys_jog_the_table_and_enter_confirms_the_encoder_reading(system):
    term = system.terminal
    _, wrapped, _ = system.run_goal(system.move, MoveActuators.Goal(table=[0.002, -0.003]))
    assert wrapped.result.error_code == MoveActuators.Result.SUCCESSFUL
    system.wait_for(lambda: 'Waiting for an alignment request' in term.screen()
                    and 'x    +2.0000 mm' in term.screen(), 'the idle console')
    align = system.action_client(Align, '/rps/operator/align')
    for plane in (1e300, -1.0, 1.1):            # m; the machine's planes: 1.015, 1.215
        _, wrapped, _ = system.run_goal(align, Align.Goal(plane_z=plane, pose_count=7))
        assert wrapped.result.error_code == Align.Result.INVALID_GOAL
        assert 'is not a plane of the machine' in wrapped.result.error_string
    assert 'Waiting for an alignment request' in term.screen()      # never shown
    handle = system.send_goal(align, Align.Goal(plane_z=1.015, pose_index=2, pose_count=7))
    assert handle.accepted
    system.wait_for(lambda: 'Pose 3 of 7' in term.screen(), 'the request on screen')
    assert 'MEASURE: jog the table' in term.screen() and 'plane 1015 mm' in term.screen()
    for keys, expect in (('x 1.5\r', 'jogged by [1.5, 0.0] mm'),
                         ('\x1b[C', 'jogged by [0.1, 0.0] mm'),       # right arrow, 0.1 mm
                         ('+\x1b[A', 'jogged by [0.0, 1.0] mm'),      # step 1 mm, up
                         ('7.25\r', 'a number alone is not accepted')):
        term.type(keys)
        system.wait_for(lambda: expect in term.screen(), f'"{expect}" on screen')
    system.wait_for(lambda: 'x    +3.6000 mm   y    -2.0000 mm' in term.screen(),
                    'the live table position after the jogs')
    (system.tmp_dir / 'console_screen.txt').write_text(term.screen())
    term.type('\r')
    result = system.wait_future(handle.get_result_async(), 'the confirmation').result
    assert result.error_code == Align.Result.CONFIRMED, result.error_string
    table = np.array([result.table_x, result.table_y]) * 1e3
    np.testing.assert_allclose(table, [3.6, -2.0], atol=1e-6)
    joints = np.array(system.wait_fresh(system.joints).position) * 1e3
    np.testing.assert_allclose(joints[3:], table, atol=1e-6)
    system.wait_for(lambda: 'confirmed: table x +3.6000 mm' in term.screen(),
                    'the confirmation on screen')
    term.type('\x03')
    status = term.process.wait(timeout=10)
    assert status == 0, f'exit status {status}; the console wrote: {term.tail()!r}'


def test_ctrl_c_on_the_idle_console_exits_0_without_an_abort(tmp_path):
    # Spinning on a daemon thread with executor.shutdown() (which does not wait in rclpy
    # 7.1.6) left that thread in rclpy at interpreter exit: "terminate called without an
    # active exception", exit status -6, on every Ctrl-C like this one (10 of 10 runs).
    with node_harness.Harness(tmp_path, offset=6) as h:
        term = _Terminal([shutil.which('rps-calib'), 'operator'], h.env)
        try:
            h.wait_for(lambda: 'Waiting for an alignment request' in term.screen(),
                       'the idle console')
            term.type('\x03')
            status = term.process.wait(timeout=20)
            assert status == 0 and 'terminate called' not in term.tail(), (
                f'exit status {status}; the console wrote: {term.tail()!r}')
        finally:
            term.close()
