"""Rebuild a ``Trace`` from a flight's logs: simlink's true state and fc's onboard log (MCAP).

A flight directory holds ``sim.mcap`` (``/sim/state`` per lockstep exchange), ``fc.mcap`` (``/fc/tick`` per
controller tick) and ``run.json`` (which case and controller were flown). Case time starts at fc's arm tick,
which is the exchange at which simlink released the vehicle.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from gcs_scripts.experiments.cases import CaseBook
from gcs_scripts.experiments.trace import Trace, lumped_disturbance
from sitl_common.mcaplog import read_messages, read_records


def _table(path: Path, topic: str, fields: tuple[str, ...]) -> dict[str, np.ndarray]:
    """``fields`` of every ``topic`` record in ``path`` as arrays, in file order: one numpy pass over a binary
    channel (``read_records``); a log written before the records were binary (JSON) row by row."""
    try:
        return read_records(path, topic)
    except ValueError:
        rows = [rec for _, _, rec in read_messages(path, topics=[topic])]
        return {k: np.array([r[k] for r in rows]) for k in fields}


def trace_from_logs(flight_dir: Path, *, book: CaseBook | None = None, bounds: tuple[float, ...]) -> Trace:
    """The trace of one flight. With ``book`` and a ``run.json`` naming the case, the trace ends at the case's
    duration (the logs run on until the stack is stopped) and the reference is the case's trajectory; otherwise
    the whole log, and the setpoint fc tracked."""
    fc = _table(flight_dir / "fc.mcap", "/fc/tick", ("t_us", "armed", "sp", "u_clip", "z1", "z2", "z3"))
    armed = np.flatnonzero(np.asarray(fc.get("armed", ()), dtype=np.int64) != 0)
    if armed.size == 0:
        raise ValueError(f"{flight_dir}: the vehicle was never armed (no armed /fc/tick records)")
    fc_t = np.asarray(fc["t_us"], dtype=np.int64)
    t_arm = int(fc_t[armed].min())
    ticks = {int(t): int(i) for t, i in zip(fc_t[armed], armed, strict=True)}  # the last armed tick of each time
    end = max(ticks)
    sim = _table(flight_dir / "sim.mcap", "/sim/state", ("t_us", "state", "d"))
    sim_t = np.asarray(sim.get("t_us", ()), dtype=np.int64)
    keep = [i for i, t in enumerate(sim_t.tolist()) if t_arm <= t <= end and t in ticks]
    if not keep:
        raise ValueError(f"{flight_dir}: no plant state after arming")
    run = flight_dir / "run.json"
    case = book.cases[json.loads(run.read_text())["case"]] if book is not None and run.exists() else None
    if case is not None:  # the case, as the in-process trace has it: the log runs on until the stack is stopped
        end_us = t_arm + round(case.duration_s * 1e6)
        keep = [i for i in keep if sim_t[i] <= end_us]
    rows = np.array(keep, dtype=np.int64)
    t_us = sim_t[rows]
    tick_rows = np.array([ticks[t] for t in t_us.tolist()], dtype=np.int64)
    t_s = (t_us - t_arm) * 1e-6
    state = np.asarray(sim["state"], dtype=float)[rows]
    d_inj = np.asarray(sim["d"], dtype=float)[rows]
    u_cmd = np.asarray(fc["u_clip"], dtype=float)[tick_rows]
    sp = np.asarray(fc["sp"], dtype=float)[tick_rows]
    eso = np.stack([np.asarray(fc[k], dtype=float)[tick_rows] for k in ("z1", "z2", "z3")], axis=2)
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
