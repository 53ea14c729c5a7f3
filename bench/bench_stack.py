"""Real-time factor of the full SITL stack: simlink + fc processes in lockstep, a GCS streaming setpoints.

    python bench/bench_stack.py [--case helix] [--duration 10] [--speed max]

Flies the case through MAVLink/UDP at the default rates (physics 1 kHz, 500 Hz exchanges, GCS setpoints at
50 Hz) and prints simulated seconds per wall second over the armed part of the flight, plus where the CPU
time went: each process's user+system seconds per simulated second (from /proc), and the exchange count.
"""

from __future__ import annotations

import argparse
import os
import tempfile
import time
from pathlib import Path

from gcs_scripts.cases import PAPER_CASES, load_cases
from gcs_scripts.client import Vehicle
from gcs_scripts.launch import Stack
from gcs_scripts.sitl_flight import write_flight_files


def cpu_seconds(pid: int) -> float:
    """User + system CPU seconds of a live process, from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


ECHO = (
    "import socket, sys\n"
    "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0))\n"
    "print(s.getsockname()[1], flush=True)\n"
    "while True:\n"
    "    data, addr = s.recvfrom(2048)\n"
    "    if data == b'stop':\n"
    "        break\n"
    "    s.sendto(data, addr)\n"
)


def udp_floor_us(n: int = 3000) -> float:
    """Median round trip of a 300-byte datagram to an echo process (both blocking): the wake-up floor."""
    import socket
    import statistics
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    assert child.stdout is not None
    port = int(child.stdout.readline())
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.settimeout(5.0)
    payload = bytes(300)
    samples = []
    for _ in range(n):
        t0 = time.perf_counter()
        sock.sendto(payload, ("127.0.0.1", port))
        sock.recvfrom(2048)
        samples.append(time.perf_counter() - t0)
    sock.sendto(b"stop", ("127.0.0.1", port))
    child.wait(timeout=10)
    return statistics.median(samples) * 1e6


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", choices=PAPER_CASES, default="helix")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--speed", default="max")
    parser.add_argument("--no-logs", action="store_true", help="run simlink and fc without MCAP logs")
    parser.add_argument("--sim-config", type=Path, default=None, help="simlink YAML (e.g. link.spin_us)")
    args = parser.parse_args()
    book = load_cases(overrides={"cases": {args.case: {"duration_s": args.duration}}})
    case = book.cases[args.case]
    with tempfile.TemporaryDirectory() as tmp:
        flight = Path(tmp)
        fc_path, scenario = write_flight_files(book, args.case, eso=True, flight_dir=flight)
        marks: dict[str, float] = {}
        vehicle = Vehicle("udpin:127.0.0.1:0")

        cpu_armed: dict[str, float] = {}

        def on_message(msg: object) -> None:
            if vehicle.case_t0_ms is not None and "armed" not in marks:
                marks["armed"] = time.perf_counter()
                assert stack.sim is not None and stack.fc is not None
                cpu_armed.update({"simlink": cpu_seconds(stack.sim.proc.pid), "fc": cpu_seconds(stack.fc.proc.pid),
                                  "gcs (this)": time.process_time()})

        vehicle.on_message = on_message
        stack = Stack(speed=args.speed, fc_config=fc_path, scenario=scenario, sim_config=args.sim_config,
                      log_dir=None if args.no_logs else flight, sim_port=0, gcs_bind=0, api_bind=0,
                      api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9")
        stack.start()
        try:
            vehicle.wait_heartbeat()
            assert stack.sim is not None and stack.fc is not None
            vehicle.fly(case.trajectory, duration_s=case.duration_s)
            end = time.perf_counter()
            cpu1 = {"simlink": cpu_seconds(stack.sim.proc.pid), "fc": cpu_seconds(stack.fc.proc.pid),
                    "gcs (this)": time.process_time()}
        finally:
            stack.stop()
            vehicle.close()
        wall = end - marks["armed"]
        print(f"case {args.case}, {case.duration_s:g} s simulated, speed {args.speed}, "
              f"logs {'off' if args.no_logs else 'on'}")
        print(f"armed flight: {wall:.2f} s wall -> real-time factor {case.duration_s / wall:.1f}x")
        exchanges = case.duration_s * 500
        print(f"exchanges: {exchanges:.0f} in the armed part -> {wall / exchanges * 1e6:.0f} us wall each")
        print("CPU per exchange in the armed part (includes each process's bounded busy-poll while it waits):")
        for name in cpu_armed:
            print(f"  {name:<11} {(cpu1[name] - cpu_armed[name]) / exchanges * 1e6:6.0f} us")
        print(stack.sim.text().splitlines()[-1] if stack.sim and stack.sim.text() else "")
        print(f"floor: a bare blocking UDP round trip between two Python processes here: {udp_floor_us():.0f} us "
              "(an exchange needs one, plus simlink's and fc's compute)")


if __name__ == "__main__":
    main()
