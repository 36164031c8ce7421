"""Start and stop a set of node processes together (no ROS import).

Used by ``rps-calib up`` and the demo: every node runs as its own process (its
own session, so a terminal's Ctrl-C reaches only the supervisor, which then
stops the nodes in order), with stdout and stderr in one log file per node (rcl's own
file log, a copy of it, is off: ``--disable-external-lib-logs``; ``ROS_LOG_DIR`` is that
directory for whatever else ROS writes).

Environment of every node: the caller's, with ``ROS_AUTOMATIC_DISCOVERY_RANGE``
defaulting to ``LOCALHOST`` (DDS stays on this machine unless the caller chose
otherwise), ``ROS_DOMAIN_ID`` passed through as it is, and unbuffered Python
output so the logs are current.

Stopping: SIGINT to each node's process group (rclpy shuts down cleanly on
it), then SIGTERM after ``stop_timeout`` seconds, then SIGKILL after as long
again. A node that exits while the group runs is reported by :meth:`poll`; what its
death means is its spec's ``on_exit`` (:data:`CRASH_POLICY` for the suite):
``'stop'`` the group, or ``'restart'`` it after a back-off (:class:`Restarts`,
:meth:`ProcessGroup.restart`). On
Linux every node also gets SIGTERM when the thread that started it dies
(``PR_SET_PDEATHSIG``), so a killed supervisor leaves no node behind: start the
group from a thread that outlives it (the main thread).

Examples
--------
>>> group = ProcessGroup([NodeSpec('talker', ('python3', '-c', 'import time; time.sleep(60)'))],
...                      log_dir='/tmp/logs')                          # doctest: +SKIP
>>> with group:                                                        # doctest: +SKIP
...     group.start()
...     dead = group.poll()
"""
import ctypes
import dataclasses
from dataclasses import dataclass, field
import os
from pathlib import Path
import signal
import subprocess
import sys
import time

#: Package whose executables :func:`find_executable` looks up.
PACKAGE = 'rps_calib'
#: The nodes ``rps-calib up`` starts, in start order (stopped in reverse).
SYSTEM_NODES = ('driver', 'operator_sim', 'kinematics', 'controller', 'calibration',
                'recorder')
#: What the death of each node of :data:`SYSTEM_NODES` means under ``rps-calib up``:
#: ``'stop'`` every node (the driver, the operator and the controller hold the machine's
#: state: positions, homes, marks, the running campaign; a silent restart would hide the
#: loss), ``'restart'`` it with a back-off (the kinematics service and the calibration
#: server keep nothing a restart loses that the controller and the bags do not keep; the
#: recorder goes on recording into a new bag).
CRASH_POLICY = {'driver': 'stop', 'operator_sim': 'stop', 'kinematics': 'restart',
                'controller': 'stop', 'calibration': 'restart', 'recorder': 'restart'}
#: Default discovery range of every node (DEVELOPERS.md: nothing leaves loopback).
DEFAULT_DISCOVERY_RANGE = 'LOCALHOST'
#: prctl(2) option that signals a child when the thread that started it exits (Linux).
_PR_SET_PDEATHSIG = 1
_PRCTL = ctypes.CDLL(None, use_errno=True).prctl if sys.platform.startswith('linux') else None


