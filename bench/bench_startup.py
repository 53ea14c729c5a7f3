"""Where the wall time of start-up goes: ``sitl up`` to ready, one ``sitl paper --case step``, the fixture.

    python bench/bench_startup.py [--runs 3] [--only up|paper|fixture|cpu] [--importtime]

Each run starts the real command in a fresh process with ``SITL_STARTUP_TRACE`` naming a file: every process of
the stack (the command, simlink, fc, their log writers, ``sitl paper``'s zygote and pool workers) appends its
start-up timestamps and CPU times to it (``sitl_common.startup.mark``), and the bench prints, per event, its
median time since the command was spawned, the median step from the same process's previous event (interpreter
and imports, numba cache load and each warm-up, log writers, sockets, GCS connect, arm, flight, stop, trace
rebuild) and the median CPU time the process used in that step (nearly independent of the host's load), over
``--runs`` runs.

- ``up``: ``sitl up --free-ports``; ready is fc answering a GCS: the bench sends HEARTBEAT to fc's GCS port (as
  QGC does) and times fc's first datagram back (the headline) and its first HEARTBEAT (fc's 1 Hz); then SIGINT
  and the time to exit.
- ``paper``: ``sitl paper --case step`` (two SITL flights, the in-process reference, report and figures): the
  command (its imports, the ground station's warm-up ``paper:warm``, the references, report, figures), the zygote,
  and per pool worker (forked after ``paper:warm``) its flight from its stack's spawn to its trace.
- ``fixture``: the ``sitl_vehicle`` fixture's set-up (stack started, heartbeat and position received) and
  tear-down (stack stopped, logs complete), in this process, as pytest runs it.
- ``--importtime``: also ``python -X importtime`` of each process's entry module: the ten largest imports.
- ``cpu`` (only with ``--only``): the CPU time (user + system, from the interpreter's exec) each of fc and simlink
  has used at each of its start marks up to ready, as ``sitl up`` starts them (free ports, no log), median of
  ``--runs``: what a start costs an idle core, nearly independent of the host's load.

The targets (docs/performance.md "Start-up") are absolute wall times on the project's 2-core machine with warm
numba caches; the bench prints ``uptime`` first, since the host is shared.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
ROLES = {"sim:start": "sim", "fc:start": "fc", "logchild:imported": "log", "zygote:start": "zygote",
         "worker:start": "worker"}
# the mark before each role's first
SPAWNS = {"sim": "|stack:spawn-sim", "fc": "|stack:spawn-fc", "log": "|log:spawn", "zygote": "|zygote:spawn",
          "worker": "|paper:warm"}
CPU = "@cpu"  # suffix of the key holding the CPU time (s) a process had used at an event


def read_trace(path: Path, t0_ns: int) -> dict[str, float]:
    """``SITL_STARTUP_TRACE`` lines -> {key: seconds since t0, key + CPU: the process's CPU seconds then}. A key
    is ``ROLE[N]|EVENT[#K]``: the process's role (sim, fc, log, zygote, worker (``sitl paper``'s pool), or cmd
    for the command) numbered by start order, and the event's occurrence in that process."""
    rows = [line.split() for line in path.read_text().splitlines()] if path.exists() else []
    roles: dict[int, str] = {}
    counts: dict[str, int] = defaultdict(int)
    seen: dict[tuple[int, str], int] = defaultdict(int)
    out: dict[str, float] = {}
    for pid_text, event, t_text, *cpu_text in rows:  # (a baseline's tree may write no CPU column)
        pid = int(pid_text)
        if pid not in roles:
            role = ROLES.get(event, "cmd")
            counts[role] += 1
            roles[pid] = role if role == "cmd" else f"{role}{counts[role]}"
        seen[(pid, event)] += 1
        k = seen[(pid, event)]
        key = f"{roles[pid]}|{event}" + (f"#{k}" if k > 1 else "")
        out[key] = (int(t_text) - t0_ns) * 1e-9
        if cpu_text:
            out[key + CPU] = int(cpu_text[0]) * 1e-9
    return out


def heartbeat_bytes() -> bytes:
    from pymavlink.dialects.v20 import common as mavlink

    mav = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    return mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0).pack(mav)


