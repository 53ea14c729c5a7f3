"""``sitl paper``: fly the paper's five cases with PD alone and PD+ESO; write metrics, report and figures."""

from __future__ import annotations

import json
import math
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.experiments.cases import PAPER_CASES, load_cases, paper_controllers, with_controllers
from gcs_scripts.experiments.flown import flown_config, write_config
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.report import controllers_of, markdown, write_figures
from gcs_scripts.experiments.trace import Trace
from simlink.world.config import DEFAULT_WORLD, load_world, world_params
from sitl_common.startup import mark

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
) -> dict[str, Any]:
    """Fly every case in ``world`` (a named world or a world YAML) with the world's controllers
    (``paper_controllers(world)``: PD and PD+ESO in the ideal world; PD tuned for lag and delay, PD+ESO and
    PD+ESO robust in any other; or ``controllers``: names of the case book or controller files), in-process or
    through the SITL stack with the in-process reference beside it; write metrics.json (with each flight's fc
    configuration as flown: its digest and its file under ``controllers/``), report.md, figures and traces
    (and, for SITL, the logs). A controller flies the same configuration in every world."""
    mark("paper:start")
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "traces").mkdir(exist_ok=True)
    layer, flown = with_controllers(None, controllers or paper_controllers(world))
    book = load_cases(cases_file, overrides=layer)
    world_cfg = load_world(world)
    if progress:
        print(f"sitl paper: world {world}: flying " + ", ".join(f"{c} ({book.label(c)})" for c in flown),
              file=sys.stderr, flush=True)
    for ctrl in flown:
        if ctrl not in book.controllers:
            raise KeyError(f"controller {ctrl!r}: not one of {sorted(book.controllers)}")
    labels = {c: book.label(c) for c in flown}
    metrics: dict[str, Any] = {"mode": mode, "world": str(world), "world_params": world_params(world_cfg),
                               "controllers": list(flown), "labels": labels,
                               "cases": {}, "fc_configs": {}}
    reference: dict[str, Any] | None = {} if mode == "sitl" else None
    traces: dict[tuple[str, str], Trace] = {}
    total = len(cases) * len(flown)
    done = 0
    for name in cases:
        metrics["cases"][name] = {}
        if reference is not None:
            reference[name] = {}
        metrics["fc_configs"][name] = {}
        for ctrl in flown:
            t0 = time.perf_counter()
            metrics["fc_configs"][name][ctrl] = write_config(
                flown_config(book, name, controller=ctrl, fc_config=fc_config), out_dir / "controllers")

            def in_process(name: str = name, ctrl: str = ctrl) -> Trace:
                trace = run_case(book, name, controller=ctrl, fc_config=fc_config, sim_config=sim_config,
                                 world=world_cfg)
                assert trace is not None
                return trace

            ref_traces: list[Trace] = []

            def reference_run(into: list[Trace] = ref_traces, run: Callable[[], Trace] = in_process) -> None:
                into.append(run())

            if mode == "sitl":
                from gcs_scripts.experiments.sitl_flight import fly_case_sitl

                # the in-process reference is computed while the stack's processes load their kernels
                trace = fly_case_sitl(book, name, controller=ctrl, flight_dir=out_dir / "logs" / f"{name}_{ctrl}",
                                      speed=speed, fc_config=fc_config, sim_config=sim_config, pin=pin,
                                      world=world_cfg, while_starting=reference_run)
            else:
                trace = in_process()
            wall = time.perf_counter() - t0
            traces[(name, ctrl)] = trace
            trace.save(str(out_dir / "traces" / f"{name}_{ctrl}.npz"))
            metrics["cases"][name][ctrl] = {**METRICS[name](trace), **bounded(trace)}
            if reference is not None:
                (ref_trace,) = ref_traces
                reference[name][ctrl] = {**METRICS[name](ref_trace), **bounded(ref_trace)}
                mark("paper:reference")
            done += 1
            if progress:
                sim_s = float(trace.t_s[-1])
                print(f"[{done}/{total}] {name:<13} {labels[ctrl]:<13} {sim_s:5.1f} s simulated in "
                      f"{wall:5.2f} s wall ({mode})", file=sys.stderr, flush=True)
    if reference is not None:
        metrics["in_process_reference"] = reference
    notes = NOTES if str(world) == DEFAULT_WORLD else world_notes(metrics, book=book, world=str(world),
                                                             fc_config=fc_config)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (out_dir / "report.md").write_text(markdown(metrics, notes=notes), encoding="utf-8")
    mark("paper:report")
    figures = write_figures(out_dir, traces, labels=labels)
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
