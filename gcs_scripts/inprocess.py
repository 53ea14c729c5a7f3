"""The in-process runner: the flight controller's cascade and the plant's world in one loop, no sockets.

The same modules, the same scheduler and the same world pipeline (``simlink.world.pipeline.World``) the SITL
processes run, exchanged at the lockstep rate: each exchange the cascade is given the world's measurement and
its controls go back through ``World.exchange``, exactly as over the plant link (without the link's float32
quantisation). The fast path for batch work and the reference the SITL stack is held against. Case time starts
at release (t = 0).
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
from simlink.world.config import WorldConfig, load_world
from simlink.world.pipeline import World
from sitl_common.config import ConfigError, merge


def build_world(case: Case, *, sim_config: str | Path | None = None, world: WorldConfig | None = None) -> World:
    """The world of case ``case``: the plant of ``sim_config`` in ``world`` (default: ideal), no ground."""
    simc = load_sim_config(sim_config)
    if simc.physics.integrator != "rk4":
        raise ConfigError(f"physics.integrator = {simc.physics.integrator!r}: the world pipeline integrates with rk4")
    return World(
        params=simc.vehicle,
        world=world,
        initial_state=case.initial_state,
        disturbance=Disturbance(case.disturbance),
        physics_hz=simc.physics.rate_hz,
        exchange_hz=simc.link.exchange_hz,
    )


def run_case(
    book: CaseBook,
    name: str,
    *,
    controller: str,
    fc_config: str | Path | None = None,
    sim_config: str | Path | None = None,
    fc_overrides: dict[str, Any] | None = None,
    world: WorldConfig | str | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` with the named ``controller`` of the case book (``pd``, ``pd_eso``, ...) in ``world``
    (a ``WorldConfig``, a world name or file; default ideal) and return its trace (``None`` if not recording)."""
    case: Case = book.cases[name]
    overrides = book.controller_overrides(name, controller=controller)
    if fc_overrides:
        overrides = merge(overrides, fc_overrides)
    fcc = load_fc_config(fc_config, overrides=overrides)
    wc = world if isinstance(world, WorldConfig) else load_world(world if world is not None else "ideal")
    plant = build_world(case, sim_config=sim_config, world=wc)
    cascade = Cascade(fcc)
    n_exchanges = round(case.duration_s * 1e6 / plant.period_us)
    n_rows = n_exchanges * plant.n_steps + 1
    states = np.empty((n_rows, 12)) if record else None
    env = np.empty((n_rows, 6)) if record else None
    ticks: list[tuple[Any, ...]] = []
    fly(plant, cascade, case.trajectory, n_exchanges=n_exchanges, states=states, env=env,
        ticks=ticks if record else None)
    if states is None or env is None:
        return None
    return _to_trace(states, env, ticks, plant)


def fly(
    plant: World,
    cascade: Cascade,
    trajectory: Callable[[float], Setpoint],
    *,
    n_exchanges: int,
    states: np.ndarray | None = None,
    env: np.ndarray | None = None,
    ticks: list[tuple[Any, ...]] | None = None,
) -> None:
    """Release the vehicle and run ``n_exchanges`` lockstep exchanges of the closed loop.

    If given, ``states`` (n_exchanges * n_steps + 1, 12) receives the true state at every physics step (the last
    row the final state), ``env`` the injected disturbance there, and ``ticks`` one row per controller
    tick: (t_us, u_clip, setpoint position, setpoint yaw, ESO states)."""
    n = plant.n_steps
    update = cascade.update
    exchange = plant.exchange
    t_us = 0
    for k in range(n_exchanges + 1):
        meas = plant.measurement
        m = Measurement((meas[0], meas[1], meas[2]), (meas[6], meas[7], meas[8]), (meas[3], meas[4], meas[5]),
                        (meas[9], meas[10], meas[11]))
        ticked = t_us >= cascade.next_tick_us()
        if ticked:
            sp = trajectory(t_us * 1e-6)
            controls = update(t_us, m, sp)
            if ticks is not None:
                z = cascade.observer_states
                ticks.append((t_us, cascade.u_clip, sp.pos, sp.yaw_rad, tuple(z[i::6] for i in range(6))))
        else:
            controls = cascade.controls
        if k == n_exchanges:
            break
        rows = slice(k * n, (k + 1) * n)
        exchange(controls, True, out=None if states is None else states[rows], env=None if env is None else env[rows])
        t_us += plant.period_us
    if states is not None:
        states[-1] = plant.state
    if env is not None:
        env[-1] = plant.injected()


def _to_trace(states: np.ndarray, env: np.ndarray, ticks: list[tuple[Any, ...]], plant: World) -> Trace:
    t_s = np.arange(states.shape[0]) * (plant.step_us * 1e-6)
    tick_t = np.array([r[0] for r in ticks], dtype=float) * 1e-6
    held = np.searchsorted(tick_t, t_s + 1e-9, side="right") - 1
    u_cmd = np.array([r[1] for r in ticks], dtype=float)[held]
    return Trace(
        t_s=t_s,
        state=states,
        ref_pos=np.array([r[2] for r in ticks], dtype=float)[held],
        ref_yaw=np.array([r[3] for r in ticks], dtype=float)[held],
        u_cmd=u_cmd,
        d_inj=env,
        d_true=lumped_disturbance(states, u_cmd, env, bounds=plant.params.input_bounds),
        eso=np.array([r[4] for r in ticks], dtype=float)[held],
    )
