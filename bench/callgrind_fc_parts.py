"""Instructions of fc's two Python costs beside the exchange (callgrind), each alone in one process, no race.

    python bench/callgrind_fc_parts.py [--n 1000] [--only periodic|intake]

bench/callgrind_fc.py counts the whole fc process, and its total moves by a few thousand instructions per
exchange between runs of one tree (how often fc polls, how many early reads hit: the scheduler's share). This one
counts the two parts of that total that run in Python at their own rates, with nothing else in the window
(``callgrind_control -i on/off`` around ``--n`` of them):

- ``periodic``: ``fc.periodic.Periodic.run`` at each of its due times over 2 ms exchanges, the core holding one
  plant state (bench_telemetry.py's ``core``, disarmed), the GCS link at its default streams to a discard port,
  the API link at ``API_RATES_HZ`` with ATTITUDE and LOCAL_POSITION_NED at 50 Hz (what ``Vehicle.fly`` asks for,
  the case bench_stack.py flies); no log. Per due time.
- ``intake``: one SET_POSITION_TARGET_LOCAL_NED of bench_stack's stream (stamped 2 s ahead) sent to the API
  link's socket by this process, ``GcsLink.read`` and ``Vehicle.handle`` of its request. Per sample (the sender's
  ``sendto`` is in the count).
"""

from __future__ import annotations

import argparse
import math
import os
import re
import shutil
import socket
import subprocess
import sys
import tempfile
import time

from callgrind_hotpath import toggle  # bench/ is on sys.path: python bench/callgrind_fc_parts.py

PARTS = ("periodic", "intake")
T0_US = 2_000_000


def periodic(n: int) -> None:
    from bench_telemetry import core

    from fc.mavlink import telemetry as tm
    from fc.mavlink.gcs import GcsLink
    from fc.outputs import Outputs
    from fc.periodic import Periodic

    v = core(T0_US)
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    sink.setblocking(False)
    links = [GcsLink("gcs", ("127.0.0.1", 0), ("127.0.0.1", 9), 1),
             GcsLink("api", ("127.0.0.1", 0), sink.getsockname(), 1)]
    work = Periodic(v, links, Outputs(v, links, None, wall=time.monotonic, quiet=True), None, wall=time.monotonic)
    for msg_id in (tm.ATTITUDE, tm.LOCAL_POSITION_NED):
        work.streams["api"].set_interval(msg_id, 20_000)
    k = 0

    def exchange() -> int:
        nonlocal k
        t = T0_US + k * 2000
        k += 1
        v.t_now = t
        if t < work.due_us:
            return 0
        work.run(t, False)
        return 1

    for _ in range(2000):  # every schedule started, the stream intervals in force
        exchange()
    due = 0
    toggle(True)
    while due < n:
        due += exchange()
    toggle(False)


def intake(n: int) -> None:
    from bench_telemetry import core
    from pymavlink.dialects.v20 import common as mavlink

    from fc.mavlink.gcs import GcsLink

    v = core(T0_US)
    link = GcsLink("api", ("127.0.0.1", 0), None, 1)
    dest = link.udp.sock.getsockname()
    tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    mav = mavlink.MAVLink(None, 255, 190)
    sample = (-1.0, 0.5, -2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, math.pi / 2 - 0.3)
    warm = 200
    grams = [mav.set_position_target_local_ned_encode((T0_US // 1000 + 20 * k + 2000) & 0xFFFFFFFF, 1, 1, 1, 2048,
                                                       *sample, 0.0).pack(mav) for k in range(warm + n)]

    def one(k: int) -> None:
        v.t_now = T0_US + k * 20_000
        tx.sendto(grams[k], dest)
        for req in link.read():
            v.handle(req, link="api", wall_s=0.0)

    for k in range(warm):
        one(k)
    toggle(True)
    for k in range(warm, warm + n):
        one(k)
    toggle(False)
    if v.setpoints.accepted != warm + n:
        sys.exit(f"callgrind_fc_parts: {v.setpoints.accepted} samples accepted, expected {warm + n}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=1000, help="due times / samples counted")
    ap.add_argument("--only", choices=PARTS)
    ap.add_argument("--inner", choices=PARTS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inner:
        (periodic if args.inner == "periodic" else intake)(args.n)
        return
    if shutil.which("valgrind") is None:
        sys.exit("callgrind_fc_parts: valgrind is not installed")
    what = {"periodic": "fc's periodic work (Periodic.run)", "intake": "a setpoint sample's intake "
            "(GcsLink.read + Vehicle.handle, the sender's sendto)"}
    unit = {"periodic": "due time", "intake": "sample"}
    for part in [args.only] if args.only else PARTS:
        with tempfile.TemporaryDirectory() as tmp:
            out = os.path.join(tmp, "callgrind.out")
            subprocess.run(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                            sys.executable, __file__, "--inner", part, "--n", str(args.n)], check=True,
                           capture_output=True)
            with open(out) as f:
                m = re.search(r"^totals:\s+(\d+)", f.read(), re.M)
            assert m is not None, f"{out}: no totals line"
            print(f"{what[part]}: {int(m.group(1)) / args.n:,.0f} instructions per {unit[part]} over {args.n}",
                  flush=True)


if __name__ == "__main__":
    main()
