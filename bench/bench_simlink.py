"""Per-exchange cost of the simlink process alone, with a fake flight controller that answers at once.

    python bench/bench_simlink.py [--n 20000] [--cpu 1]        (REPEAT=k in the environment: best of k runs)

The counterpart of bench_fc.py: simlink (``--speed max``, the default world, ``--cpu`` as ``sitl up`` pins it)
against a loop in this process, pinned on the same CPU, that answers each state datagram with
HIL_ACTUATOR_CONTROLS for its ``time_usec`` (armed, hover thrust; the encoding is precomputed: this side does
nothing but recvfrom, a struct read and sendto). Reports the round trip and simlink's CPU time per exchange
(utime + stime from /proc), without and with ``--log``, next to the floor (a bare Python UDP echo on the same CPU).
"""
from __future__ import annotations

import argparse
import os
import socket
import struct
import subprocess
import sys
import tempfile
import time

from mavlean import Encoder
from sitl_common import plantlink

TICKS = os.sysconf("SC_CLK_TCK")
REPEAT = int(os.environ.get("REPEAT", "3"))

ECHO = r'''
import socket
s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(("127.0.0.1", 0))
print(s.getsockname()[1], flush=True)
while True:
    data, addr = s.recvfrom(8192)
    s.sendto(data[:60], addr)
'''


def cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        parts = f.read().rsplit(")", 1)[1].split()
    return (int(parts[11]) + int(parts[12])) / TICKS


def run_simlink(n: int, cpu: int, log: bool) -> tuple[float, float]:
    tmp = tempfile.mkdtemp()
    cmd = [sys.executable, "-m", "simlink", "--quiet", "--speed", "max", "--bind", "127.0.0.1:0", "--cpu", str(cpu)]
    if log:
        cmd += ["--log", os.path.join(tmp, "sim.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    assert proc.stdout is not None
    line = proc.stdout.readline()
    port = int(line.rsplit(":", 1)[1])
    fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fc.settimeout(5.0)
    fc.connect(("127.0.0.1", port))
    enc = Encoder(1, 1)
    warm = 1000
    total = warm + n
    replies = [plantlink.encode_controls(enc, time_usec=k * 2000, controls=(0.5, 0.0, 0.0, 0.0), armed=True)
               for k in range(total)]
    fc.send(replies[0])  # any valid frame: simlink learns its peer, then sends state 0
    t_of = struct.Struct("<Q").unpack_from
    recv, send = fc.recv, fc.send

    def exchange(k: int) -> None:
        data = recv(4096)
        t = t_of(data, 10)[0]  # HIL_SENSOR's time_usec (simlink's HIL_SENSOR is the datagram's first frame)
        send(replies[t // 2000])

    for k in range(warm):
        exchange(k)
    c0, w0 = cpu_s(proc.pid), time.perf_counter()
    for k in range(warm, total):
        exchange(k)
    w1, c1 = time.perf_counter(), cpu_s(proc.pid)
    proc.terminate()
    proc.wait()
    return (w1 - w0) / n * 1e6, (c1 - c0) / n * 1e6


def run_echo(n: int, cpu: int) -> tuple[float, float]:
    proc = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    os.sched_setaffinity(proc.pid, {cpu})
    assert proc.stdout is not None
    port = int(proc.stdout.readline())
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.settimeout(5.0)
    data = bytes(316)
    for _ in range(500):
        s.sendto(data, ("127.0.0.1", port))
        s.recvfrom(4096)
    c0, w0 = cpu_s(proc.pid), time.perf_counter()
    for _ in range(n):
        s.sendto(data, ("127.0.0.1", port))
        s.recvfrom(4096)
    w1, c1 = time.perf_counter(), cpu_s(proc.pid)
    proc.kill()
    proc.wait()
    return (w1 - w0) / n * 1e6, (c1 - c0) / n * 1e6


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--n", type=int, default=20000)
    ap.add_argument("--cpu", type=int, default=max(os.sched_getaffinity(0)))
    args = ap.parse_args()
    os.sched_setaffinity(0, {args.cpu})
    print(f"{'case':<22}{'round trip us':>15}{'simlink cpu us':>16}")
    for name, fn in [("udp echo (floor)", lambda: run_echo(args.n, args.cpu)),
                     ("simlink", lambda: run_simlink(args.n, args.cpu, False)),
                     ("simlink + --log", lambda: run_simlink(args.n, args.cpu, True))]:
        rtt, cpu = min(fn() for _ in range(REPEAT))
        print(f"{name:<22}{rtt:>15.1f}{cpu:>16.1f}")


if __name__ == "__main__":
    main()
