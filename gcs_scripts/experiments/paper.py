"""``sitl paper``: fly the paper's five cases with PD alone and PD+ESO; write metrics, report and figures."""

from __future__ import annotations

import json
import math
import multiprocessing
import os
import select
import signal
import sys
import threading
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass, replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from gcs_scripts.experiments.cases import PAPER_CASES, load_cases, paper_controllers, with_controllers
from gcs_scripts.experiments.flown import flown_config, write_config
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.report import controllers_of, load_figures, markdown, write_figures, write_figures_split
from gcs_scripts.experiments.trace import Trace
from simlink.world.config import DEFAULT_WORLD, load_world, world_params
from sitl_common import cpus
from sitl_common.cpus import plan_cpus
from sitl_common.startup import mark

if TYPE_CHECKING:
    from gcs_scripts.station.zygote import Zygote

NOTES = [
    "Notes on reading these numbers:",
    "- The flight controller clips each command to +-u_M (Eq. 2) and the plant applies u_M tanh(u/u_M) "
    "(Eq. 3), so at hover the plant delivers about 0.2 m/s^2 less than commanded and, at the clip, 24 % less. "
    "PD alone carries this shortfall as a steady error (about 4 cm in z at the Case I gains); the ESO "
    "estimates it as part of the lumped disturbance, which is why `d_true` in the ESO figures is the injected "
    "disturbance plus the shortfall mapped into each channel.",
    "- Step, PD alone, `path_deviation_m`: during the first 0.26 s the thrust command sits at the clip; the "
    "clip shortens the thrust vector but not gravity, and tanh shortens it by another 24 %, so the net "
    "acceleration tilts toward the horizontal and z lags x and y. PD alone has nothing to recover that lag "
    "with, so the path bows away from the straight line by about 11 cm, just over the 10 cm target. The "
    "plant and the documented defaults are left as they are; PD+ESO, which estimates the shortfall, stays "
    "within the target.",
]


@dataclass(frozen=True)
class Flight:
    """One (case, controller) of ``sitl paper``, and what it is flown with."""

    case: str
    controller: str
    out_dir: Path
    mode: str
    world: str
    fc_config: str | None
    sim_config: str | None
    cases_file: str | None
    book_overrides: dict[str, Any] | None  # the controller files flown, as case-book layers
    speed: str
    pin: bool


@dataclass(frozen=True)
class Flown:
    """A flight's trace, metrics (and for SITL, its in-process reference's) and wall time."""

    flight: Flight
    trace: Trace
    metrics: dict[str, float]
    reference: dict[str, float] | None
    wall_s: float


#: How long a worker whose run's process died may take to stop its stack before it is ended outright.
ORPHAN_GRACE_S = 15.0
_worker_cpu: list[int | None] = [None]  # a pool worker's CPU for its flights' lockstep pairs (set at its start)
_orphaned = [False]  # a pool worker's run's process has died (_end_with)
_worker_zygote: list[Any] = [None]  # the run's zygote (gcs_scripts.station.zygote), if any, for its SITL flights


def _pin_worker(cpus: Any, zygote: tuple[str, dict[str, str]] | None, lifeline_fd: int | None) -> None:
    """A forked pool worker's start: its CPU, the run's zygote, and its end when the run's process ends (a fork
    holds the pool's pipes too, so it would not see them close)."""
    mark("worker:start")
    _worker_cpu[0] = cpus.get()
    if lifeline_fd is not None:  # the zygote's lifeline (its stdin) stays the run's alone
        os.close(lifeline_fd)
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_end_with, args=(parent.sentinel,), daemon=True).start()
    if zygote is not None:
        from gcs_scripts.station.zygote import Zygote

        _worker_zygote[0] = Zygote.attach(*zygote)


