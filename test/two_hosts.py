"""Two simulated hosts in network namespaces, a link between them, and a capture on the host.

Test and benchmark helper (needs root and ``ip``/``tc`` from iproute2)::

    with TwoHosts(domain_id, log_dir) as hosts:   # skip where unavailable() says why
        hosts.start('machine', 'driver', [driver, '--ros-args', '-p', 'time_scale:=50.0'])
        hosts.impair(delay_ms=20, loss_pct=2)     # each direction of the link
        hosts.impair(loss_pct=100)                # a cut
        hosts.impair()                            # a clean link again

* **Hosts.** Two network namespaces, ``machine`` and ``workstation``, with the addresses
  :data:`ADDRESSES` of one private /30, each with its loopback up and a multicast route
  over its link interface (DDS discovery). The link between them is a third namespace,
  ``link``, holding the other ends of the two veth pairs and test/link_relay.py, which
  forwards the frames between them. No end of any of it is in the host's namespace, so
  the host's own interfaces never carry the traffic.
* **DDS inside only.** Processes started in a namespace get
  ``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET``, ``ROS_STATIC_PEERS`` = the other host's
  address and ``FASTDDS_BUILTIN_TRANSPORTS=UDPv4`` (no shared-memory shortcut between the
  two "hosts", which share this kernel's ``/dev/shm``); nothing of it is set on the host.
* **Faults.** :meth:`TwoHosts.impair`: one-way delay and loss of each direction, as
  ``tc netem`` on both ends of a veth would give (this kernel has no ``sch_netem``; the
  relay does it in user space, see test/link_relay.py).
* **Clean up.** :meth:`TwoHosts.close` (also on an exception, and ``atexit``) kills every
  process left in the namespaces and deletes them, which deletes the link. Namespaces left
  by a killed run (their pid is gone) are deleted at the next set-up.
* **Capture.** :class:`RtpsCapture` listens on every non-loopback interface of the host
  with a raw ``AF_PACKET`` socket and counts the frames carrying RTPS (DDS) over UDP.
"""
import atexit
import os
from pathlib import Path
import shutil
import signal
import socket
import struct
import subprocess
import sys
import threading

#: Prefix of the namespace names (``rps13-<pid>-m``, ``-w``, ``-l``).
PREFIX = 'rps13-'
#: The link's relay (run in the link namespace).
RELAY = Path(__file__).resolve().parent / 'link_relay.py'
#: The hosts' private /30 (inside the namespaces only).
ADDRESSES = {'machine': '10.213.7.1', 'workstation': '10.213.7.2'}
PREFIX_LEN = 30
_LIVE = []
#: ``ethtool -K IFACE tx off`` (ETHTOOL_STXCSUM through SIOCETHTOOL) without ethtool.
_TX_CHECKSUM_OFF = '''
import array, fcntl, socket, struct, sys
value = array.array('B', struct.pack('II', 0x17, 0))
request = struct.pack('16sP', sys.argv[1].encode(), value.buffer_info()[0])
fcntl.ioctl(socket.socket(socket.AF_INET, socket.SOCK_DGRAM), 0x8946, request)
'''


def _run(*argv, check=True):
    return subprocess.run(argv, check=check, capture_output=True, text=True, timeout=30)


def unavailable():
    """Why two hosts cannot be built here ('' if they can)."""
    if os.geteuid() != 0:
        return 'network namespaces need root'
    for tool in ('ip', 'tc'):
        if shutil.which(tool) is None:
            return f'{tool} (iproute2) is not installed'
    probe = f'{PREFIX}probe-{os.getpid()}'
    made = _run('ip', 'netns', 'add', probe, check=False)
    if made.returncode != 0:
        return f'ip netns add fails here: {made.stderr.strip()}'
    _run('ip', 'netns', 'del', probe, check=False)
    return ''


def _remove_stale():
    """Delete namespaces of earlier runs whose process is gone."""
    listing = _run('ip', 'netns', 'list', check=False).stdout.split()
    for name in listing:
        if not name.startswith(PREFIX):
            continue
        pid = name[len(PREFIX):].split('-')[0]
        if pid.isdigit() and not Path(f'/proc/{pid}').exists():
            _kill_namespace(name)


