"""Per-exchange cost of the fc process alone, with a fake plant that sends precomputed states.

    python bench/bench_fc.py [--n 20000]        (REPEAT=k in the environment: best of k runs, default 3)

Reports the lockstep round trip (plant send -> fc reply received, the plant side does nothing but
sendto/recvfrom) and fc's CPU time per exchange (utime+stime from /proc: fc's syscalls included, and its
bounded busy-poll after each reply, so with a fast plant CPU ~ round trip), for fc disarmed, armed (AUTO.LOITER
hold, the cascade running), armed with --log, and a bare Python UDP echo server (poll/recvfrom/sendto) as the
floor of two Python processes talking over loopback.
"""
from __future__ import annotations

import argparse
import os
import re
import socket
import struct
import subprocess
import sys
import tempfile
import time

from pymavlink.dialects.v20 import common as mavlink

from mavlean import Encoder
from sitl_common import plantlink

HOVER = (0.5, -1.0, 2.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
PREFIX = os.environ.get("FC_PREFIX", "").split()
FC_ARGS = os.environ.get("FC_ARGS", "").split()  # e.g. FC_ARGS="--cpu 1" with taskset -c 1: fc beside its plant
REPEAT = int(os.environ.get("REPEAT", "3"))
TICKS = os.sysconf("SC_CLK_TCK")

ECHO = r'''
import select, socket, sys
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0)); s.setblocking(False)
print(s.getsockname()[1], flush=True)
p = select.poll(); p.register(s.fileno(), select.POLLIN)
reply = bytes(60)
while True:
    for fd, _ in p.poll(100):
        data, addr = s.recvfrom(8192)
        s.sendto(data[:60], addr)
'''


SPLIT = []


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    SPLIT.append((int(parts[11]) / TICKS, int(parts[12]) / TICKS))
    return (int(parts[11]) + int(parts[12])) / TICKS


def run_fc(n: int, armed: bool, log: bool) -> tuple[float, float]:
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    tmp = tempfile.mkdtemp()
    cmd = [sys.executable, *PREFIX, "-m", "fc", "--quiet", "--sim", f"127.0.0.1:{plant.getsockname()[1]}",
           "--gcs-bind", "0", "--gcs-remote", f"127.0.0.1:{gcs.getsockname()[1]}", "--api-bind", "0",
           "--api-remote", "127.0.0.1:0", *FC_ARGS]
    if log:
        cmd += ["--log", os.path.join(tmp, "fc.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    line = proc.stdout.readline()
    gcs_port = int(re.search(r"gcs udp://[\d.]+:(\d+)", line).group(1))
    _, fc_addr = plant.recvfrom(1024)
    enc = Encoder(1, 200)
    warm = 500
    total = warm + n
    grams = [plantlink.encode_state(enc, time_usec=(k + 1) * 2000, state=HOVER, accel_enu=(0, 0, 0),
                                    gravity_mps2=9.8) for k in range(total)]
    unpack = struct.Struct("<Q").unpack_from
    recv, send = plant.recvfrom, plant.sendto

    def exchange(k: int) -> None:
        t = (k + 1) * 2000
        send(grams[k], fc_addr)
        while True:
            data, _ = recv(4096)
            if data[7] == 93 and unpack(data, 10)[0] == t:
                return

    plant.settimeout(5.0)
    for k in range(warm // 2):
        exchange(k)
    if armed:
        mav = mavlink.MAVLink(None, 255, 190)
        gcs.sendto(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", gcs_port))
        gcs.settimeout(5.0)
        while True:
            msgs = mav.parse_buffer(gcs.recvfrom(65536)[0]) or []
            if any(m.get_type() == "COMMAND_ACK" for m in msgs):
                break
    for k in range(warm // 2, warm):
        exchange(k)
    c0, w0 = cpu_s(proc.pid), time.perf_counter()
    for k in range(warm, total):
        exchange(k)
    w1, c1 = time.perf_counter(), cpu_s(proc.pid)
    proc.terminate()
    proc.wait()
    return (w1 - w0) / n * 1e6, (c1 - c0) / n * 1e6


def run_echo(n: int) -> tuple[float, float]:
    proc = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    port = int(proc.stdout.readline())
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(5.0)
    data = bytes(330)
    for _ in range(500):
        s.sendto(data, ("127.0.0.1", port))
        s.recvfrom(4096)
    c0, w0 = cpu_s(proc.pid), time.perf_counter()
    for _ in range(n):
        s.sendto(data, ("127.0.0.1", port))
        s.recvfrom(4096)
    w1, c1 = time.perf_counter(), cpu_s(proc.pid)
    proc.terminate()
    proc.wait()
    return (w1 - w0) / n * 1e6, (c1 - c0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=20000)
    args = ap.parse_args()
    print(f"{'case':<22}{'round trip us':>15}{'fc cpu us':>12}{'x real time (fc alone)':>26}")
    for name, fn in [("udp echo (floor)", lambda: run_echo(args.n)),
                     ("fc disarmed", lambda: run_fc(args.n, False, False)),
                     ("fc armed", lambda: run_fc(args.n, True, False)),
                     ("fc armed + --log", lambda: run_fc(args.n, True, True))]:
        best = None
        for _ in range(REPEAT):
            rtt, cpu = fn()
            (u0, s0), (u1, s1) = SPLIT[-2:]
            if best is None or rtt < best[0]:
                best = (rtt, cpu, (u1 - u0) / args.n * 1e6, (s1 - s0) / args.n * 1e6)
        rtt, cpu, us, ss = best
        print(f"{name:<22}{rtt:>15.1f}{cpu:>12.1f}{2000 / rtt:>26.1f}   (user {us:.1f} sys {ss:.1f})")


if __name__ == "__main__":
    main()
