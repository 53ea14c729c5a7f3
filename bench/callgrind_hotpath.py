"""Instructions per exchange of simlink's per-exchange path alone (callgrind), in one process, no race.

    python bench/callgrind_hotpath.py [--n 1000]

bench/callgrind_simlink.py counts the whole process against a fake fc, and its count moves with how often the
reply is already queued when simlink looks (an early read saves the wait's syscall: the share of hits is the
scheduler's, not the code's). This one takes the race out: a LinkServer over the default scenario (in the air,
no log) and a second socket in the same process; per exchange that socket sends fc's reply (precomputed), the
server's peer socket (``LinkServer.peer_socket``, connected to the sender) receives it into the step's buffer
(``recv_into`` as ``_serve`` does) and
``LinkServer.on_datagram`` takes it (the compiled step, the rare events' check). Counted inside callgrind's
window (``callgrind_control -i on/off`` around the ``--n`` exchanges after the release): the sender's
``sendto`` is in the count, the waits are not.
"""

from __future__ import annotations

import argparse
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile


def toggle(on: bool) -> None:
    """Instrumentation on / off for this process (callgrind_control answers while it runs code: spin)."""
    p = subprocess.Popen(["callgrind_control", "-i", "on" if on else "off", str(os.getpid())],
                         stdout=subprocess.DEVNULL)
    while p.poll() is None:
        pass


def inner(n: int) -> None:
    from mavlean import Encoder
    from simlink.app import LinkServer
    from simlink.config import load_config, load_scenario
    from sitl_common import plantlink

    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    tx.bind(("127.0.0.1", 0))
    scenario = load_scenario(None, overrides={"initial_position_m": [0.0, 0.0, 2.0]})
    server = LinkServer(config=load_config(None), scenario=scenario, sock=sock, quiet=True)
    server.peer = peer = tx.getsockname()
    server.peer_socket.connect(peer)
    enc = Encoder(1, 1)
    replies = [plantlink.encode_controls(enc, time_usec=k * server.period_us, controls=(0.5, 0.0, 0.0, 0.0),
                                         armed=k > 0) for k in range(n + 2)]
    rx = memoryview(server.hot.rx)
    dest = sock.getsockname()
    server.lockstep.sent_state(0.0)
    for k in range(2):  # held, then the release: the general path's, outside the window
        tx.sendto(replies[k], dest)
        nbytes = server.peer_socket.sock.recv_into(rx)
        server.on_datagram(nbytes, peer, False)
        server.lockstep.sent_state(0.0)  # the send's part of _serve: the wait for the next reply starts
    send, recv_into, on_datagram = tx.sendto, server.peer_socket.sock.recv_into, server.on_datagram
    toggle(True)
    for k in range(2, n + 2):  # the compiled step's (unpaced, it starts the next reply's wait itself)
        send(replies[k], dest)
        nbytes = recv_into(rx)
        on_datagram(nbytes, server.peer, False)
    toggle(False)
    exchanges = server.counters()["exchanges"]
    if exchanges != n + 2:
        sys.exit(f"callgrind_hotpath: {exchanges} exchanges, expected {n + 2}")


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=1000,
                    help="exchanges counted (at most 1000: the noise block's refill is the general path's)")
    ap.add_argument("--inner", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if not 1 <= args.n <= 1000:
        sys.exit("callgrind_hotpath: --n must be in 1..1000")
    if args.inner:
        inner(args.n)
        return
    if shutil.which("valgrind") is None:
        sys.exit("callgrind_hotpath: valgrind is not installed")
    with tempfile.TemporaryDirectory() as tmp:
        out = os.path.join(tmp, "callgrind.out")
        subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                        sys.executable, __file__, "--inner", "--n", str(args.n)], check=True, capture_output=True)
        with open(out) as f:
            m = re.search(r"^totals:\s+(\d+)", f.read(), re.M)
        assert m is not None, f"{out}: no totals line"
        print(f"simlink's per-exchange path (recv_into + on_datagram, the sender's sendto): "
              f"{int(m.group(1)) / args.n:,.0f} instructions per exchange over {args.n} exchanges")


if __name__ == "__main__":
    main()
