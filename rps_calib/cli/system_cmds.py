"""``rps-calib up``: run the node suite, each node its own process, until Ctrl-C.

The nodes are separate processes (:mod:`rps_calib.suite.process_group`); ``up`` itself
talks ROS only to probe them (:mod:`rps_calib.nodes.readiness`, imported when it runs).
"""
from datetime import datetime, timezone
import os
from pathlib import Path
import signal
import sys
import time

import click

from rps_calib.cli.common import fail, FiniteFloatRange
from rps_calib import handoff
from rps_calib.suite import names
from rps_calib.suite.process_group import ProcessGroup, Restarts, SYSTEM_NODES, system_specs


def _say(text, err=False):
    click.echo(f'rps-calib up: {text}', err=err)


#: ``up --operator`` choices (a camera operator will be one more).
OPERATORS = ('sim', 'person', 'none')


@click.command('up')
@click.option('--machine', type=click.Path(exists=True, dir_okay=False, path_type=Path),
              help="The driver's simulated machine file (YAML; default: the driver's own).")
@click.option('--time-scale', type=FiniteFloatRange(min=0.0, min_open=True),
              help='Speed-up of simulated actuator time in the driver (default: its own, 1).')
@click.option('--namespace', default='/', show_default=True,
              help='ROS namespace of the whole suite (one per machine): NS puts every '
                   'interface under /NS/... (e.g. /NS/rps/measurements).')
@click.option('--nodes', default=','.join(SYSTEM_NODES), show_default=True,
              help='The nodes to start, comma-separated (a suite split across hosts: e.g. '
                   'driver on the machine, the others on the workstation).')
@click.option('--operator', type=click.Choice(OPERATORS), default='sim', show_default=True,
              help='Who aligns the table: sim (the operator_sim node), person (start '
                   'rps-calib operator in another terminal), none (another host serves '
                   '/rps/operator/align). A camera operator will be one more choice.')
@click.option('--state-dir', type=click.Path(file_okay=False, path_type=Path),
              show_default='$XDG_STATE_HOME/rps_calib, for --namespace NS .../rps_calib/'
                           'namespaces/NS',
              help="Persistent state: the controller's parameter sets (controller/), the "
                   'hand-off key (handoff.key), bags (bags/), logs (logs/).')
@click.option('--key-file', type=click.Path(dir_okay=False, path_type=Path),
              help='Hand-off key (mode 0600), created if missing; default '
                   '$RPS_CALIB_HANDOFF_KEY, else STATE_DIR/handoff.key.')
@click.option('--log-dir', type=click.Path(file_okay=False, path_type=Path),
              help='Node logs (one <node>.log each); default STATE_DIR/logs/up-<UTC time>.')
@click.option('--stop-timeout', type=FiniteFloatRange(min=0.0, min_open=True), default=10.0,
              show_default=True, help='Seconds to wait after SIGINT (then SIGTERM, then '
                                      'SIGKILL) when stopping the nodes.')
@click.option('--probe-interval', type=FiniteFloatRange(min=0.1), default=5.0,
              show_default=True, help='Seconds between readiness probes of every node (its '
                                      'parameter service).')
@click.option('--probe-timeout', type=FiniteFloatRange(min=0.1), default=5.0,
              show_default=True, help='Seconds a node has to answer a probe.')
@click.option('--record-campaigns', is_flag=True,
              help='The recorder writes one bag per campaign (/rps/collect_measurements '
                   'goal) into STATE_DIR/bags (default: a bag only on /rps/recorder/start).')