def _end_with(sentinel: int) -> None:
    """Wait for the run's process to end (its sentinel readable), then interrupt this worker's main thread as
    Ctrl-C would (a flight in progress stops its stack on the way out, :func:`_fly_in_worker`); end it outright
    if that has not ended it in time."""
    select.select([sentinel], [], [])
    _orphaned[0] = True
    signal.pthread_kill(threading.main_thread().ident, signal.SIGINT)  # (to that thread: its wait returns at once)
    time.sleep(ORPHAN_GRACE_S)  # (a deadline, not a wait for logic: the interrupt ends the process before it)
    os._exit(1)


def _fly_in_worker(flight: Flight) -> Flown:
    """:func:`fly` in a pool worker (the run flies the reference), which ends once its flight has stopped when the
    run's process has died."""
    try:
        return fly(flight, with_reference=False)
    except KeyboardInterrupt:
        if _orphaned[0]:
            os._exit(1)  # the flight's stack stopped on the way here; nobody is left to answer
        raise


def warm_up_sitl() -> None:
    """Import what a SITL flight runs on the ground-station side and load the in-process reference's
    compiled batch kernel: done once in the run's process, whose forked pool workers inherit it."""
    from gcs_scripts.experiments import sitl_flight  # noqa: F401 (the client, the launcher, the log reader)
    from gcs_scripts.experiments.campaign import batch
    from gcs_scripts.station import client

    client.warm_up()
    batch.warm_up()


def _in_process(flight: Flight) -> Trace:
    """The flight's case and controller in-process (the batch engine: imported only in a process that flies)."""
    from gcs_scripts.experiments.inprocess import run_case

    book = load_cases(flight.cases_file, overrides=flight.book_overrides)
    trace = run_case(book, flight.case, controller=flight.controller, fc_config=flight.fc_config,
                     sim_config=flight.sim_config, world=load_world(flight.world))
    assert trace is not None
    return trace


def reference_of(flight: Flight) -> dict[str, float]:
    """A SITL flight's in-process reference: its metrics."""
    ref = _in_process(flight)
    mark("paper:reference-flown")
    return {**METRICS[flight.case](ref), **bounded(ref)}


def fly(flight: Flight, *, with_reference: bool = True) -> Flown:
    """Fly one case with one controller (in-process, or through the SITL stack after its in-process reference
    unless not ``with_reference``); save its trace."""
    t0 = time.perf_counter()
    name, ctrl = flight.case, flight.controller
    reference: dict[str, float] | None = None
    if flight.mode == "sitl":
        from gcs_scripts.experiments.sitl_flight import fly_case_sitl

        # The reference first: flown while the stack starts, it would take CPU from the pair's start, whose
        # simulated time runs until the script arms (every second of it telemetry to read and log to write).
        if with_reference:
            reference = reference_of(flight)
        trace = fly_case_sitl(load_cases(flight.cases_file, overrides=flight.book_overrides), name,
                              controller=ctrl, flight_dir=flight.out_dir / "logs" / f"{name}_{ctrl}",
                              speed=flight.speed, fc_config=flight.fc_config, sim_config=flight.sim_config,
                              pin=flight.pin, cpu=_worker_cpu[0], world=load_world(flight.world),
                              zygote=_worker_zygote[0])
    else:
        trace = _in_process(flight)
    trace.save(str(flight.out_dir / "traces" / f"{name}_{ctrl}.npz"))
    return Flown(flight, trace, {**METRICS[name](trace), **bounded(trace)}, reference, time.perf_counter() - t0)


def default_jobs(mode: str) -> int:
    """SITL flights at once: one per CPU a lockstep pair can be pinned on (1 where there is no pinning)."""
    if mode != "sitl":
        return 1
    return len({c for c in plan_cpus(len(cpus.allowed())) if c is not None}) or 1


