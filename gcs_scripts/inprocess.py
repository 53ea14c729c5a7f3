"""The in-process runner: the flight controller's cascade and the plant in one loop, no sockets.

The same modules and the same scheduler the SITL processes run; the fast path for batch work and the reference
the SITL stack is held against. Case time starts at release (t = 0).
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np

from fc.config import load_config as load_fc_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from gcs_scripts.cases import Case, CaseBook
from gcs_scripts.trace import Trace, lumped_disturbance
from simlink.config import load_config as load_sim_config
from simlink.disturbance import Disturbance
from simlink.sim import Simulator
from sitl_common.config import merge


def run_case(
    book: CaseBook,
    name: str,
    *,
    controller: str,
    fc_config: str | Path | None = None,
    sim_config: str | Path | None = None,
    fc_overrides: dict[str, Any] | None = None,
    sim_overrides: dict[str, Any] | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` with the named ``controller`` of the case book (``pd``, ``pd_eso``, ...) and return
    its trace (``None`` if not recording). ``fc_overrides`` lay over the controller's configuration,
    ``sim_overrides`` over the plant's (``simlink/defaults.yaml`` keys, e.g. a mass the controller does not know)."""
    case: Case = book.cases[name]
    overrides = book.controller_overrides(name, controller=controller)
    if fc_overrides:
        overrides = merge(overrides, fc_overrides)
    fcc = load_fc_config(fc_config, overrides=overrides)
    simc = load_sim_config(sim_config, overrides=sim_overrides)
    sim = Simulator(
        params=simc.vehicle,
        initial_state=case.initial_state,
        disturbance=Disturbance(case.disturbance),
        physics_hz=simc.physics.rate_hz,
        integrator=simc.physics.integrator,
    )
    cascade = Cascade(fcc)
    n_steps = round(case.duration_s * simc.physics.rate_hz)
    states = np.empty((n_steps + 1, 12)) if record else None
    ticks: list[tuple[Any, ...]] = []
    fly(sim, cascade, case.trajectory, n_steps=n_steps, states=states, ticks=ticks if record else None)
    if states is None:
        return None
    return _to_trace(states, ticks, sim)


def fly(
    sim: Simulator,
    cascade: Cascade,
    trajectory: Callable[[float], Setpoint],
    *,
    n_steps: int,
    states: np.ndarray | None = None,
    ticks: list[tuple[Any, ...]] | None = None,
) -> None:
    """Release the vehicle and run ``n_steps`` physics steps (plus the final sample) of the closed loop.

    Between controller ticks the plant advances several steps in one call with the controls held. If given,
    ``states`` (n_steps + 1, 12) receives the true state at every physics step and ``ticks`` one row per
    controller tick: (t_us, u_clip, setpoint position, setpoint yaw, ESO states).
    """
    sim.release()
    step_us = sim.step_us
    k = 0
    while k <= n_steps:
        t_us = sim.t_us
        sp = trajectory(t_us * 1e-6)
        controls = cascade.update(t_us, Measurement.from_state(sim.state), sp)
        if ticks is not None:
            z = cascade.observer_states
            ticks.append((t_us, cascade.u_clip, sp.pos, sp.yaw_rad, tuple(z[i::6] for i in range(6))))
        n = max(1, min(n_steps + 1 - k, -(-(cascade.next_tick_us() - t_us) // step_us)))
        sim.advance(controls, n, None if states is None else states[k : k + n])
        k += n


def _to_trace(states: np.ndarray, ticks: list[tuple[Any, ...]], sim: Simulator) -> Trace:
    t_s = np.arange(states.shape[0]) * (sim.step_us * 1e-6)
    return trace_from_ticks(
        states,
        t_s=t_s,
        tick_us=np.array([r[0] for r in ticks], dtype=float),
        u_clip=np.array([r[1] for r in ticks], dtype=float),
        ref_pos=np.array([r[2] for r in ticks], dtype=float),
        ref_yaw=np.array([r[3] for r in ticks], dtype=float),
        eso=np.array([r[4] for r in ticks], dtype=float),
        d_inj=np.array([sim.disturbance(t) for t in t_s], dtype=float),
        bounds=sim.params.input_bounds,
    )


def trace_from_ticks(
    states: np.ndarray,
    *,
    t_s: np.ndarray,
    tick_us: np.ndarray,
    u_clip: np.ndarray,
    ref_pos: np.ndarray,
    ref_yaw: np.ndarray,
    eso: np.ndarray,
    d_inj: np.ndarray,
    bounds: tuple[float, ...],
) -> Trace:
    """The trace of a flight from the state at every physics step (case time ``t_s``) and one row per controller
    tick (``tick_us`` its time, then what it commanded, the setpoint and the observers' (6, 3) states), each
    held until the next tick; ``d_inj`` the injected disturbance at ``t_s``. The batch engine builds its traces
    here too."""
    held = np.searchsorted(tick_us * 1e-6, t_s + 1e-9, side="right") - 1
    u_cmd = u_clip[held]
    return Trace(
        t_s=t_s,
        state=states,
        ref_pos=ref_pos[held],
        ref_yaw=ref_yaw[held],
        u_cmd=u_cmd,
        d_inj=d_inj,
        d_true=lumped_disturbance(states, u_cmd, d_inj, bounds=bounds),
        eso=eso[held],
    )
