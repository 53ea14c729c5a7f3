"""Real-time factor of the full SITL stack: simlink + fc processes in lockstep, a GCS streaming setpoints.

    python bench/bench_stack.py [--case helix] [--duration 30] [--runs 3] [--speed max] [--no-pin] [--no-logs]
                                [--foxglove off|logs|live|compare]

Flies the case through MAVLink/UDP at the default rates (physics 1 kHz, 500 Hz exchanges, GCS setpoints at
50 Hz, onboard logs on) with the CPU placement ``sitl up`` uses, ``--runs`` times, and prints per run the
simulated seconds per wall second over the armed part of the flight and where the CPU time went (each
process's user and system time per exchange, from /proc, log writers included), then the median real-time
factor, and the floor: a bare UDP round trip between two Python processes on one CPU and across two.

The baseline, measured in the same invocation with the same CPU placement: a naive pymavlink ping-pong of the
plant-link messages (one process encodes HIL_SENSOR + ODOMETRY with pymavlink and sends them in one datagram,
the other parses them with pymavlink and answers HIL_ACTUATOR_CONTROLS; no physics, no control, no logs,
no telemetry), 500 exchanges per simulated second. The bench prints the stack's real-time factor, the
ping-pong's, and their ratio (stack / ping-pong).

``--lossy``: each run also flies twice through a UDP relay process between fc and simlink
(``tests/sitl/relay.py``, seeded), once passing everything and once dropping 5 %, duplicating 2 % and reordering
2 % of the datagrams each way, and the bench prints the lossy / lossless wall-time ratio of the armed flight (the
cost of the losses alone, the relay's own hop being in both).
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

from gcs_scripts.experiments.cases import PAPER_CASES, load_cases
from gcs_scripts.experiments.sitl_flight import write_flight_files
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack, start_live
from sitl_common.cpus import move, others, plan_cpus
from sitl_common.foxglove_out import LOGS_ENV


def cpu_seconds(pid: int) -> tuple[float, float]:
    """(user, system) CPU seconds of a live process, from /proc/PID/stat."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    tick = os.sysconf("SC_CLK_TCK")
    return int(fields[11]) / tick, int(fields[12]) / tick


def children(pid: int) -> list[int]:
    """Direct children of a live process (its log writer)."""
    try:
        return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]
    except OSError:
        return []


def processes(stack: Stack) -> dict[str, int]:
    """Name -> pid of every process of the stack (simlink, fc and their log writers)."""
    assert stack.sim is not None and stack.fc is not None
    out = {}
    for name, child in (("simlink", stack.sim), ("fc", stack.fc)):
        out[name] = child.proc.pid
        for k, pid in enumerate(children(child.proc.pid)):
            out[f"{name} log{'' if k == 0 else k}"] = pid
    return out


def snapshot(pids: dict[str, int]) -> dict[str, tuple[float, float]]:
    out = {name: cpu_seconds(pid) for name, pid in pids.items()}
    t = os.times()
    out["gcs (this)"] = (t.user, t.system)
    return out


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


def udp_floor_us(cpus: tuple[int, int] | None = None, n: int = 3000) -> float:
    """Median round trip of a 300-byte datagram to an echo process (both blocking): the wake-up floor.
    ``cpus``: (this process's CPU, the echo's CPU) for the measurement; None leaves placement to the kernel."""
    import socket
    import statistics
    import subprocess
    import sys

    child = subprocess.Popen([sys.executable, "-c", ECHO], stdout=subprocess.PIPE, text=True)
    mine = os.sched_getaffinity(0)
    if cpus is not None:
        os.sched_setaffinity(child.pid, {cpus[1]})
        os.sched_setaffinity(0, {cpus[0]})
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
    os.sched_setaffinity(0, mine)
    return statistics.median(samples) * 1e6


FOXGLOVE_MODES = {"off": "no Foxglove channels", "logs": "Foxglove channels in the logs",
                  "live": "Foxglove channels in the logs and live on a WebSocket"}