def run_paper(
    out_dir: Path,
    *,
    mode: str = "in-process",
    cases: tuple[str, ...] = PAPER_CASES,
    fc_config: str | None = None,
    sim_config: str | None = None,
    cases_file: str | None = None,
    speed: str = "max",
    pin: bool = True,
    progress: bool = True,
    world: str = DEFAULT_WORLD,
    controllers: tuple[str, ...] | None = None,
    jobs: int | None = None,
    zygote: Zygote | None = None,
) -> dict[str, Any]:
    """Fly every case in ``world`` (a named world or a world YAML) with the world's controllers
    (``paper_controllers(world)``: PD and PD+ESO in the ideal world; PD tuned for lag and delay, PD+ESO and
    PD+ESO robust in any other; or ``controllers``: names of the case book or controller files), in-process or
    through the SITL stack with the in-process reference beside it; write metrics.json (with each flight's fc
    configuration as flown: its digest and its file under ``controllers/``), report.md, figures and traces
    (and, for SITL, the logs). A controller flies the same configuration in every world.

    ``jobs``: SITL flights at once (default :func:`default_jobs`), each in a worker process whose flights'
    lockstep pairs share one CPU; every flight is the same at any ``jobs`` (lockstep: simulated time only).
    SITL flights fork their processes from one zygote of the run (``gcs_scripts.station.zygote``; ``SITL_ZYGOTE=0``:
    exec'd), started first, so that it warms up while the run prepares: ``zygote``, one the caller started (and
    closes; ``sitl paper`` starts it before it imports this module), else one started here."""
    mark("paper:start")
    own = None
    if mode == "sitl" and zygote is None:
        from gcs_scripts.station.zygote import Zygote, enabled

        own = zygote = Zygote().start() if enabled() else None
    try:
        return _run(out_dir, mode=mode, cases=cases, fc_config=fc_config, sim_config=sim_config,
                    cases_file=cases_file, speed=speed, pin=pin, progress=progress, world=world,
                    controllers=controllers, jobs=jobs, zygote=zygote if mode == "sitl" else None)
    finally:
        if own is not None:
            own.close()
        _worker_zygote[0] = None