def run_up(trace: Path, env: dict[str, str], tree: Path) -> dict[str, float]:
    """``sitl up --free-ports``: spawn -> running -> fc's HEARTBEAT to a GCS that greeted it -> SIGINT -> exit."""
    t0 = time.time_ns()
    proc = subprocess.Popen([sys.executable, "-m", "gcs_scripts.cli", "up", "--free-ports"], cwd=tree, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    assert proc.stdout is not None
    gcs_port = None
    marks: dict[str, float] = {}
    for line in proc.stdout:
        found = re.search(r"gcs udp://[\d.]+:(\d+)", line)
        if found:
            gcs_port = int(found.group(1))
        if line.startswith("sitl up: running"):
            marks["bench|running seen"] = (time.time_ns() - t0) * 1e-9
            break
    if gcs_port is None:
        proc.kill()
        raise RuntimeError(f"sitl up did not start:\n{proc.communicate()[1]}")
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(0.05)
    deadline = time.monotonic() + 30.0
    hb = heartbeat_bytes()
    got = False
    while not got and time.monotonic() < deadline:
        sock.sendto(hb, ("127.0.0.1", gcs_port))
        try:
            while True:
                data = sock.recv(4096)
                marks.setdefault("bench|fc answers (first datagram)", (time.time_ns() - t0) * 1e-9)
                # MAVLink 2 HEARTBEAT: magic 0xFD, message id 0 (bytes 7..9); fc sends it at 1 Hz
                if data[:1] == b"\xfd" and data[7:10] == b"\x00\x00\x00":
                    got = True
                    break
        except TimeoutError:
            continue
    marks["bench|fc heartbeat received"] = (time.time_ns() - t0) * 1e-9
    sock.close()
    t_int = time.time_ns()
    proc.send_signal(signal.SIGINT)
    proc.communicate(timeout=30)
    marks["bench|SIGINT"] = (t_int - t0) * 1e-9
    marks["bench|exited"] = (time.time_ns() - t0) * 1e-9
    return {**read_trace(trace, t0), **marks}


def run_paper(trace: Path, env: dict[str, str], tree: Path) -> dict[str, float]:
    """``sitl paper --case step``: spawn -> exit."""
    with tempfile.TemporaryDirectory(prefix="bench-startup-") as out:
        t0 = time.time_ns()
        done = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "paper", "--case", "step", "--out", out],
                              cwd=tree, env=env, capture_output=True, text=True, check=False)
        t1 = time.time_ns()
        if done.returncode != 0:
            raise RuntimeError(f"sitl paper failed:\n{done.stderr}")
    return {**read_trace(trace, t0), "bench|exited": (t1 - t0) * 1e-9}


FIXTURE = """
import sys, tempfile, time
from pathlib import Path
from gcs_scripts.station.pytest_plugin import session_zygote, vehicle_stack

with session_zygote() as zygote:
    for _ in range(int(sys.argv[1])):
        with tempfile.TemporaryDirectory(prefix="bench-fixture-") as tmp:
            t0 = time.time_ns()
            with vehicle_stack(Path(tmp) / "sitl", {}, zygote):
                t1 = time.time_ns()
            t2 = time.time_ns()
        print(t0, t1, t2)
"""


