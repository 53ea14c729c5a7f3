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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", choices=PAPER_CASES, default="helix")
    parser.add_argument("--duration", type=float, default=10.0)
    parser.add_argument("--speed", default="max")
    parser.add_argument("--no-logs", action="store_true", help="run simlink and fc without MCAP logs")
    args = parser.parse_args()
    book = load_cases(overrides={"cases": {args.case: {"duration_s": args.duration}}})
    case = book.cases[args.case]
    with tempfile.TemporaryDirectory() as tmp:
        flight = Path(tmp)
        fc_path, scenario = write_flight_files(book, args.case, eso=True, flight_dir=flight)
        marks: dict[str, float] = {}
        vehicle = Vehicle("udpin:127.0.0.1:0")

        def on_message(msg: object) -> None:
            if vehicle.case_t0_ms is not None and "armed" not in marks:
                marks["armed"] = time.perf_counter()

        vehicle.on_message = on_message
        stack = Stack(speed=args.speed, fc_config=fc_path, scenario=scenario,
                      log_dir=None if args.no_logs else flight, sim_port=0, gcs_bind=0, api_bind=0,
                      api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9")
        stack.start()
        try:
            vehicle.wait_heartbeat()
            assert stack.sim is not None and stack.fc is not None
            cpu0 = {"simlink": cpu_seconds(stack.sim.proc.pid), "fc": cpu_seconds(stack.fc.proc.pid),
                    "gcs (this)": time.process_time()}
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
        print("CPU seconds per simulated second over the whole run (pre-arm included):")
        for name in cpu0:
            print(f"  {name:<11} {(cpu1[name] - cpu0[name]) / case.duration_s:.3f}")
        exchanges = case.duration_s * 500
        print(f"exchanges: {exchanges:.0f} in the armed part -> {wall / exchanges * 1e6:.0f} us wall each")
        print(stack.sim.text().splitlines()[-1] if stack.sim and stack.sim.text() else "")


if __name__ == "__main__":
    main()