def _die_with_parent():
    """In the child before exec: get SIGTERM if the supervisor dies (no orphans)."""
    _PRCTL(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


@dataclass(frozen=True)
class NodeSpec:
    """One process to run.

    Attributes
    ----------
    name : str
        Short name (log file ``<name>.log``); unique within a group.
    argv : tuple of str
        Command line.
    env : dict
        Extra environment variables for this process only.
    on_exit : str
        What its exit while the group runs means: ``'stop'`` the group or ``'restart'`` it.
    """

    name: str
    argv: tuple
    env: dict = field(default_factory=dict)
    on_exit: str = 'stop'


class Restarts:
    """Back-off of the restarts of nodes whose death is not fatal (``on_exit='restart'``).

    The k-th restart of a node within ``window`` s waits ``first * 2**(k-1)`` s, at most
    ``longest``; after ``limit`` restarts within ``window`` the next death is fatal (a
    node that keeps crashing stops the group rather than flapping).

    Parameters
    ----------
    first, longest, window : float
        s.
    limit : int
    """

    def __init__(self, first=1.0, longest=30.0, limit=5, window=600.0):
        self.first, self.longest = float(first), float(longest)
        self.limit, self.window = int(limit), float(window)
        self._times = {}

    def delay(self, name, now=None):
        """Wait before restarting ``name`` now, s; None when it restarted too often."""
        now = time.monotonic() if now is None else now
        recent = [t for t in self._times.get(name, []) if now - t < self.window]
        if len(recent) >= self.limit:
            return None
        self._times[name] = recent + [now]
        return min(self.longest, self.first * 2 ** len(recent))

    def count(self, name):
        """Restarts of ``name`` counted in the window so far."""
        return len(self._times.get(name, []))


@dataclass
class NodeProcess:
    """A started node.

    Attributes
    ----------
    spec : NodeSpec
    process : subprocess.Popen
    log_path : Path
        File holding the node's stdout and stderr.
    started : float
        ``time.monotonic()`` at start, s.
    """

    spec: NodeSpec
    process: subprocess.Popen
    log_path: Path
    started: float

    @property
    def name(self):
        """The spec's name."""
        return self.spec.name

    @property
    def pid(self):
        """Process id."""
        return self.process.pid

    @property
    def returncode(self):
        """Exit status (negative: killed by that signal), None while running."""
        return self.process.poll()


def node_environment(base=None):
    """Environment for a node process.

    Parameters
    ----------
    base : mapping, optional
        Starting environment (default: ``os.environ``).

    Returns
    -------
    dict
        ``base`` with ``ROS_AUTOMATIC_DISCOVERY_RANGE`` defaulting to
        ``LOCALHOST`` (an empty value counts as unset) and
        ``PYTHONUNBUFFERED=1``; ``ROS_DOMAIN_ID`` unchanged.
    """
    env = dict(os.environ if base is None else base)
    if not env.get('ROS_AUTOMATIC_DISCOVERY_RANGE'):
        env['ROS_AUTOMATIC_DISCOVERY_RANGE'] = DEFAULT_DISCOVERY_RANGE
    env['PYTHONUNBUFFERED'] = '1'
    return env


def find_executable(name, env=None):
    """Path of ``lib/rps_calib/<name>`` in the first ament prefix that has it.

    Parameters
    ----------
    name : str
        Executable name (a node of setup.py's ``NODES``).
    env : mapping, optional
        Where ``AMENT_PREFIX_PATH`` is read (default ``os.environ``).

    Raises
    ------
    FileNotFoundError
        Naming the prefixes searched, if no prefix has the executable.
    """
    env = os.environ if env is None else env
    prefixes = [p for p in env.get('AMENT_PREFIX_PATH', '').split(os.pathsep) if p]
    for prefix in prefixes:
        path = Path(prefix) / 'lib' / PACKAGE / name
        if path.is_file() and os.access(path, os.X_OK):
            return str(path)
    raise FileNotFoundError(
        f'executable {PACKAGE}/{name} not found under AMENT_PREFIX_PATH '
        f'({", ".join(prefixes) or "empty"}); run `make build` and `source env.sh`')


def format_parameter(value):
    """A ROS parameter value as ``--ros-args -p name:=VALUE`` text (YAML, as rcl parses it).

    Booleans become ``true``/``false``; an empty string ``''``; lists ``[a,b]``.
    """
    if isinstance(value, bool):
        return 'true' if value else 'false'
    if isinstance(value, (list, tuple)):
        return '[' + ','.join(format_parameter(v) for v in value) + ']'
    if isinstance(value, str):
        return value if value else "''"
    return repr(value)


def node_spec(name, env=None, namespace=None, **params):
    """A :class:`NodeSpec` running executable ``name`` with ROS parameters ``params``.

    Parameters whose value is None are left out (the node's default applies). A
    ``namespace`` (e.g. ``'/hifu2'``) is given as ``-r __ns:=...``: the node's relative
    interface names resolve in it (:mod:`rps_calib.suite.names`).
    """
    # The node's stderr is its log already: no second copy in rcl's python_<pid>_*.log.
    argv = [find_executable(name, env), '--ros-args', '--disable-external-lib-logs']
    if namespace not in (None, '', '/'):
        argv += ['-r', f'__ns:={namespace}']
    for key, value in params.items():
        if value is not None:
            argv += ['-p', f'{key}:={format_parameter(value)}']
    return NodeSpec(name, tuple(argv))


def system_specs(key_file, state_dir, bag_dir, machine_file=None, time_scale=None,
                 env=None, namespace=None, record_campaigns=None):
    """The node suite of :data:`SYSTEM_NODES` with the parameters that tie it together.

    Parameters
    ----------
    key_file : path
        Hand-off key shared by the controller, the calibration server and the kinematics
        node (which adopts only sets the controller signed with it), mode 0600.
    state_dir : path
        The controller's persistent state (active set, history, audit log).
    bag_dir : path
        Where the recorder writes bags.
    machine_file : path, optional
        The driver's simulated machine (its default otherwise).
    time_scale : float, optional
        The driver's speed-up of simulated time.
    env : mapping, optional
        Where executables are looked up (``AMENT_PREFIX_PATH``).
    namespace : str, optional
        ROS namespace of every node (absolute, e.g. ``'/hifu2'``; default ``/``).
    record_campaigns : bool, optional
        The recorder's ``record_campaigns``: one bag per ``/rps/collect_measurements``
        goal (default: its own, off: a bag only on ``/rps/recorder/start``).
    """
    params = {
        'driver': {'machine_file': None if machine_file is None else str(machine_file),
                   'time_scale': None if time_scale is None else float(time_scale)},
        'operator_sim': {'machine_file': None if machine_file is None else str(machine_file)},
        'kinematics': {'key_file': str(key_file)},
        'controller': {'state_dir': str(state_dir), 'key_file': str(key_file)},
        'calibration': {'key_file': str(key_file)},
        'recorder': {'output_dir': str(bag_dir), 'record_campaigns': record_campaigns},
    }
    return [dataclasses.replace(node_spec(name, env, namespace, **params[name]),
                                on_exit=CRASH_POLICY[name]) for name in SYSTEM_NODES]


class ProcessGroup:
    """Node processes started, watched and stopped together.

    Parameters
    ----------
    specs : sequence of NodeSpec
        Started in order, stopped in reverse order.
    log_dir : str or Path
        Directory for ``<name>.log`` files and ROS's file logs (created).
    env : mapping, optional
        Base environment (default ``os.environ``), passed through
        :func:`node_environment`.
    stop_timeout : float
        Seconds each stage of :meth:`stop` waits (SIGINT, then SIGTERM) before
        escalating, > 0.

    Raises
    ------
    ValueError
        On duplicate names, an empty spec list or a bad ``stop_timeout``.
    """

    def __init__(self, specs, log_dir, env=None, stop_timeout=10.0):
        specs = list(specs)
        if not specs:
            raise ValueError('specs: no node to start')
        names = [s.name for s in specs]
        duplicates = sorted({n for n in names if names.count(n) > 1})
        if duplicates:
            raise ValueError(f'specs: duplicate names {duplicates}')
        if not stop_timeout > 0:
            raise ValueError(f'stop_timeout: {stop_timeout} s, must be > 0')
        self.specs = specs
        self.log_dir = Path(log_dir)
        self.env = node_environment(env)
        self.stop_timeout = float(stop_timeout)
        self.nodes = []

    def start(self):
        """Start every node; return the list of :class:`NodeProcess`.

        If one cannot be started, those already started are stopped and the
        error is raised.
        """
        self.log_dir.mkdir(parents=True, exist_ok=True)
        try:
            for spec in self.specs:
                self.nodes.append(self._launch(spec))
        except BaseException:
            self.stop()
            raise
        return list(self.nodes)

    def _launch(self, spec):
        log_path = self.log_dir / f'{spec.name}.log'
        with open(log_path, 'ab') as log:
            process = subprocess.Popen(
                list(spec.argv), stdin=subprocess.DEVNULL, stdout=log,
                stderr=subprocess.STDOUT,
                env={**self.env, 'ROS_LOG_DIR': str(self.log_dir), **spec.env},
                start_new_session=True,
                preexec_fn=_die_with_parent if _PRCTL is not None else None)
        return NodeProcess(spec, process, log_path, time.monotonic())

    def restart(self, name):
        """Start the exited node ``name`` again (same spec; its log appended); return it."""
        i = next(i for i, node in enumerate(self.nodes) if node.name == name)
        if self.nodes[i].returncode is None:
            raise ValueError(f'{name} is still running')
        _signal_group(self.nodes[i].process, signal.SIGKILL)    # leftovers of its session
        self.nodes[i] = self._launch(self.nodes[i].spec)
        return self.nodes[i]

    def poll(self, ignore=()):
        """Nodes that have exited, as a list of :class:`NodeProcess` (empty: all running);
        those named in ``ignore`` (awaiting a restart) left out."""
        return [node for node in self.nodes
                if node.returncode is not None and node.name not in ignore]

    def wait_any(self, timeout, interval=0.1, stop_requested=None, ignore=()):
        """Wait until a node exits, ``stop_requested()`` is true, or ``timeout`` s pass.

        Returns
        -------
        list of NodeProcess
            The exited nodes not in ``ignore`` (empty on timeout or stop request).
        """
        deadline = time.monotonic() + timeout
        while True:
            dead = self.poll(ignore)
            if dead or (stop_requested is not None and stop_requested()):
                return dead
            if time.monotonic() >= deadline:
                return []
            time.sleep(interval)

    def stop(self):
        """Stop every running node: SIGINT, then SIGTERM, then SIGKILL.

        Returns
        -------
        dict of str to (int, str)
            Per node: exit status and how it ended: ``'exited'`` (before the
            stop), ``'SIGINT'``, ``'SIGTERM'`` or ``'SIGKILL'`` (the signal it
            finally obeyed).
        """
        outcome = {node.name: (node.returncode, 'exited')
                   for node in self.nodes if node.returncode is not None}
        running = [node for node in reversed(self.nodes) if node.name not in outcome]
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            for node in running:
                _signal_group(node.process, sig)
            deadline = time.monotonic() + self.stop_timeout
            for node in running:
                try:
                    node.process.wait(max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    continue
                outcome[node.name] = (node.returncode, signal.Signals(sig).name)
            running = [node for node in running if node.name not in outcome]
            if not running:
                break
        for node in self.nodes:
            # Grandchildren left in a node's session: none may outlive the group.
            _signal_group(node.process, signal.SIGKILL)
        return outcome

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.stop()
        return False


def _signal_group(process, sig):
    """Send ``sig`` to the process group (session) of ``process``; ignore if gone."""
    try:
        os.killpg(process.pid, sig)
    except (ProcessLookupError, PermissionError):
        pass