def _run(out_dir: Path, *, mode: str, cases: tuple[str, ...], fc_config: str | None, sim_config: str | None,
         cases_file: str | None, speed: str, pin: bool, progress: bool, world: str,
         controllers: tuple[str, ...] | None, jobs: int | None, zygote: Any) -> dict[str, Any]:
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "traces").mkdir(exist_ok=True)
    layer, flown = with_controllers(None, controllers or paper_controllers(world))
    book = load_cases(cases_file, overrides=layer)
    if progress:
        print(f"sitl paper: world {world}: flying " + ", ".join(f"{c} ({book.label(c)})" for c in flown),
              file=sys.stderr, flush=True)
    for ctrl in flown:
        if ctrl not in book.controllers:
            raise KeyError(f"controller {ctrl!r}: not one of {sorted(book.controllers)}")
    jobs = default_jobs(mode) if jobs is None else jobs
    if jobs < 1:
        raise ValueError(f"jobs = {jobs}: must be >= 1")
    labels = {c: book.label(c) for c in flown}
    metrics: dict[str, Any] = {"mode": mode, "world": str(world), "world_params": world_params(load_world(world)),
                               "controllers": list(flown), "labels": labels,
                               "cases": {}, "fc_configs": {}}
    flights = [Flight(name, ctrl, out_dir, mode, str(world), fc_config, sim_config, cases_file, layer, speed, pin)
               for name in cases for ctrl in flown]
    for f in flights:  # each flight's fc configuration as flown: its digest and its file
        metrics["fc_configs"].setdefault(f.case, {})[f.controller] = write_config(
            flown_config(book, f.case, controller=f.controller, fc_config=fc_config), out_dir / "controllers")
    results: dict[tuple[str, str], Flown] = {}

    def done(result: Flown) -> None:
        f = result.flight
        results[(f.case, f.controller)] = result
        if progress:
            print(f"[{len(results)}/{len(flights)}] {f.case:<13} {labels[f.controller]:<13} "
                  f"{float(result.trace.t_s[-1]):5.1f} s simulated in {result.wall_s:5.2f} s wall ({mode})",
                  file=sys.stderr, flush=True)

    if mode == "sitl" and jobs > 1:
        # Workers forked from this process once it has imported and loaded what a flight runs (the batch kernel
        # never starts numba's threads here: a fork is safe), while the zygote warms up: no interpreter, imports
        # or kernel load per worker, and each ends with os._exit (multiprocessing's fork), not finalization.
        warm_up_sitl()
        mark("paper:warm")
        context = multiprocessing.get_context("fork")
        pool_cpus = context.SimpleQueue()  # (no feeder thread: nothing but this thread runs at the fork)
        planned = plan_cpus(jobs) if pin else [None] * jobs
        for cpu in planned:
            pool_cpus.put(cpu)
        shared = None if zygote is None else zygote.shared()
        lifeline = None if zygote is None or zygote.proc is None or zygote.proc.stdin is None \
            else zygote.proc.stdin.fileno()
        with ProcessPoolExecutor(jobs, mp_context=context, initializer=_pin_worker,
                                 initargs=(pool_cpus, shared, lifeline)) as pool:
            futures = [pool.submit(_fly_in_worker, f) for f in flights]
            # Every reference here, while the workers start their stacks (measured: ~15 ms of CPU each in this
            # warm process, ~0.1 s each in a freshly forked worker), then matplotlib.
            references = {(f.case, f.controller): reference_of(f) for f in flights}
            load_figures()
            for future in as_completed(futures):
                done(future.result())
        for key, reference in references.items():
            results[key] = replace(results[key], reference=reference)
    else:
        _worker_zygote[0] = zygote
        for f in flights:
            done(fly(f))
    for f in flights:  # in the case book's order, whatever order the flights finished in
        metrics["cases"].setdefault(f.case, {})[f.controller] = results[(f.case, f.controller)].metrics
    if mode == "sitl":
        reference = {}
        for f in flights:
            reference.setdefault(f.case, {})[f.controller] = results[(f.case, f.controller)].reference
        metrics["in_process_reference"] = reference
    traces = {key: r.trace for key, r in results.items()}
    notes = NOTES if str(world) == DEFAULT_WORLD else world_notes(metrics, book=book, world=str(world),
                                                             fc_config=fc_config)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (out_dir / "report.md").write_text(markdown(metrics, notes=notes), encoding="utf-8")
    mark("paper:report")
    figures = write_figures_split(out_dir, traces, labels=labels)
    mark("paper:figures")
    if progress:
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'report.md'} and {len(figures)} figures",
              file=sys.stderr)
    return metrics


def bounded(trace: Trace) -> dict[str, float]:
    """``late_error_max_m``: the largest 3-D tracking error over the flight's second half (inf if the state is not
    finite): the divergence check of the realistic-world targets (a diverged flight's metrics can be finite)."""
    half = trace.t_s >= 0.5 * float(trace.t_s[-1])
    err = np.linalg.norm(trace.pos[half] - trace.ref_pos[half], axis=1)
    return {"late_error_max_m": float(err.max()) if np.all(np.isfinite(err)) else math.inf}


