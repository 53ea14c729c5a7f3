"""Rebuild a ``Trace`` from a flight's logs: simlink's true state and fc's onboard log (MCAP).

A flight directory holds ``sim.mcap`` (``/sim/state`` per lockstep exchange), ``fc.mcap`` (``/fc/tick`` per
controller tick) and ``run.json`` (which case and controller were flown). Case time starts at fc's arm tick,
which is the exchange at which simlink released the vehicle.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from gcs_scripts.cases import CaseBook
from gcs_scripts.trace import Trace, lumped_disturbance
from sitl_common.mcaplog import read_messages


def _rows(path: Path, topic: str) -> list[dict[str, Any]]:
    return [rec for _, _, rec in read_messages(path, topics=[topic])]


def trace_from_logs(flight_dir: Path, *, book: CaseBook | None = None, bounds: tuple[float, ...]) -> Trace:
    """The trace of one flight. With ``book`` and a ``run.json`` naming the case, the trace ends at the case's
    duration (the logs run on until the stack is stopped) and the reference is the case's trajectory; otherwise
    the whole log, and the setpoint fc tracked."""
    fc_rows = _rows(flight_dir / "fc.mcap", "/fc/tick")
    armed = [r for r in fc_rows if r["armed"]]
    if not armed:
        raise ValueError(f"{flight_dir}: the vehicle was never armed (no armed /fc/tick records)")
    t_arm = min(r["t_us"] for r in armed)
    ticks = {r["t_us"]: r for r in armed}
    sim_rows = [r for r in _rows(flight_dir / "sim.mcap", "/sim/state") if r["t_us"] >= t_arm]
    end = max(ticks)
    sim_rows = [r for r in sim_rows if r["t_us"] <= end and r["t_us"] in ticks]
    if not sim_rows:
        raise ValueError(f"{flight_dir}: no plant state after arming")
    run = flight_dir / "run.json"
    case = book.cases[json.loads(run.read_text())["case"]] if book is not None and run.exists() else None
    if case is not None:  # the case, as the in-process trace has it: the log runs on until the stack is stopped
        end_us = t_arm + round(case.duration_s * 1e6)
        sim_rows = [r for r in sim_rows if r["t_us"] <= end_us]
    t_us = np.array([r["t_us"] for r in sim_rows], dtype=np.int64)
    tick_rows = [ticks[t] for t in t_us]
    t_s = (t_us - t_arm) * 1e-6
    state = np.array([r["state"] for r in sim_rows], dtype=float)
    d_inj = np.array([r["d"] for r in sim_rows], dtype=float)
    u_cmd = np.array([r["u_clip"] for r in tick_rows], dtype=float)
    sp = np.array([r["sp"] for r in tick_rows], dtype=float)
    eso = np.stack([np.array([r[k] for r in tick_rows], dtype=float) for k in ("z1", "z2", "z3")], axis=2)
    ref_pos, ref_yaw = sp[:, 0:3], sp[:, 9]
    if case is not None:
        samples = [case.trajectory(float(t)) for t in t_s]
        ref_pos = np.array([s.pos for s in samples], dtype=float)
        ref_yaw = np.array([s.yaw_rad for s in samples], dtype=float)
    return Trace(
        t_s=t_s,
        state=state,
        ref_pos=ref_pos,
        ref_yaw=ref_yaw,
        u_cmd=u_cmd,
        d_inj=d_inj,
        d_true=lumped_disturbance(state, u_cmd, d_inj, bounds=bounds),
        eso=eso,
    )