def run_fixture(trace: Path, env: dict[str, str], tree: Path, repeat: int = 1) -> dict[str, float]:
    """The ``sitl_vehicle`` fixture's body (set-up to its yield, then tear-down) ``repeat`` times in a process that
    has imported what a test module would (the plugin, the client), with the session's ``sitl_zygote`` as pytest
    gives it: the first set-up (which starts the zygote) and the median of the later ones, each from its call."""
    done = subprocess.run([sys.executable, "-c", FIXTURE, str(repeat)], cwd=tree, env=env, capture_output=True,
                          text=True, check=False)
    if done.returncode != 0:
        raise RuntimeError(f"the fixture failed:\n{done.stderr}")
    rows = [[int(v) for v in line.split()] for line in done.stdout.split("\n") if line.strip()][-repeat:]
    (t0, t1, t2), later = rows[0], rows[1:]
    marks = {"bench|set-up done": (t1 - t0) * 1e-9, "bench|tear-down done": (t2 - t0) * 1e-9}
    if later:
        marks["bench|later set-up done"] = statistics.median((b - a) * 1e-9 for a, b, _ in later)
        marks["bench|later tear-down done"] = statistics.median((c - a) * 1e-9 for a, _, c in later)
    return {**read_trace(trace, t0), **marks}


CPU_PROBE = """
import os, sys, time
from sitl_common import startup

role = sys.argv[1]
marks = [("imports before the first mark", time.process_time())]


def mark(event):
    marks.append((event, time.process_time()))
    if event == role + ":ready":
        print(" ".join(f"{e.replace(' ', '_')}={t:.4f}" for e, t in marks), flush=True)
        os._exit(0)  # (no log: nothing to finish)


startup.mark = mark
sys.argv = [role, *sys.argv[2:]]
if role == "fc":
    from fc import app
else:
    from simlink import app
app.mark = mark
sys.exit(app.main(sys.argv[1:]))
"""
CPU_ARGS = {"sim": ["--bind", "127.0.0.1:0"],
            "fc": ["--sim", "127.0.0.1:9", "--gcs-bind", "127.0.0.1:0", "--api-bind", "127.0.0.1:0"]}


def run_cpu(role: str, env: dict[str, str], tree: Path) -> dict[str, float]:
    """One ``role`` (fc or sim) process to ready: {event: CPU seconds it had used at that mark}."""
    done = subprocess.run([sys.executable, "-c", CPU_PROBE, role, *CPU_ARGS[role]], cwd=tree, env=env,
                          capture_output=True, text=True, check=False, timeout=600)
    if done.returncode != 0:
        raise RuntimeError(f"{role} did not start:\n{done.stderr}")
    pairs = (item.split("=") for item in done.stdout.splitlines()[-1].split())
    return {event.replace("_", " "): float(t) for event, t in pairs}


def table(runs: list[dict[str, float]]) -> list[str]:
    """Per event (ordered by median time): median time since spawn, median step from the process's previous event
    (for its first, from the latest spawn before it: interpreter start and the imports before the first mark),
    and the median CPU time the process used in that step (for its first event: since it started; a forked
    process's counts from its fork), which the host's load hardly changes."""
    keys = {k for r in runs for k in r if not k.endswith(CPU)}
    med = {k: statistics.median([r[k] for r in runs if k in r]) for k in keys}
    order = sorted(keys, key=lambda k: med[k])
    rows = [f"  {'process':<8} {'event':<34} {'at (s)':>8} {'step (s)':>9} {'cpu (s)':>8}"]
    for k in order:
        proc, event = k.split("|", 1)
        steps, cpu_steps = [], []
        for r in runs:
            if k not in r:
                continue
            mine = [(v, kk) for kk, v in r.items() if not kk.endswith(CPU) and kk.split("|", 1)[0] == proc
                    and v < r[k]]
            if k + CPU in r:
                cpu_steps.append(r[k + CPU] - (r[max(mine)[1] + CPU] if mine else 0.0))
            before = [v for v, _ in mine]
            if not before:  # a process's first event: since its spawn (the launcher's or its parent's mark)
                spawn = SPAWNS.get(proc.rstrip("0123456789"), "")
                before = [v for kk, v in r.items() if spawn and kk.split("#")[0].endswith(spawn) and v <= r[k]]
            steps.append(r[k] - max(before) if before else r[k])
        step = statistics.median(steps)
        cpu = f"{statistics.median(cpu_steps):8.3f}" if cpu_steps else f"{'':8}"
        rows.append(f"  {proc:<8} {event:<34} {med[k]:8.3f} {step:9.3f} {cpu}")
    return rows


