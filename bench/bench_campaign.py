"""Vehicle-seconds of flight per wall second: the closed loop a chunk of runs per call against one run per call.

    python bench/bench_campaign.py [--runs N] [--rounds R] [--workers W] [--world NAME]

The runs: the five paper cases with PD and PD+ESO in turn, each with its own true mass and yaw inertia (sim
overrides drawn from a seeded generator: a plant the controller does not know), default rates (physics 1 kHz
RK4, attitude/ESO 500 Hz, position 100 Hz), in the ideal world or ``--world NAME`` (``realistic``: noise,
delays, motor lag, turbulence). Measured, in this order:

- ``run_case(record=False)`` one flight after another (the closed loop with one run per call: each call pays
  its own preparation and kernel entry), on one core and over a pool of W processes (all cores);
- ``fly_batch(record=False)``: one process one thread; one process with numba threads (prange); W processes
  each flying its share with one thread (what a campaign's process pool does);
- ``fly_batch(record=True)`` (traces built) and with each case's metrics computed, in W processes;
- ``fly_batch(record=False)`` of the runs as hovers (``rotor_loe``, no fault) on the virtual inputs and on the
  rotor-level vehicle (``world.rotors``, fc allocating), one process and W processes: the rotors' cost (the
  hover rate of vehicle-seconds is not comparable with the paper cases' above).

Each figure is the median of R rounds, each round timing every path once in turn (the one-process per-flight
runner: one pass, for reference). The ratio is against ``run_case`` over the same pool of W processes.
Numbers on a shared machine move with the neighbours' load: read the ratio, and repeat.
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import statistics
import time
from collections.abc import Callable
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from gcs_scripts.experiments.campaign.batch import BatchRun, final_states, fly_batch
from gcs_scripts.experiments.cases import PAPER_CASES, PAPER_CONTROLLERS, load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from simlink.world.config import world_names

_BOOK = None


def _book():  # one case book per process
    global _BOOK
    if _BOOK is None:
        _BOOK = load_cases()
    return _BOOK


def make_runs(n: int, rng: np.random.Generator, world: str = "ideal") -> list[BatchRun]:
    combos = [(c, k) for c in PAPER_CASES for k in PAPER_CONTROLLERS]
    runs = []
    for i in range(n):
        case, controller = combos[i % len(combos)]
        vehicle = {"mass_kg": float(rng.normal(1.06, 0.05)), "inertia_z_kgm2": float(rng.uniform(0.045, 0.055))}
        sim = {"vehicle": vehicle}
        runs.append(BatchRun(case, controller, sim_overrides=sim, world=world))
    return runs


def hovers(runs: list[BatchRun], *, rotors: bool) -> list[BatchRun]:
    """The runs as hovers at 10 m (``rotor_loe`` without a fault: the same flight with either vehicle model, so
    the difference is the model's cost; the paper's helix is beyond the rotors' authority and flies another
    flight there), on the rotor-level vehicle (``world.rotors``, fc allocating) or on the virtual inputs."""
    return [dataclasses.replace(r, name="rotor_loe", fc_overrides={"allocation": {"rotor_count": 4 if rotors else 0}},
                                scenario_overrides={"world": {"rotors": {"enabled": rotors}}}) for r in runs]


def per_flight(runs: list[BatchRun]) -> int:
    book = _book()
    for r in runs:
        run_case(book, **r.kwargs(), record=False)
    return len(runs)


def batch(runs: list[BatchRun], parallel: bool = False) -> int:
    final_states(_book(), runs, parallel=parallel)
    return len(runs)


def batch_traces(runs: list[BatchRun]) -> int:
    fly_batch(_book(), runs, record=True)
    return len(runs)


def batch_metrics(runs: list[BatchRun]) -> int:
    book = _book()
    for r, trace in zip(runs, fly_batch(book, runs, record=True)):
        METRICS[r.name](trace)
    return len(runs)


def _pooled(pool: ProcessPoolExecutor, fn: Callable[[list[BatchRun]], int], runs: list[BatchRun], w: int) -> None:
    shares = [runs[i::w] for i in range(w)]
    for f in [pool.submit(fn, s) for s in shares]:
        f.result()


def _once(fn: Callable[[], None]) -> float:
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--runs", type=int, default=60)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--workers", type=int, default=len(os.sched_getaffinity(0)))
    parser.add_argument("--world", default="ideal", choices=world_names())
    args = parser.parse_args()
    runs = make_runs(args.runs, np.random.default_rng(1), args.world)
    hover_runs, rotor_runs = hovers(runs, rotors=False), hovers(runs, rotors=True)
    book = _book()
    vehicle_s = sum(book.cases[r.name].duration_s for r in runs)
    w = args.workers
    batch(runs[:2])  # compile or load the numba caches here and in the workers before any timing
    batch(runs[:2], parallel=True)
    batch(rotor_runs[:2])
    batch(hover_runs[:2])
    per_flight(runs[:1])
    with ProcessPoolExecutor(w) as pool:
        _pooled(pool, batch, runs[: 2 * w], w)
        _pooled(pool, batch, rotor_runs[: 2 * w], w)
        _pooled(pool, batch, hover_runs[: 2 * w], w)
        _pooled(pool, per_flight, runs[:w], w)
        paths: list[tuple[str, Callable[[], None]]] = [
            (f"run_case(record=False), {w} processes", lambda: _pooled(pool, per_flight, runs, w)),
            ("fly_batch(record=False), 1 process", lambda: batch(runs)),
            (f"fly_batch(record=False), prange on {numba_threads()} threads", lambda: batch(runs, parallel=True)),
            (f"fly_batch(record=False), {w} processes", lambda: _pooled(pool, batch, runs, w)),
            (f"fly_batch(record=True), {w} processes", lambda: _pooled(pool, batch_traces, runs, w)),
            (f"fly_batch + metrics, {w} processes", lambda: _pooled(pool, batch_metrics, runs, w)),
            ("fly_batch(record=False), 1 process, hover", lambda: batch(hover_runs)),
            ("fly_batch(record=False), 1 process, hover, rotors", lambda: batch(rotor_runs)),
            (f"fly_batch(record=False), {w} processes, hover", lambda: _pooled(pool, batch, hover_runs, w)),
            (f"fly_batch(record=False), {w} processes, hover, rotors", lambda: _pooled(pool, batch, rotor_runs, w)),
        ]
        walls: dict[str, list[float]] = {name: [] for name, _ in paths}
        single = _once(lambda: per_flight(runs))
        for _ in range(args.rounds):  # interleaved, so a neighbour's burst of load hits every path alike
            for name, fn in paths:
                walls[name].append(_once(fn))
    rows = [("run_case(record=False), 1 process", single)] + [(n, statistics.median(v)) for n, v in walls.items()]
    baseline = vehicle_s / rows[1][1]
    print(f"{len(runs)} runs, {vehicle_s:.0f} vehicle-seconds, world {args.world}, default rates, median of "
          f"{args.rounds} interleaved rounds; load average {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs "
          "(shared machine: numbers move with the neighbours' load)")
    print(f"{'path':<53} {'wall s':>8} {'vehicle-s / wall s':>19} {'x per-flight':>13}")
    for name, wall in rows:
        rate = vehicle_s / wall
        print(f"{name:<53} {wall:>8.3f} {rate:>19.0f} {rate / baseline:>12.1f}x")
    wall = dict(rows)
    for procs in ("1 process", f"{w} processes"):
        one = wall[f"fly_batch(record=False), {procs}, hover"]
        rot = wall[f"fly_batch(record=False), {procs}, hover, rotors"]
        print(f"rotor-level vehicle vs virtual inputs, hover, {procs}: throughput x{one / rot:.3f} "
              f"(cost {100.0 * (rot / one - 1.0):+.1f} %)")


def numba_threads() -> int:
    import numba

    return numba.get_num_threads()


if __name__ == "__main__":
    main()
