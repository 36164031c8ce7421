"""A user-space Ethernet link with delay, loss and cuts: ``tc netem`` where the kernel has none.

Run inside the ``link`` network namespace of test/two_hosts.py::

    python test/link_relay.py IFACE_A IFACE_B [--seed N]

It forwards every frame received on one interface to the other (raw ``AF_PACKET``
sockets; both directions; frames this process sent are not forwarded again), each after
``delay`` ms and dropped with probability ``loss`` %, drawn per frame and direction from
a seeded generator (so one direction's faults do not depend on the other's traffic). This
kernel has no ``sch_netem``, so ``tc qdisc ... netem`` fails; this is the same fault model
(one-way delay and loss on each end of the link) in user space.

Commands, one per line on stdin, each answered ``ok <delay_ms> <loss_pct>`` on stdout:
``set DELAY_MS LOSS_PCT`` (``set 0 100`` cuts the link, ``set 0 0`` restores it),
``stats`` (answered ``stats <forwarded> <dropped>``). ``ready`` is printed once both
sockets are bound. Ends on EOF of stdin or SIGTERM/SIGINT.
"""
import argparse
import heapq
import os
import random
import select
import signal
import socket
import sys
import time

ETH_P_ALL = 0x0003
PACKET_OUTGOING = 4


def _socket(interface):
    sock = socket.socket(socket.AF_PACKET, socket.SOCK_RAW, socket.htons(ETH_P_ALL))
    sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
    sock.bind((interface, ETH_P_ALL))
    sock.setblocking(False)
    return sock


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('a')
    parser.add_argument('b')
    parser.add_argument('--seed', type=int, default=0)
    args = parser.parse_args(argv)
    signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
    socks = {args.a: _socket(args.a), args.b: _socket(args.b)}
    other = {args.a: socks[args.b], args.b: socks[args.a]}
    rng = {name: random.Random(args.seed * 2 + i) for i, name in enumerate((args.a, args.b))}
    delay, loss = 0.0, 0.0
    queue = []        # (due, sequence, socket, frame)
    sequence = forwarded = dropped = 0
    print('ready', flush=True)
    stdin = sys.stdin.fileno()
    readers = [stdin, *socks.values()]
    names = {s.fileno(): name for name, s in socks.items()}
    while True:
        timeout = max(0.0, queue[0][0] - time.monotonic()) if queue else 1.0
        ready, _, _ = select.select(readers, [], [], timeout)
        for fd in ready:
            if fd == stdin:
                line = os.read(stdin, 4096).decode()
                if not line:
                    return 0
                for command in line.splitlines():
                    words = command.split()
                    if words[:1] == ['set'] and len(words) == 3:
                        delay, loss = float(words[1]) / 1000.0, float(words[2]) / 100.0
                        print(f'ok {delay * 1000:g} {loss * 100:g}', flush=True)
                    elif words == ['stats']:
                        print(f'stats {forwarded} {dropped}', flush=True)
                continue
            name = names[fd.fileno()]
            while True:
                try:
                    frame, address = fd.recvfrom(65535)
                except BlockingIOError:
                    break
                except OSError:       # the interface went down (ENETDOWN): nothing to read
                    break
                if address[2] == PACKET_OUTGOING:
                    continue
                if loss > 0.0 and rng[name].random() < loss:
                    dropped += 1
                    continue
                sequence += 1
                heapq.heappush(queue, (time.monotonic() + delay, sequence, other[name], frame))
        now = time.monotonic()
        while queue and queue[0][0] <= now:
            _, _, sock, frame = heapq.heappop(queue)
            try:
                sock.send(frame)
                forwarded += 1
            except OSError:
                dropped += 1


if __name__ == '__main__':
    sys.exit(main())
