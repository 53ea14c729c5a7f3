"""The in-process runner: the flight controller's cascade and the plant in one loop, no sockets.

The same modules and the same scheduler the SITL processes run; the fast path for batch work and the reference
the SITL stack is held against. Case time starts at release (t = 0).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np

from fc.config import load_config as load_fc_config
from fc.control.cascade import Cascade, Measurement
from gcs_scripts.cases import Case, CaseBook
from gcs_scripts.trace import Trace, lumped_disturbance
from simlink.config import load_config as load_sim_config
from simlink.disturbance import Disturbance
from simlink.sim import Simulator


def run_case(
    book: CaseBook,
    name: str,
    *,
    eso: bool,
    fc_config: str | Path | None = None,
    sim_config: str | Path | None = None,
    fc_overrides: dict[str, Any] | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` (PD+ESO if ``eso`` else PD alone) and return its trace (``None`` if not recording)."""
    case: Case = book.cases[name]
    overrides = book.controller_overrides(name, eso=eso)
    if fc_overrides:
        from sitl_common.config import merge

        overrides = merge(overrides, fc_overrides)
    fcc = load_fc_config(fc_config, overrides=overrides)
    simc = load_sim_config(sim_config)
    sim = Simulator(
        params=simc.vehicle,
        initial_state=case.initial_state,
        disturbance=Disturbance(case.disturbance),
        physics_hz=simc.physics.rate_hz,
        integrator=simc.physics.integrator,
    )
    cascade = Cascade(fcc)
    trajectory = case.trajectory
    n_steps = round(case.duration_s * simc.physics.rate_hz)
    sim.release()
    rows: list[tuple[Any, ...]] = []
    append = rows.append
    esos = cascade.esos
    snapshot = tuple((e.z1, e.z2, e.z3) for e in esos)
    next_tick = cascade.next_tick_us
    controls = cascade.controls
    sp = None
    for _ in range(n_steps + 1):
        t_us = sim.t_us
        if t_us >= next_tick():
            sp = trajectory(t_us * 1e-6)
            controls = cascade.update(t_us, Measurement.from_state(sim.state), sp)
            if record:
                snapshot = tuple((e.z1, e.z2, e.z3) for e in esos)
        if record:
            append((t_us, sim.state, cascade.u_clip, sp.pos, sp.yaw_rad, snapshot))
        sim.step(controls)
    if not record:
        return None
    return _to_trace(rows, sim)


def _to_trace(rows: list[tuple[Any, ...]], sim: Simulator) -> Trace:
    t_s = np.array([r[0] for r in rows], dtype=float) * 1e-6
    state = np.array([r[1] for r in rows], dtype=float)
    u_cmd = np.array([r[2] for r in rows], dtype=float)
    d_inj = np.array([sim.disturbance(t) for t in t_s], dtype=float)
    return Trace(
        t_s=t_s,
        state=state,
        ref_pos=np.array([r[3] for r in rows], dtype=float),
        ref_yaw=np.array([r[4] for r in rows], dtype=float),
        u_cmd=u_cmd,
        d_inj=d_inj,
        d_true=lumped_disturbance(state, u_cmd, d_inj, bounds=sim.params.input_bounds),
        eso=np.array([r[5] for r in rows], dtype=float),
    )