def world_notes(metrics: dict[str, Any], *, book: Any, world: str, fc_config: str | None = None) -> list[str]:
    """The report's notes for a world other than the ideal one: per controller, what ``sitl analyze`` finds of
    its loops in this world (the case book's configuration as flown), so the report says why a controller fails
    there. Derived from the analysis, not written by hand."""
    from fc.config import load_config
    from gcs_scripts.experiments.analyze import CHANNELS, analyze_channel, load_world

    try:
        loop_world = load_world(world)
    except ValueError:
        return [f"No loop model of world {world!r} for `sitl analyze`: no loop notes."]
    flown = [c for c in metrics["cases"] if c in book.cases]
    # one case per gain set flown (Table 2's rows, or the world's or the controller's replacements of them)
    by_set: dict[str, str] = {}
    for name in flown:
        by_set.setdefault(book.cases[name].gains, name)
    cases = list(by_set.values()) or ["step"]
    lines = [f"Why a controller holds or fails in this world: `sitl analyze --world {world} "
             + " ".join(f"--case {c}" for c in cases) + "` (each channel's loop linearised at hover with the world's "
             "actuator lag and delays; phase margin and gain margin, and the RMS command noise that the world's "
             "measurement noise causes):", ""]
    for ctrl in metrics["controllers"]:
        for case in cases:
            gains = book.gains_for(case, controller=ctrl)
            config = load_config(fc_config, overrides=book.controller_overrides(case, controller=ctrl))
            results = [analyze_channel(config, loop_world, c, circle=False) for c in range(6)]
            cells = []
            for c, r in enumerate(results):
                noise = "inf" if not math.isfinite(r.noise_to_command_rms) else f"{r.noise_to_command_rms:.3g}"
                cells.append(f"{CHANNELS[c]} PM {r.phase_margin_deg:.0f} deg / GM {r.gain_margin_db:.1f} dB, noise "
                             f"{noise}" + ("" if r.stable else " **unstable**"))
            unstable = [CHANNELS[c] for c, r in enumerate(results) if not r.stable]
            if unstable:
                verdict = (f"the loops of {', '.join(unstable)} are unstable here: the flight diverges (see the "
                           "metrics above)")
            else:
                worst = min(results, key=lambda r: r.phase_margin_deg)
                verdict = (f"every loop stable (smallest phase margin {worst.phase_margin_deg:.0f} deg, "
                           f"{worst.channel})")
            row = f"position kp {_triple(gains.kp)}, kd {_triple(gains.kd)}"
            lines.append(f"- **{book.label(ctrl)}**, {case} ({row}): {verdict}. " + "; ".join(cells) + ".")
    lines += ["", "`noise` is the command's RMS (m/s^2, rad/s^2) from the world's white measurement noise. "
              "The paper's PD+ESO runs a 100 rad/s attitude loop (kp = 1e4, kd = 140), which keeps no phase margin "
              "behind the motors' lag and the delays, and its observers are, inside fal's zone, linear ESOs with "
              "gains beta_i delta^(alpha_i - 1) = 100, 9500, 2.1e5: metres per second squared of command noise "
              "from millimetres of position noise. docs/observer.md shows how PD+ESO robust was derived."]
    return ["\n".join(lines)]


def _triple(values: tuple[float, ...]) -> str:
    return "/".join(f"{v:g}" for v in values)


def report_from_logs(flight_dirs: list[Path], out_dir: Path, *, cases_file: str | None = None,
                     sim_config: str | None = None) -> dict[str, Any]:
    """``sitl report``: flight log directories (sim.mcap, fc.mcap, run.json) -> metrics.json, report.md,
    figures; the same metrics and report as a ``sitl paper`` run."""
    from gcs_scripts.experiments.logs import trace_from_logs
    from simlink.config import load_config as load_sim_config

    book = load_cases(cases_file)
    bounds = load_sim_config(sim_config).vehicle.input_bounds
    metrics: dict[str, Any] = {"mode": "sitl", "cases": {}}
    traces: dict[tuple[str, str], Trace] = {}
    for flight in flight_dirs:
        run_file = flight / "run.json"
        if not run_file.exists():
            raise FileNotFoundError(f"{flight}: no run.json naming the case and controller")
        run = json.loads(run_file.read_text())
        if "world_params" in run:  # flights logged before worlds existed have none
            metrics.setdefault("world_params", run["world_params"])
        name, ctrl = run["case"], run["controller"]
        trace = trace_from_logs(flight, book=book, bounds=bounds)
        traces[(name, ctrl)] = trace
        metrics["cases"].setdefault(name, {})[ctrl] = METRICS[name](trace)
    flown = controllers_of(metrics)
    metrics["controllers"] = list(flown)
    metrics["labels"] = {c: book.label(c) for c in flown}
    complete = {n: v for n, v in metrics["cases"].items() if set(v) == set(flown)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (out_dir / "report.md").write_text(markdown({**metrics, "cases": complete}, notes=NOTES), encoding="utf-8")
    write_figures(out_dir, traces, labels=metrics["labels"])
    return metrics
