"""``sitl paper``: fly the paper's five cases with PD alone and PD+ESO; write metrics, report and figures."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path
from typing import Any

from gcs_scripts.cases import PAPER_CASES, load_cases
from gcs_scripts.inprocess import run_case
from gcs_scripts.metrics import METRICS
from gcs_scripts.report import CONTROLLERS, LABELS, markdown, write_figures
from gcs_scripts.trace import Trace
from simlink.world.config import DEFAULT_WORLD, load_world, world_params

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
) -> dict[str, Any]:
    """Fly every case with both controllers in ``world`` (a named world or a world YAML; in-process, or through
    the SITL stack with the in-process reference beside it); write metrics.json, report.md, figures and traces
    (and, for SITL, the logs)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "traces").mkdir(exist_ok=True)
    book = load_cases(cases_file)
    world_cfg = load_world(world)
    metrics: dict[str, Any] = {"mode": mode, "world": str(world), "world_params": world_params(world_cfg),
                               "cases": {}}
    reference: dict[str, Any] | None = {} if mode == "sitl" else None
    traces: dict[tuple[str, str], Trace] = {}
    total = len(cases) * len(CONTROLLERS)
    done = 0
    for name in cases:
        metrics["cases"][name] = {}
        if reference is not None:
            reference[name] = {}
        for ctrl in CONTROLLERS:
            t0 = time.perf_counter()
            if mode == "sitl":
                from gcs_scripts.sitl_flight import fly_case_sitl

                trace = fly_case_sitl(book, name, controller=ctrl, flight_dir=out_dir / "logs" / f"{name}_{ctrl}",
                                      speed=speed, fc_config=fc_config, sim_config=sim_config, pin=pin,
                                      world=world_cfg)
            else:
                trace = run_case(book, name, controller=ctrl, fc_config=fc_config, sim_config=sim_config,
                                 world=world_cfg)
            wall = time.perf_counter() - t0
            assert trace is not None
            traces[(name, ctrl)] = trace
            trace.save(str(out_dir / "traces" / f"{name}_{ctrl}.npz"))
            metrics["cases"][name][ctrl] = METRICS[name](trace)
            if reference is not None:
                ref_trace = run_case(book, name, controller=ctrl, fc_config=fc_config, sim_config=sim_config,
                                     world=world_cfg)
                assert ref_trace is not None
                reference[name][ctrl] = METRICS[name](ref_trace)
            done += 1
            if progress:
                sim_s = float(trace.t_s[-1])
                print(f"[{done}/{total}] {name:<13} {LABELS[ctrl]:<7} {sim_s:5.1f} s simulated in "
                      f"{wall:5.2f} s wall ({mode})", file=sys.stderr, flush=True)
    if reference is not None:
        metrics["in_process_reference"] = reference
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    notes = NOTES if world == DEFAULT_WORLD else [
        f"World: `{world}` (`metrics.json` `world_params`; docs/world.md). The notes below were written for the "
        "ideal world; targets are the paper's.", *NOTES]
    (out_dir / "report.md").write_text(markdown(metrics, notes=notes), encoding="utf-8")
    figures = write_figures(out_dir, traces)
    if progress:
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'report.md'} and {len(figures)} figures",
              file=sys.stderr)
    return metrics


def report_from_logs(flight_dirs: list[Path], out_dir: Path, *, cases_file: str | None = None,
                     sim_config: str | None = None) -> dict[str, Any]:
    """``sitl report``: flight log directories (sim.mcap, fc.mcap, run.json) -> metrics.json, report.md,
    figures; the same metrics and report as a ``sitl paper`` run."""
    from gcs_scripts.logs import trace_from_logs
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
    complete = {n: v for n, v in metrics["cases"].items() if set(v) == set(CONTROLLERS)}
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (out_dir / "report.md").write_text(markdown({**metrics, "cases": complete}, notes=NOTES), encoding="utf-8")
    write_figures(out_dir, traces)
    return metrics