def importtime(module: str, env: dict[str, str], tree: Path) -> list[str]:
    """The ten largest imports (cumulative) of a fresh ``python -X importtime -c 'import MODULE'``."""
    done = subprocess.run([sys.executable, "-X", "importtime", "-c", f"import {module}"], cwd=tree, env=env,
                          capture_output=True, text=True, check=True)
    rows = []
    for line in done.stderr.splitlines()[1:]:
        parts = line.split("|")
        if len(parts) == 3 and len(parts[2]) - len(parts[2].lstrip()) <= 3:
            rows.append((int(parts[1]), parts[2].strip()))
    rows.sort(reverse=True)
    return [f"  {us / 1e6:6.3f} s  {name}" for us, name in rows[:10]]


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--runs", type=int, default=3)
    parser.add_argument("--only", choices=("up", "paper", "fixture", "cpu"), action="append")
    parser.add_argument("--importtime", action="store_true")
    parser.add_argument("--repeat", type=int, default=4,
                        help="fixture: set-ups and tear-downs per process (the first starts the zygote)")
    parser.add_argument("--tree", type=Path, default=ROOT,
                        help="run another checkout (e.g. a baseline's git archive), this environment's packages")
    args = parser.parse_args()
    print(subprocess.run(["uptime"], capture_output=True, text=True, check=False).stdout.strip())
    which = args.only or ["up", "paper", "fixture"]
    runners = {"up": run_up, "paper": run_paper,
               "fixture": lambda trace, env, tree: run_fixture(trace, env, tree, args.repeat)}
    headline = {"up": "bench|fc answers (first datagram)", "paper": "bench|exited", "fixture": "bench|tear-down done"}
    summary = []
    for name in [w for w in which if w != "cpu"]:
        runs = []
        for _ in range(args.runs):
            with tempfile.TemporaryDirectory(prefix="bench-trace-") as tmp:
                trace = Path(tmp) / "trace.txt"
                env = {**os.environ, "SITL_STARTUP_TRACE": str(trace), "PYTHONUNBUFFERED": "1",
                       "PYTHONPATH": str(args.tree.resolve())}
                runs.append(runners[name](trace, env, args.tree.resolve()))
        print(f"\n{name}: median of {len(runs)} runs")
        print("\n".join(table(runs)))
        keys = [headline[name]] + (["bench|later tear-down done"] if name == "fixture" and args.repeat > 1 else [])
        for key in keys:
            values = [r[key] for r in runs]
            label = name + (" (later set-ups)" if "later" in key else "")
            summary.append(f"{label}: {statistics.median(values):.2f} s median "
                           f"({', '.join(f'{v:.2f}' for v in values)})")
    if "cpu" in which:
        env = {**os.environ, "PYTHONPATH": str(args.tree.resolve())}
        for role in ("sim", "fc"):
            runs = [run_cpu(role, env, args.tree.resolve()) for _ in range(args.runs)]
            med = {k: statistics.median(r[k] for r in runs) for k in runs[0]}
            print(f"\n{role}: CPU time used (s) at each start mark, median of {len(runs)} runs")
            previous = 0.0
            for event, t in sorted(med.items(), key=lambda kv: kv[1]):
                print(f"  {event:<34} {t:8.3f} {t - previous:9.3f}")
                previous = t
            ready = [r[f"{role}:ready"] for r in runs]
            summary.append(f"{role} CPU to ready: {statistics.median(ready):.3f} s median "
                           f"({', '.join(f'{v:.3f}' for v in ready)})")
    if args.importtime:
        env = {**os.environ, "PYTHONPATH": str(args.tree.resolve())}
        for module in ("gcs_scripts.cli", "fc.app", "simlink.app", "gcs_scripts.station.client",
                       "sitl_common.logwriter"):
            print(f"\nimport {module}:")
            print("\n".join(importtime(module, env, args.tree.resolve())))
    print("\n" + "\n".join(summary))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