def _kill_namespace(name):
    pids = _run('ip', 'netns', 'pids', name, check=False).stdout.split()
    for pid in pids:
        try:
            os.kill(int(pid), signal.SIGKILL)
        except (ProcessLookupError, ValueError):
            pass
    _run('ip', 'netns', 'del', name, check=False)


class TwoHosts:
    """The ``machine`` and ``workstation`` namespaces and their link (module docstring).

    Parameters
    ----------
    domain_id : int
        ``ROS_DOMAIN_ID`` of every process started in the namespaces.
    log_dir : path
        Where :meth:`start` writes ``<key>.log``.
    """

    def __init__(self, domain_id, log_dir):
        reason = unavailable()
        if reason:
            raise RuntimeError(reason)
        _remove_stale()
        tag = f'{PREFIX}{os.getpid()}'
        self.namespaces = {'machine': f'{tag}-m', 'workstation': f'{tag}-w'}
        self.link_namespace = f'{tag}-l'
        # Interface names (at most 15 characters): host end and link end of each veth.
        tag = os.getpid() % 100000
        self.links = {'machine': f'r13m{tag}', 'workstation': f'r13w{tag}'}
        self.link_ends = {'machine': f'r13lm{tag}', 'workstation': f'r13lw{tag}'}
        self.relay = None
        self.domain_id = int(domain_id)
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.processes = {}
        _LIVE.append(self)
        try:
            self._build()
        except BaseException:
            self.close()
            raise

    def _build(self):
        lns = self.link_namespace
        for ns in (*self.namespaces.values(), lns):
            _run('ip', 'netns', 'add', ns)
        _run('ip', '-n', lns, 'link', 'set', 'lo', 'up')
        for host, ns in self.namespaces.items():
            link, end = self.links[host], self.link_ends[host]
            _run('ip', '-n', lns, 'link', 'add', end, 'type', 'veth', 'peer', 'name', link)
            _run('ip', '-n', lns, 'link', 'set', link, 'netns', ns)
            _run('ip', '-n', lns, 'link', 'set', end, 'up')
            _run('ip', '-n', ns, 'addr', 'add', f'{ADDRESSES[host]}/{PREFIX_LEN}', 'dev', link)
            _run('ip', '-n', ns, 'link', 'set', 'lo', 'up')
            _run('ip', '-n', ns, 'link', 'set', link, 'up')
            _run('ip', '-n', ns, 'route', 'add', '224.0.0.0/4', 'dev', link)
            # Frames leave a veth with the checksum left to the hardware; the relay's copy
            # would arrive with a wrong one. Checksums are computed in software instead.
            _run('ip', 'netns', 'exec', ns, sys.executable, '-c', _TX_CHECKSUM_OFF, link)
        self.relay = subprocess.Popen(
            ['ip', 'netns', 'exec', lns, sys.executable, str(RELAY),
             self.link_ends['machine'], self.link_ends['workstation']],
            stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True, start_new_session=True)
        if self.relay.stdout.readline().strip() != 'ready':
            raise RuntimeError('the link relay did not start')

    def env(self, host, base=None):
        """The environment of a process on ``host``: DDS over the link, UDP only."""
        peer = ADDRESSES['workstation' if host == 'machine' else 'machine']
        env = dict(os.environ if base is None else base)
        env.update(ROS_DOMAIN_ID=str(self.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE='SUBNET',
                   ROS_STATIC_PEERS=peer, FASTDDS_BUILTIN_TRANSPORTS='UDPv4',
                   PYTHONUNBUFFERED='1')
        return env

    def command(self, host, argv):
        """``argv`` run inside ``host``'s namespace."""
        return ['ip', 'netns', 'exec', self.namespaces[host], *map(str, argv)]

    def start(self, host, key, argv, env=None, **popen):
        """Start ``argv`` on ``host`` (output to ``<log_dir>/<key>.log`` unless given)."""
        if 'stdout' not in popen:
            popen['stdout'] = open(self.log_dir / f'{key}.log', 'ab')
            popen['stderr'] = subprocess.STDOUT
        process = subprocess.Popen(self.command(host, argv), env=self.env(host, env),
                                   stdin=popen.pop('stdin', subprocess.DEVNULL),
                                   start_new_session=True, **popen)
        self.processes[key] = process
        return process

    def stop(self, key, timeout=10.0):
        """SIGINT to process ``key``'s group, SIGKILL after ``timeout`` s; its exit code."""
        process = self.processes[key]
        for sig in (signal.SIGINT, signal.SIGKILL):
            if process.poll() is not None:
                break
            try:
                os.killpg(process.pid, sig)
            except ProcessLookupError:
                break
            try:
                process.wait(timeout)
            except subprocess.TimeoutExpired:
                continue
        return process.wait(timeout)

    def impair(self, delay_ms=0.0, loss_pct=0.0):
        """Delay (ms) and drop (%) every frame of each direction of the link from now on.

        ``loss_pct=100`` cuts the link; ``impair()`` restores a clean link.
        """
        return self._relay(f'set {float(delay_ms):g} {float(loss_pct):g}')

    def link_stats(self):
        """(frames forwarded, frames dropped) by the link so far."""
        return tuple(int(v) for v in self._relay('stats').split()[1:])

    def _relay(self, command):
        self.relay.stdin.write(command + '\n')
        self.relay.stdin.flush()
        return self.relay.stdout.readline().strip()

    def close(self):
        """Stop every process started, kill what is left in the namespaces, delete them."""
        for key in list(self.processes):
            try:
                self.stop(key, timeout=5.0)
            except (OSError, subprocess.SubprocessError):
                pass
        for ns in (*self.namespaces.values(), self.link_namespace):
            _kill_namespace(ns)
        if self.relay is not None:
            self.relay.wait(10.0)
        if self in _LIVE:
            _LIVE.remove(self)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


@atexit.register
def _close_leftovers():
    for hosts in list(_LIVE):
        hosts.close()


def host_namespaces():
    """Names of the namespaces this module has left on the host (for the clean-up check)."""
    return [n for n in _run('ip', 'netns', 'list', check=False).stdout.split()
            if n.startswith(PREFIX)]


class RtpsCapture:
    """Frames on the host's non-loopback interfaces, and how many carry RTPS over UDP.

    A raw ``AF_PACKET`` socket (all protocols) read on a background thread from
    :meth:`start` to :meth:`stop`. Attributes: ``frames`` (non-loopback frames seen),
    ``rtps`` (those whose UDP payload starts with ``RTPS``), ``interfaces`` (names seen).
    """

    ETH_P_ALL = 0x0003

    def __init__(self):
        self.frames = 0
        self.rtps = 0
        self.rtps_samples = []
        self.interfaces = set()
        self._stop = threading.Event()
        self._socket = socket.socket(socket.AF_PACKET, socket.SOCK_RAW,
                                     socket.htons(self.ETH_P_ALL))
        self._socket.settimeout(0.2)
        self._thread = threading.Thread(target=self._read, daemon=True)

    def start(self):
        self._thread.start()
        return self

    def stop(self):
        self._stop.set()
        self._thread.join(5.0)
        self._socket.close()
        return self

    def _read(self):
        while not self._stop.is_set():
            try:
                frame, address = self._socket.recvfrom(65535)
            except socket.timeout:
                continue
            except OSError:
                return
            if address[0] == 'lo':
                continue
            self.frames += 1
            self.interfaces.add(address[0])
            if _udp_payload(frame).startswith(b'RTPS'):
                self.rtps += 1
                if len(self.rtps_samples) < 5:
                    self.rtps_samples.append((address[0], frame[:64].hex()))


def _udp_payload(frame):
    """The UDP payload of an Ethernet frame (IPv4 or IPv6, VLAN tags skipped), or b''."""
    offset = 12
    ethertype = struct.unpack_from('!H', frame, offset)[0] if len(frame) >= 14 else 0
    while ethertype in (0x8100, 0x88A8) and len(frame) >= offset + 6:
        offset += 4
        ethertype = struct.unpack_from('!H', frame, offset)[0]
    ip = offset + 2
    if ethertype == 0x0800 and len(frame) >= ip + 20:
        if frame[ip + 9] != 17:
            return b''
        udp = ip + (frame[ip] & 0x0F) * 4
    elif ethertype == 0x86DD and len(frame) >= ip + 40:
        if frame[ip + 6] != 17:
            return b''
        udp = ip + 40
    else:
        return b''
    return frame[udp + 8:]