PONG = (
    "import socket, sys\n"
    "from pymavlink.dialects.v20 import common as m\n"
    "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.bind(('127.0.0.1', 0))\n"
    "print(s.getsockname()[1], flush=True)\n"
    "mav = m.MAVLink(None, 1, 1)\n"
    "while True:\n"
    "    data, addr = s.recvfrom(2048)\n"
    "    if data == b'stop':\n"
    "        break\n"
    "    msgs = mav.parse_buffer(data) or []\n"
    "    t = msgs[-1].time_usec\n"
    "    out = m.MAVLink_hil_actuator_controls_message(t, [0.25, 0.0, 0.0, 0.0] + [0.0] * 12, 129, 0)\n"
    "    s.sendto(out.pack(mav), addr)\n"
)
PING = (
    "import socket, sys, time\n"
    "from pymavlink.dialects.v20 import common as m\n"
    "port, n = int(sys.argv[1]), int(sys.argv[2])\n"
    "s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM); s.connect(('127.0.0.1', port))\n"
    "mav = m.MAVLink(None, 1, 200)\n"
    "nan = float('nan')\n"
    "t0 = time.perf_counter()\n"
    "for k in range(n):\n"
    "    t = k * 2000\n"
    "    a = m.MAVLink_hil_sensor_message(t, 0.1, 0.2, -9.8, 0.01, 0.02, 0.03, 0.2, 0.0, 0.4, 1013.0, 0.0, 1.5,"
    " 20.0, 0x1fff, 0).pack(mav)\n"
    "    b = m.MAVLink_odometry_message(t, 1, 2, 0.1, 0.2, -1.5, [1.0, 0.0, 0.0, 0.0], 0.1, 0.2, 0.3, 0.01, 0.02,"
    " 0.03, [nan] + [0.0] * 20, [nan] + [0.0] * 20, 0, 0, 0).pack(mav)\n"
    "    s.send(a + b)\n"
    "    msgs = mav.parse_buffer(s.recv(2048)) or []\n"
    "    assert msgs[-1].time_usec == t\n"
    "print(time.perf_counter() - t0, flush=True)\n"
)


def ping_pong_factor(cpu: int | None, n: int = 5000) -> float:
    """Real-time factor of the naive pymavlink ping-pong (module docstring), both processes on ``cpu``."""
    import subprocess
    import sys

    pong = subprocess.Popen([sys.executable, "-c", PONG], stdout=subprocess.PIPE, text=True)
    port = 0
    try:
        if cpu is not None:
            os.sched_setaffinity(pong.pid, {cpu})
        assert pong.stdout is not None
        port = int(pong.stdout.readline())
        ping = subprocess.Popen([sys.executable, "-c", PING, str(port), str(n)], stdout=subprocess.PIPE, text=True)
        if cpu is not None:
            os.sched_setaffinity(ping.pid, {cpu})  # before it imports pymavlink: the loop runs there
        out, _ = ping.communicate(timeout=300)
        wall = float(out.strip().splitlines()[-1])
    finally:
        import socket

        if port:
            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as stop:
                stop.sendto(b"stop", ("127.0.0.1", port))
        else:
            pong.kill()
        pong.wait(timeout=10)
    return n * 0.002 / wall