def up(machine, time_scale, namespace, nodes, operator, state_dir, key_file, log_dir,
       stop_timeout, probe_interval, probe_timeout, record_campaigns):
    """Start every node (driver, operator_sim, kinematics, controller, calibration,
    recorder), or --nodes.

    Each node runs as its own process with DDS discovery on this machine only
    (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST unless set) and the caller's
    ROS_DOMAIN_ID, in the ROS namespace --namespace (one per machine; its state then
    defaults to its own directory). Every PROBE_INTERVAL s each node is asked for a
    parameter; up says when all answer (ready), and names a node that stops answering
    (still running but stuck) and when it answers again. Ctrl-C (or SIGTERM) stops them
    all.

    \b
    A node that dies: (docs/operating-faults.md)
      driver, operator_sim, controller  the others are stopped (they hold the machine's
                                        state: positions, homes, marks, the campaign)
      kinematics, calibration, recorder restarted after 1, 2, 4 ... 30 s (a log line
                                        each); the recorder goes on into a new bag
                                        NAME_resumed_<time>; after 5 restarts within
                                        10 min the next death stops the others.

    Exits 0 after a clean stop, 1 if a node dies for good (the others are then stopped)
    or does not stop cleanly.
    """
    try:
        namespace = names.normalize_namespace(namespace, field='--namespace')
    except ValueError as exc:
        raise click.UsageError(str(exc)) from None
    chosen = [n.strip() for n in nodes.split(',') if n.strip()]
    unknown = [n for n in chosen if n not in SYSTEM_NODES]
    if unknown or not chosen:
        raise click.UsageError(f'--nodes: {unknown or "none"}; choose from '
                               f'{",".join(SYSTEM_NODES)}')
    chosen = _operator_nodes(chosen, operator, nodes != ','.join(SYSTEM_NODES))
    state_dir = Path(state_dir or names.state_root(namespace)).expanduser()
    if key_file is None:
        key_file = (Path(os.environ[handoff.KEY_ENV]) if os.environ.get(handoff.KEY_ENV)
                    else state_dir / 'handoff.key')
    if log_dir is None:
        stamp = datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')
        log_dir = state_dir / 'logs' / f'up-{stamp}-{os.getpid()}'
    try:
        handoff.ensure_key(key_file)
        specs = system_specs(key_file=key_file, state_dir=state_dir / 'controller',
                             bag_dir=state_dir / 'bags', machine_file=machine,
                             time_scale=time_scale, namespace=namespace,
                             record_campaigns=record_campaigns or None)
        specs = [spec for spec in specs if spec.name in chosen]
    except (handoff.KeyFileError, FileNotFoundError) as exc:
        fail(exc)
    (state_dir / 'bags').mkdir(parents=True, exist_ok=True)
    _say(f'state in {state_dir}, hand-off key {key_file}')
    if 'recorder' in chosen:
        _say(f'recorder: one bag per campaign in {state_dir / "bags"}' if record_campaigns
             else 'recorder: no bag unless asked (/rps/recorder/start; --record-campaigns '
                  f'records every campaign), bags in {state_dir / "bags"}')
    group = ProcessGroup(specs, log_dir, stop_timeout=stop_timeout)
    stop = []

    def request_stop(signum, _frame):
        stop.append(signum)

    previous = {sig: signal.signal(sig, request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        sys.exit(_run(group, stop, namespace, probe_interval, probe_timeout))
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _operator_nodes(chosen, operator, explicit):
    """The nodes to start for ``--operator``: operator_sim only with ``sim``; a usage
    error when ``--nodes`` (``explicit``) names operator_sim with another operator."""
    if operator == 'sim':
        return chosen
    if explicit and 'operator_sim' in chosen:
        raise click.UsageError(f'--nodes names operator_sim but --operator is {operator}: '
                               'one align server only')
    if operator == 'person':
        _say('--operator person: no operator_sim; start rps-calib operator (same namespace) '
             'in another terminal to align the table')
    return [n for n in chosen if n != 'operator_sim']


def _run(group, stop, namespace, probe_interval, probe_timeout):
    """Start ``group``, probe it until a stop request or a death; return the exit status."""
    from rps_calib.nodes.readiness import ReadinessProbe

    env = group.env
    _say(f'ROS_DOMAIN_ID={env.get("ROS_DOMAIN_ID", "0 (unset)")}, '
         f'ROS_AUTOMATIC_DISCOVERY_RANGE={env["ROS_AUTOMATIC_DISCOVERY_RANGE"]}, '
         f'namespace {namespace}')
    group.start()
    _say(f'logs in {group.log_dir}')
    for node in group.nodes:
        _say(f'  {node.name:<12} pid {node.pid:<8} log {node.log_path}')
    _say('running; Ctrl-C stops every node')
    probe = ReadinessProbe([node.name for node in group.nodes], namespace)
    try:
        dead = _watch(group, stop, probe, probe_interval, probe_timeout)
    finally:
        probe.close()
    for node in dead:
        _say(f'node {node.name} (pid {node.pid}) exited with status {node.returncode}; '
             f'see {node.log_path}; stopping the others', err=True)
    if not dead:
        _say(f'{signal.Signals(stop[0]).name} received: stopping the nodes')
    outcome = group.stop()
    clean = not dead
    for name, (status, how) in outcome.items():
        if how in ('exited',):
            continue
        ok = status == 0 and how in ('SIGINT', 'SIGTERM')
        clean = clean and ok
        _say(f'  {name:<12} stopped by {how}, exit status {status}', err=not ok)
    _say('all nodes stopped' if clean else 'stopped, with errors (see above)', err=not clean)
    return 0 if clean else 1


#: How long after the start every node should answer a probe, s.
READY_TIMEOUT = 60.0


def _restart_due(group, pending):
    """Restart the nodes of ``pending`` (name -> due time) whose back-off has passed."""
    for name, due in list(pending.items()):
        if time.monotonic() >= due:
            node = group.restart(name)
            del pending[name]
            _say(f'node {name} restarted: pid {node.pid}')


def _watch(group, stop, probe, interval, timeout, restarts=None):
    """Probe every node each ``interval`` s until a stop request or a fatal death; say who
    is ready, who stops answering and who answers again; restart the nodes whose death is
    not fatal (``on_exit='restart'``, :class:`Restarts`). Returns the dead nodes."""
    silent, ready = set(), False
    restarts = Restarts() if restarts is None else restarts
    pending = {}
    deadline = time.monotonic() + READY_TIMEOUT
    while not stop:
        _restart_due(group, pending)
        dead = group.wait_any(timeout=min(interval, 0.5) if pending else interval,
                              interval=0.1, stop_requested=lambda: bool(stop),
                              ignore=set(pending))
        fatal = []
        for node in dead:
            delay = restarts.delay(node.name) if node.spec.on_exit == 'restart' else None
            if delay is None:
                fatal.append(node)
                continue
            pending[node.name] = time.monotonic() + delay
            _say(f'node {node.name} (pid {node.pid}) exited with status {node.returncode}; '
                 f'see {node.log_path}; restarting it in {delay:g} s (restart '
                 f'{restarts.count(node.name)} of at most {restarts.limit} in '
                 f'{restarts.window:g} s)', err=True)
        if fatal or stop:
            return fatal
        if dead or pending:
            continue
        answered = probe.probe(timeout)
        if not ready:
            ready = answered == set(probe.names)
            if ready:
                _say('all nodes answer: ready')
            elif time.monotonic() > deadline:
                ready, silent = True, set(probe.names) - answered
                _say(f'not answering {READY_TIMEOUT:g} s after the start: '
                     f'{", ".join(sorted(silent))}', err=True)
            continue
        for node in group.nodes:
            if node.name not in answered and node.name not in silent:
                silent.add(node.name)
                _say(f'node {node.name} (pid {node.pid}) does not answer: no reply to '
                     f'{names.resolve(node.name, probe.namespace)}/get_parameters within '
                     f'{timeout:g} s, though it runs; see '
                     f'{node.log_path}', err=True)
            elif node.name in answered and node.name in silent:
                silent.discard(node.name)
                _say(f'node {node.name} (pid {node.pid}) answers again')
    return []


COMMANDS = [up]
