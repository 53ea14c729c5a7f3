"""System calls per exchange of simlink and fc during one bench_stack.py flight, by process and by call.

    python bench/syscalls_stack.py [--case helix] [--duration 30] [--strace]

Flies bench_stack.py's flight (``bench_stack.fly_once``: the same stack, CPU placement, logs and GCS script) with
the current directory's ``bench/bench_stack.py``, so the same script measures any tree that has one (run it from
the tree, with that tree first on PYTHONPATH). Over the armed flight (bench_stack's two CPU snapshots mark it):

- ``perf stat`` of the kernel's syscall tracepoints attached to each of simlink and fc (every system call, and the
  ones a lockstep loop makes by name), which slows the processes little, so the flight runs near its pace;
- with ``--strace``, a second flight with ``strace -c -f -p PID`` attached to each (every call by name; the
  tracing slows both processes several times, which changes how often a read finds its datagram already
  queued, so the mix is the traced flight's).

Each count is divided by the flight's exchanges (500 per simulated second). Not its log writers' calls (they are
other processes), nor the GCS's.
"""

from __future__ import annotations

import argparse
import os
import re
import signal
import subprocess
import sys
import tempfile
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path.cwd() / "bench"))
import bench_stack  # the current tree's bench, by the path above

PAIR = ("simlink", "fc")


#: The calls counted by name (perf's syscalls:sys_enter_* tracepoints); raw_syscalls:sys_enter counts them all.
CALLS = ("recvfrom", "recvmsg", "sendto", "sendmsg", "poll", "ppoll", "pselect6", "select", "epoll_wait",
         "sched_yield", "write", "read")


def perf_command(pid: int, out: str) -> list[str]:
    events = ",".join(["raw_syscalls:sys_enter", *(f"syscalls:sys_enter_{c}" for c in CALLS)])
    return ["perf", "stat", "-x", ",", "-o", out, "-e", events, "-p", str(pid)]


def parse_perf(text: str) -> dict[str, int]:
    """``perf stat -x ,``'s lines -> calls by name (``all``: every system call)."""
    calls = {}
    for line in text.splitlines():
        parts = line.split(",")
        if len(parts) > 2 and parts[0].isdigit():
            event = parts[2]
            calls["all" if event == "raw_syscalls:sys_enter" else event.rsplit("sys_enter_", 1)[-1]] = int(parts[0])
    return calls


def parse_strace(text: str) -> dict[str, int]:
    """``strace -c``'s summary -> calls by name."""
    calls = {}
    for line in text.splitlines():
        m = re.match(r"^\s*[\d.]+\s+[\d.]+\s+\d+\s+(\d+)\s+(?:\d+\s+)?(\w+)\s*$", line)
        if m and m.group(2) != "total":
            calls[m.group(2)] = int(m.group(1))
    return calls


class Watch:
    """Wraps bench_stack.processes (perf attached to the pair, its counting off) and bench_stack.snapshot: its
    first call (armed) starts the counts, its second (the flight's end) ends them."""

    def __init__(self, strace: bool, tmp: str) -> None:
        self.strace = strace
        self.tmp = tmp
        self.calls = 0
        self.tracers: dict[str, tuple[subprocess.Popen[bytes], str]] = {}
        self.control: dict[str, tuple[Any, Any]] = {}
        self.traced: dict[str, dict[str, int]] = {}
        self.original = bench_stack.snapshot
        self.original_processes = bench_stack.processes

    def processes(self, stack: Any) -> dict[str, int]:
        pids = self.original_processes(stack)
        if not self.strace:
            for name in PAIR:
                out, ctl, ack = (os.path.join(self.tmp, f"{name}.{k}") for k in ("count", "ctl", "ack"))
                os.mkfifo(ctl)
                os.mkfifo(ack)
                cmd = [*perf_command(pids[name], out), "-D", "-1", "--control", f"fifo:{ctl},{ack}"]
                self.tracers[name] = (subprocess.Popen(cmd, stderr=subprocess.DEVNULL), out)
                self.control[name] = (open(ctl, "w"), open(ack))  # noqa: SIM115 - closed after the flight
        return pids

    def _command(self, word: str) -> None:
        for ctl, _ in self.control.values():
            ctl.write(word + "\n")
            ctl.flush()
        for _, ack in self.control.values():
            ack.readline()

    def __call__(self, pids: dict[str, int]) -> Any:
        self.calls += 1
        if self.calls == 1:
            if self.strace:
                for name in PAIR:
                    out = os.path.join(self.tmp, f"{name}.count")
                    cmd = ["strace", "-c", "-f", "-o", out, "-p", str(pids[name])]
                    self.tracers[name] = (subprocess.Popen(cmd, stderr=subprocess.DEVNULL), out)
            else:
                self._command("enable")
            return self.original(pids)
        result = self.original(pids)
        if not self.strace:
            self._command("disable")
        for name, (proc, out) in self.tracers.items():
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=30)
            text = Path(out).read_text()
            self.traced[name] = parse_strace(text) if self.strace else parse_perf(text)
        for ctl, ack in self.control.values():
            ctl.close()
            ack.close()
        return result


def flight(args: argparse.Namespace, cpu: int | None, strace: bool) -> Watch:
    with tempfile.TemporaryDirectory() as tmp:
        watch = Watch(strace, tmp)
        bench_stack.snapshot, bench_stack.processes = watch, watch.processes
        try:
            bench_stack.fly_once(args, cpu)
        finally:
            bench_stack.snapshot, bench_stack.processes = watch.original, watch.original_processes
    return watch


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--case", default="helix")
    parser.add_argument("--duration", type=float, default=30.0, help="simulated seconds per flight")
    parser.add_argument("--strace", action="store_true", help="also a flight under strace -c (slow)")
    ns = parser.parse_args()
    args = argparse.Namespace(case=ns.case, duration=ns.duration, runs=1, speed="max", no_logs=False,
                              sim_config=None, lossy=False, no_pin=False, foxglove="logs")
    cpu = bench_stack.plan_cpus(1)[0]
    exchanges = ns.duration * 500
    watch = flight(args, cpu, strace=False)
    print(f"load average {' '.join(f'{x:.2f}' for x in os.getloadavg())}")
    report(watch, exchanges, "perf stat")
    if ns.strace:
        report(flight(args, cpu, strace=True), exchanges, "strace -c")


def report(watch: Watch, exchanges: float, how: str) -> None:
    for name in PAIR:
        calls = dict(watch.traced[name])
        total = calls.pop("all", None)
        total = sum(calls.values()) if total is None else total
        each = ", ".join(f"{k} {v / exchanges:.2f}" for k, v in sorted(calls.items(), key=lambda kv: -kv[1])
                         if v / exchanges >= 0.005)
        print(f"{name}: {how}, {total / exchanges:.2f} system calls per exchange: {each}")


if __name__ == "__main__":
    main()