def fly_once(args: argparse.Namespace, cpu: int | None, *,
             relay_probs: tuple[float, float, float] | None = None, foxglove: str = "logs") -> tuple[float, float]:
    """One flight; prints its numbers and returns its real-time factor and the armed flight's wall time.
    ``foxglove``: a key of ``FOXGLOVE_MODES``."""
    book = load_cases(overrides={"cases": {args.case: {"duration_s": args.duration}}})
    case = book.cases[args.case]
    mine = os.sched_getaffinity(0)
    with tempfile.TemporaryDirectory() as tmp:
        flight = Path(tmp)
        fc_path, scenario = write_flight_files(book, args.case, controller="pd_eso", flight_dir=flight)
        marks: dict[str, float] = {}
        vehicle = Vehicle("udpin:127.0.0.1:0")

        cpu_armed: dict[str, tuple[float, float]] = {}
        pids: dict[str, int] = {}

        def on_message(msg: object) -> None:
            if vehicle.case_t0_ms is not None and "armed" not in marks:
                marks["armed"] = time.perf_counter()
                cpu_armed.update(snapshot(pids))

        vehicle.on_message = on_message
        live = start_live(0, cpu) if foxglove == "live" else None
        env = {LOGS_ENV: "0"} if foxglove == "off" else ({} if live is None else live.env(0))
        print(f"{FOXGLOVE_MODES[foxglove]}:")
        relay = None
        extra: list[str] = []
        sim_port = 0
        if relay_probs is not None:  # the tests' relay, in its own process on the GCS's CPUs
            import socket
            import subprocess
            import sys

            with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
                probe.bind(("127.0.0.1", 0))
                sim_port = probe.getsockname()[1]
            script = Path(__file__).resolve().parents[1] / "tests" / "sitl" / "relay.py"
            relay = subprocess.Popen([sys.executable, str(script), str(sim_port), "10", *map(str, relay_probs)],
                                     stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
            if cpu is not None:
                os.sched_setaffinity(relay.pid, others(cpu))
            assert relay.stdout is not None
            extra = ["--sim", f"127.0.0.1:{int(relay.stdout.readline())}"]
        stack = Stack(speed=args.speed, fc_config=fc_path, scenario=scenario, sim_config=args.sim_config,
                      log_dir=None if args.no_logs else flight, sim_port=sim_port, gcs_bind=0, api_bind=0,
                      api_remote=f"127.0.0.1:{vehicle.local_port}", gcs_remote="127.0.0.1:9", cpu=cpu,
                      extra_fc_args=extra, env=env)
        stack.start()
        if cpu is not None:
            move(others(cpu))  # the GCS with the log writers, off the lockstep pair's CPU
        try:
            vehicle.wait_heartbeat()
            pids.update(processes(stack))
            vehicle.fly(case.trajectory, duration_s=case.duration_s)
            end = time.perf_counter()
            cpu1 = snapshot(pids)
        finally:
            stack.stop()
            vehicle.close()
            if live is not None:
                print(f"  live server: {live.received} messages received")
                live.close()
            move(mine)
            if relay is not None:
                relay_counts, _ = relay.communicate(timeout=10)
        wall = end - marks["armed"]
        factor = case.duration_s / wall
        exchanges = case.duration_s * 500
        label = "" if relay_probs is None else f"through the relay {relay_probs} (drop, dup, reorder): "
        print(f"{label}armed flight: {wall:.2f} s wall -> real-time factor {factor:.1f}x "
              f"({wall / exchanges * 1e6:.0f} us wall per exchange, {exchanges:.0f} exchanges)")
        per = {}
        for name in cpu_armed:
            user, sys_ = ((cpu1[name][k] - cpu_armed[name][k]) / exchanges * 1e6 for k in (0, 1))
            per[name] = user + sys_
            print(f"  {name:<12} {user + sys_:6.0f} us CPU per exchange (user {user:.0f}, system {sys_:.0f})")
        pair = per.get("simlink", 0.0) + per.get("fc", 0.0)
        rest = sum(v for k, v in per.items() if k not in ("simlink", "fc"))
        where = f"CPU {cpu}" if cpu is not None else "their CPUs"
        print(f"  per exchange: simlink + fc {pair:.0f} us of CPU on {where}, log writers + GCS {rest:.0f} us on the "
              f"others, {wall / exchanges * 1e6:.0f} us of wall time (the busier side sets the pace)")
        print("  " + (stack.sim.text().splitlines()[-1] if stack.sim and stack.sim.text() else ""))
        fc_lines = [line for line in (stack.fc.text().splitlines() if stack.fc else []) if "plant_early_reads" in line]
        if fc_lines:
            print("  " + fc_lines[-1])
        if relay is not None:
            print("  relay: " + relay_counts.strip())
        return factor, wall


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", choices=PAPER_CASES, default="helix")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per flight")
    parser.add_argument("--runs", type=int, default=3, help="flights; the median is the result")
    parser.add_argument("--speed", default="max")
    parser.add_argument("--no-logs", action="store_true", help="run simlink and fc without MCAP logs")
    parser.add_argument("--sim-config", type=Path, default=None, help="simlink YAML (e.g. link.spin_us)")
    parser.add_argument("--lossy", action="store_true",
                        help="also fly each run through an impairing relay (5 %% drop, 2 %% dup, 2 %% reorder)")
    parser.add_argument("--no-pin", action="store_true",
                        help="leave CPU placement to the kernel (default: simlink + fc on one CPU, as sitl up does)")
    parser.add_argument("--foxglove", choices=[*FOXGLOVE_MODES, "compare"], default="logs",
                        help="Foxglove channels: off, in the logs (default, as sitl paper), logs and live (as sitl "
                             "up --foxglove); compare: each run flies off, logs and live in turn, and the medians' "
                             "ratios to off are printed")
    args = parser.parse_args()
    all_cpus = sorted(os.sched_getaffinity(0))
    cpu = None if args.no_pin else plan_cpus(1)[0]
    where = f"simlink + fc on CPU {cpu}, log writers and GCS on the others" if cpu is not None \
        else "placed by the kernel, busy-polling"
    print(f"case {args.case}, {args.duration:g} s simulated per flight, speed {args.speed}, "
          f"logs {'off' if args.no_logs else 'on'}, {where}")
    if args.foxglove == "compare":  # each run flies off, logs and live in turn: the same machine load
        modes = list(FOXGLOVE_MODES)
        by_mode: dict[str, list[float]] = {m: [] for m in modes}
        for _ in range(max(1, args.runs)):
            for mode in modes:
                by_mode[mode].append(fly_once(args, cpu, foxglove=mode)[0])
        base = statistics.median(by_mode["off"])
        for mode, runs in by_mode.items():
            print(f"real-time factor, {FOXGLOVE_MODES[mode]}, median of {len(runs)}: {statistics.median(runs):.1f}x "
                  f"(runs: {', '.join(f'{f:.1f}' for f in runs)}), {statistics.median(runs) / base:.3f} of off")
        return
    factors, lossy_ratios, pongs = [], [], []
    for _ in range(max(1, args.runs)):
        factor, _ = fly_once(args, cpu, foxglove=args.foxglove)
        factors.append(factor)
        if args.lossy:  # the same relay process without and with impairment: the cost of the losses alone
            clean_wall = fly_once(args, cpu, relay_probs=(0.0, 0.0, 0.0))[1]
            lossy_ratios.append(fly_once(args, cpu, relay_probs=(0.05, 0.02, 0.02))[1] / clean_wall)
        pongs.append(ping_pong_factor(cpu))  # interleaved with the flights: the same machine load
        print(f"naive pymavlink ping-pong of the plant-link messages: {pongs[-1]:.1f}x; "
              f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    stack_rtf, pong_rtf = statistics.median(factors), statistics.median(pongs)
    print(f"real-time factor, median of {len(factors)}: {stack_rtf:.1f}x "
          f"(runs: {', '.join(f'{f:.1f}' for f in factors)})")
    print(f"naive pymavlink ping-pong, median of {len(pongs)}: {pong_rtf:.1f}x "
          f"(runs: {', '.join(f'{f:.1f}' for f in pongs)})")
    print(f"ratio stack / ping-pong: {stack_rtf / pong_rtf:.2f} (target >= 2)")
    if lossy_ratios:
        print(f"lossy / lossless relay, wall time of the armed flight, median: {statistics.median(lossy_ratios):.2f} "
              f"(runs: {', '.join(f'{r:.2f}' for r in lossy_ratios)}; target <= 2)")
    print("floor: a bare blocking UDP round trip between two Python processes here (an exchange needs one, "
          "plus simlink's and fc's compute):")
    if len(all_cpus) >= 2:
        print(f"  both on CPU {all_cpus[-1]}: {udp_floor_us((all_cpus[-1], all_cpus[-1])):.0f} us; "
              f"on CPUs {all_cpus[0]} and {all_cpus[-1]}: {udp_floor_us((all_cpus[0], all_cpus[-1])):.0f} us; "
              f"placed by the kernel: {udp_floor_us():.0f} us")
    else:
        print(f"  {udp_floor_us():.0f} us")


if __name__ == "__main__":
    main()
