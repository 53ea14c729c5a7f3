"""The in-process runner: the flight controller's cascade and the plant in one loop, no sockets.

The same modules and the same scheduler the SITL processes run; the fast path for batch work and the reference
the SITL stack is held against. Case time starts at release (t = 0).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import TypeAdapter

from fc.config import load_config as load_fc_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from gcs_scripts.cases import Case, CaseBook
from gcs_scripts.trace import Trace, lumped_disturbance
from simlink.config import load_config as load_sim_config
from simlink.disturbance import Disturbance
from simlink.sim import Simulator
from sitl_common.config import merge, validate

DIVERGENCE_CHECK_US = 10_000
_CASE = TypeAdapter(Case)


class DivergedError(RuntimeError):
    """A flight stopped early: its state left the finite or went too far from its reference."""

    def __init__(self, t_s: float, reason: str) -> None:
        super().__init__(f"diverged at t = {t_s:.3f} s: {reason}")
        self.t_s = t_s
        self.reason = reason


def run_case(
    book: CaseBook,
    name: str,
    *,
    controller: str,
    fc_config: str | Path | None = None,
    sim_config: str | Path | None = None,
    fc_overrides: dict[str, Any] | None = None,
    sim_overrides: dict[str, Any] | None = None,
    scenario_overrides: dict[str, Any] | None = None,
    seed: int | None = None,
    divergence_m: float | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` with the named ``controller`` of the case book (``pd``, ``pd_eso``, ...) and return
    its trace (``None`` if not recording).

    ``fc_overrides`` lays over the controller's configuration, ``sim_overrides`` over the plant's,
    ``scenario_overrides`` over the case's own fields (duration_s, initial_position_m, disturbance, ...).
    ``seed`` seeds the run's stochastic models (the plant and controller of main have none yet: it is accepted
    so a campaign's runs carry it). ``divergence_m``: stop early with ``DivergedError`` once the state is not finite
    or the position is farther from the reference than this plus the distance at release (checked every
    10 ms of case time)."""
    case: Case = book.cases[name]
    if scenario_overrides:
        case = validate(_CASE, merge(_CASE.dump_python(case), scenario_overrides), source="scenario overrides")
        if case.gains != book.cases[name].gains:  # the case's gain set is overridden too: the book must know it
            book = dataclasses.replace(book, cases={**book.cases, name: case})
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
    fly(sim, cascade, case.trajectory, n_steps=n_steps, states=states, ticks=ticks if record else None,
        divergence_m=divergence_m)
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
    divergence_m: float | None = None,
) -> None:
    """Release the vehicle and run ``n_steps`` physics steps (plus the final sample) of the closed loop.

    Between controller ticks the plant advances several steps in one call with the controls held. If given,
    ``states`` (n_steps + 1, 12) receives the true state at every physics step and ``ticks`` one row per
    controller tick: (t_us, u_clip, setpoint position, setpoint yaw, ESO states). ``divergence_m``: raise
    ``DivergedError`` once (checked every ``DIVERGENCE_CHECK_US``) the state is not finite or the position is
    farther from the setpoint than this plus its distance at release (a step case starts far from its goal).
    """
    sim.release()
    step_us = sim.step_us
    k = 0
    check_us = 0 if divergence_m is not None else None
    start_error_m = None
    while k <= n_steps:
        t_us = sim.t_us
        sp = trajectory(t_us * 1e-6)
        if check_us is not None and t_us >= check_us:
            check_us = t_us + DIVERGENCE_CHECK_US
            state = sim.state
            if not math.isfinite(math.fsum(state)):
                raise DivergedError(t_us * 1e-6, "state not finite")
            error = math.dist(state[0:3], sp.pos)
            if start_error_m is None:
                start_error_m = error
            if error > divergence_m + start_error_m:
                raise DivergedError(t_us * 1e-6, f"position {error:.3g} m off the reference (limit "
                                    f"{divergence_m:g} m + {start_error_m:.3g} m at release)")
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
    held until the next tick; ``d_inj`` the injected disturbance at ``t_s``. The batch engine
    (``gcs_scripts.campaign.batch``) builds its traces here too."""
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
