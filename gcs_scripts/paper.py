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
    cases: tuple[str, ...] = PAPER_CASES,
    fc_config: str | None = None,
    sim_config: str | None = None,
    cases_file: str | None = None,
    progress: bool = True,
) -> dict[str, Any]:
    """Fly every case in-process with both controllers; write metrics.json, report.md, figures, traces."""
    out_dir.mkdir(parents=True, exist_ok=True)
    (out_dir / "traces").mkdir(exist_ok=True)
    book = load_cases(cases_file)
    metrics: dict[str, Any] = {"mode": "in-process", "cases": {}}
    traces: dict[tuple[str, str], Trace] = {}
    total = len(cases) * len(CONTROLLERS)
    done = 0
    for name in cases:
        metrics["cases"][name] = {}
        for ctrl in CONTROLLERS:
            t0 = time.perf_counter()
            trace = run_case(book, name, eso=ctrl == "pd_eso", fc_config=fc_config, sim_config=sim_config)
            wall = time.perf_counter() - t0
            assert trace is not None
            traces[(name, ctrl)] = trace
            trace.save(str(out_dir / "traces" / f"{name}_{ctrl}.npz"))
            metrics["cases"][name][ctrl] = METRICS[name](trace)
            done += 1
            if progress:
                sim_s = float(trace.t_s[-1])
                print(f"[{done}/{total}] {name:<13} {LABELS[ctrl]:<7} {sim_s:5.1f} s simulated in "
                      f"{wall:5.2f} s ({sim_s / wall:4.0f}x)", file=sys.stderr, flush=True)
    (out_dir / "metrics.json").write_text(json.dumps(metrics, indent=2) + "\n", encoding="utf-8")
    (out_dir / "report.md").write_text(markdown(metrics, notes=NOTES), encoding="utf-8")
    figures = write_figures(out_dir, traces)
    if progress:
        print(f"wrote {out_dir / 'metrics.json'}, {out_dir / 'report.md'} and {len(figures)} figures",
              file=sys.stderr)
    return metrics
