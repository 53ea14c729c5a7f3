"""Instructions per exchange of the simlink process alone (callgrind), against bench_simlink.py's fake fc.

    python bench/callgrind_simlink.py [--n 4000]

Runs simlink under ``valgrind --tool=callgrind`` with instrumentation off until the measured window
(``callgrind_control -i on/off`` around ``--n`` exchanges after a warm-up) in the stack's configuration:
``--speed max``, ``--cpu`` (pinned: no busy-poll), the helix case's scenario (``gcs_scripts.experiments.sitl_flight``'s
scenario file: the ideal world, no ground, no disturbance), without and with ``--log`` (the log writer child is
not counted: it runs outside valgrind). The fake fc answers each state datagram with HIL_ACTUATOR_CONTROLS for its
``time_usec`` (armed, hover-ish thrust; the encoding precomputed); the resend timeout's floor is raised to its
ceiling (``_valgrind_config``), and the exit line's resend counts are printed under each case. The
load-independent measure of simlink's per-exchange work (user-space instructions; the syscalls' kernel time is
not in it); a bare Python UDP echo server measured the same way is the floor.
"""
from __future__ import annotations

import argparse
import os
import shutil
import socket
import struct
import subprocess
import sys
import tempfile
from pathlib import Path

from callgrind_fc import instructions, run_echo, toggle  # bench/ is on sys.path: python bench/callgrind_simlink.py

from mavlean import Encoder
from sitl_common import plantlink

HOVER = 0.5
COUNTERS = {"exchanges", "resends", "stale", "duplicate", "early_reads"}


def helix_scenario(directory: str) -> Path:
    """The scenario file bench_stack.py flies the helix with
    (gcs_scripts.experiments.sitl_flight.write_flight_files)."""
    from gcs_scripts.experiments.cases import load_cases
    from gcs_scripts.experiments.sitl_flight import write_flight_files

    _, scenario = write_flight_files(load_cases(), "helix", controller="pd_eso", flight_dir=Path(directory))
    return scenario


def _valgrind_config(directory: str) -> Path:
    """The resend timeout's floor at its ceiling (20 ms): under valgrind simlink runs ~50 times slower, and a
    floor of 0.5 ms wall resends states whose replies are on their way (a storm of stale replies that the
    general path takes), which is not the steady exchange this counts."""
    path = Path(directory) / "valgrind.yaml"
    path.write_text("link: {resend_timeout_min_ms: 20.0}\n", encoding="utf-8")
    return path


def run_simlink(n: int, log: bool, out: str, cpu: int) -> float:
    tmp = tempfile.mkdtemp()
    try:
        cmd = ["valgrind", "--tool=callgrind", "--instr-atstart=no", f"--callgrind-out-file={out}",
               sys.executable, "-m", "simlink", "--quiet", "--speed", "max", "--bind", "127.0.0.1:0",
               "--cpu", str(cpu), "--scenario", str(helix_scenario(tmp)),
               "--config", str(_valgrind_config(tmp))]
        if log:
            cmd += ["--log", os.path.join(tmp, "sim.mcap")]
        err = open(os.path.join(tmp, "stderr"), "w+")  # noqa: SIM115  (closed once the process is gone)
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            assert proc.stdout is not None
            line = proc.stdout.readline()
            port = int(line.rsplit(":", 1)[1])
            fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            fc.settimeout(120.0)
            fc.connect(("127.0.0.1", port))
            enc = Encoder(1, 1)
            warm = 1000
            replies = [plantlink.encode_controls(enc, time_usec=k * 2000, controls=(HOVER, 0.0, 0.0, 0.0), armed=True)
                       for k in range(warm + n + 10)]
            fc.send(replies[0])  # any valid frame: simlink learns its peer, then sends state 0
            t_of = struct.Struct("<Q").unpack_from

            def exchange() -> None:
                data = fc.recv(4096)
                fc.send(replies[t_of(data, 10)[0] // 2000])  # HIL_SENSOR's time_usec: the datagram's first frame

            for _ in range(warm):
                exchange()
            toggle(proc.pid, True)
            for _ in range(n):
                exchange()
            toggle(proc.pid, False)
        finally:
            proc.terminate()
            proc.wait()
            err.seek(0)
            counters = [line for line in err.read().splitlines() if "exchanges=" in line]
            err.close()
            if counters:  # resends and the like: a window with many is not the steady exchange's count
                print("   ", " ".join(w for w in counters[-1].split() if w.split("=")[0] in COUNTERS), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return instructions(out) / n


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--n", type=int, default=4000)
    ap.add_argument("--cpu", type=int, default=max(os.sched_getaffinity(0)))
    ap.add_argument("--no-echo", action="store_true", help="skip the floor")
    args = ap.parse_args()
    if shutil.which("valgrind") is None:
        sys.exit("callgrind_simlink: valgrind is not installed")
    os.sched_setaffinity(0, {args.cpu})
    tmp = tempfile.mkdtemp()
    print(f"{'case':<22}{'instructions per exchange':>28}")
    if not args.no_echo:
        print(f"{'udp echo (floor)':<22}{run_echo(args.n, os.path.join(tmp, 'echo.out')):>28,.0f}", flush=True)
    for name, log in [("simlink", False), ("simlink + --log", True)]:
        out = os.path.join(tmp, name.replace(" ", "_").replace("+", "").replace("-", "") + ".out")
        print(f"{name:<22}{run_simlink(args.n, log, out, args.cpu):>28,.0f}", flush=True)
    shutil.rmtree(tmp, ignore_errors=True)


if __name__ == "__main__":
    main()
