"""CPU placement of the lockstep pair (simlink + fc) and of everything else (log writers, ground station).

The lockstep link is strictly alternating: simlink integrates while fc waits, then fc computes while simlink
waits. Nothing is lost by running the two on one CPU, and a lot is gained where waking a process on another
CPU is slow: on the 2-vCPU VM this was built on, a blocking UDP round trip between two Python processes costs
~7 us on one CPU and ~80 us across two (bench/bench_stack.py prints both). The log writers and the GCS then
have the other CPUs to themselves.

``plan_cpus(n)`` picks one CPU per instance (``None`` everywhere on a one-CPU machine); ``pin(cpu)`` confines
the calling process to it; ``others(cpu)`` is where its helpers go, ``move(cpus)`` puts a process there.
Linux only (``os.sched_setaffinity``); elsewhere pinning is unavailable and ``plan_cpus`` returns ``None``.
"""

from __future__ import annotations

import os

__all__ = ["allowed", "available", "move", "others", "pin", "plan_cpus"]


def available() -> bool:
    """True where this OS lets a process choose its CPUs."""
    return hasattr(os, "sched_setaffinity") and hasattr(os, "sched_getaffinity")


def allowed(pid: int = 0) -> set[int]:
    """The CPUs ``pid`` (0 = this process) may run on."""
    if not available():
        return set(range(os.cpu_count() or 1))
    return set(os.sched_getaffinity(pid))


def pin(cpu: int, pid: int = 0) -> None:
    """Confine ``pid`` (0 = this process) to ``cpu``; ``ValueError`` naming the allowed CPUs if it is not one."""
    if not available():
        raise ValueError("CPU pinning is not available on this OS")
    cpus = allowed(pid)
    if cpu not in cpus:
        raise ValueError(f"CPU {cpu} is not one this process may use (allowed: {sorted(cpus)})")
    os.sched_setaffinity(pid, {cpu})


def move(cpus: set[int], pid: int = 0) -> None:
    """Let ``pid`` (0 = this process) run on ``cpus`` (a no-op where pinning is unavailable)."""
    if available():
        os.sched_setaffinity(pid, cpus)


def others(cpu: int, pid: int = 0) -> set[int]:
    """The CPUs of ``pid`` except ``cpu``; all of them if that would leave none."""
    cpus = allowed(pid)
    rest = cpus - {cpu}
    return rest or cpus


def plan_cpus(instances: int, cpus: set[int] | None = None) -> list[int | None]:
    """One CPU per instance for its lockstep pair: the highest CPUs first (CPU 0 takes most interrupts), so a
    single vehicle leaves the lowest CPU to its log writers and the GCS, and more vehicles spread over all CPUs
    (cycling when they outnumber them). ``None`` for every instance with fewer than two CPUs or no pinning on
    this OS."""
    if instances < 1:
        raise ValueError("instances must be >= 1")
    pool = sorted(allowed() if cpus is None else cpus)
    if len(pool) < 2 or (cpus is None and not available()):
        return [None] * instances
    order = pool[::-1]
    return [order[i % len(order)] for i in range(instances)]
