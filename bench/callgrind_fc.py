"""Instructions per exchange of the fc process alone (callgrind), against bench_fc.py's fake plant.

    python bench/callgrind_fc.py [--n 2000]

Runs fc under ``valgrind --tool=callgrind`` with instrumentation off until the measured window (``callgrind_control
-i on/off`` around ``--n`` exchanges after bench_fc.py's warm-up), for fc disarmed, armed (AUTO.LOITER hold) and
armed with ``--log`` (the log writer child is not counted: it runs outside valgrind). The load-independent
measure of fc's per-exchange work (user-space instructions; the syscalls' kernel time is not in it). A bare
Python UDP echo server is measured the same way as the floor.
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

from bench_fc import ECHO, HOVER  # bench/ is on sys.path: python bench/callgrind_fc.py
from pymavlink.dialects.v20 import common as mavlink

from mavlean import Encoder
from sitl_common import plantlink


def _instructions(path: str) -> int:
    with open(path) as f:
        m = re.search(r"^totals:\s+(\d+)", f.read(), re.M)
    assert m is not None, f"{path}: no totals line"
    return int(m.group(1))


def _toggle(pid: int, on: bool) -> None:
    subprocess.run(["callgrind_control", "-i", "on" if on else "off", str(pid)], check=True, capture_output=True)


def run_fc(n: int, armed: bool, log: bool, out: str) -> float:
    plant = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    plant.bind(("127.0.0.1", 0))
    gcs = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    gcs.bind(("127.0.0.1", 0))
    tmp = tempfile.mkdtemp()
    cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
           sys.executable, "-m", "fc", "--quiet", "--sim", f"127.0.0.1:{plant.getsockname()[1]}",
           "--gcs-bind", "0", "--gcs-remote", f"127.0.0.1:{gcs.getsockname()[1]}", "--api-bind", "0",
           "--api-remote", "127.0.0.1:0"]
    if log:
        cmd += ["--log", os.path.join(tmp, "fc.mcap")]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        match = re.search(r"gcs udp://[\d.]+:(\d+)", line)
        assert match is not None, f"fc did not start: {line!r}"
        gcs_port = int(match.group(1))
        plant.settimeout(120.0)
        _, fc_addr = plant.recvfrom(1024)
        enc = Encoder(1, 200)
        warm = 500
        grams = [plantlink.encode_state(enc, time_usec=(k + 1) * 2000, state=HOVER, accel_enu=(0, 0, 0),
                                        gravity_mps2=9.8) for k in range(warm + n)]

        def exchange(k: int) -> None:
            t = (k + 1) * 2000
            plant.sendto(grams[k], fc_addr)
            while True:
                data, _ = plant.recvfrom(4096)
                if data[7] == 93 and int.from_bytes(data[10:18], "little") == t:
                    return

        for k in range(warm // 2):
            exchange(k)
        if armed:
            mav = mavlink.MAVLink(None, 255, 190)
            gcs.sendto(mav.command_long_encode(1, 1, 400, 0, 1, 0, 0, 0, 0, 0, 0).pack(mav), ("127.0.0.1", gcs_port))
            gcs.settimeout(60.0)
            while not any(m.get_type() == "COMMAND_ACK" for m in mav.parse_buffer(gcs.recvfrom(65536)[0]) or []):
                pass
        for k in range(warm // 2, warm):
            exchange(k)
        _toggle(proc.pid, True)
        for k in range(warm, warm + n):
            exchange(k)
        _toggle(proc.pid, False)
    finally:
        proc.terminate()
        proc.wait()
        shutil.rmtree(tmp, ignore_errors=True)
    return _instructions(out) / n


def run_echo(n: int, out: str) -> float:
    proc = subprocess.Popen(["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
                             sys.executable, "-c", ECHO], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    try:
        assert proc.stdout is not None
        port = int(proc.stdout.readline())
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.settimeout(60.0)
        data = bytes(330)
        for _ in range(200):
            s.sendto(data, ("127.0.0.1", port))
            s.recvfrom(4096)
        _toggle(proc.pid, True)
        for _ in range(n):
            s.sendto(data, ("127.0.0.1", port))
            s.recvfrom(4096)
        _toggle(proc.pid, False)
    finally:
        proc.terminate()
        proc.wait()
    return _instructions(out) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=2000)
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("callgrind_fc: valgrind is not installed")
    tmp = tempfile.mkdtemp()
    print(f"{'case':<22}{'instructions per exchange':>28}")
    print(f"{'udp echo (floor)':<22}{run_echo(args.n, os.path.join(tmp, 'echo.out')):>28,.0f}", flush=True)
    for name, armed, log in [("fc disarmed", False, False), ("fc armed", True, False),
                             ("fc armed + --log", True, True)]:
        out = os.path.join(tmp, name.replace(" ", "_") + ".out")
        print(f"{name:<22}{run_fc(args.n, armed, log, out):>28,.0f}", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
