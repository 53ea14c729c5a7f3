"""The in-process runner: the flight controller's cascade and the plant's world in one loop, no sockets.

The same modules, the same scheduler and the same world pipeline (``simlink.world.pipeline.World``) the SITL
processes run, exchanged at the lockstep rate: each exchange the cascade is given the world's measurement and
its controls go back through ``World.exchange``, exactly as over the plant link (without the link's float32
quantisation). The fast path for batch work and the reference the SITL stack is held against. Case time starts
at release (t = 0).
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
from simlink.world.config import WorldConfig, load_world, validate_world, world_params
from simlink.world.pipeline import World
from sitl_common.config import ConfigError, merge, validate

DIVERGENCE_CHECK_US = 10_000
#: A trajectory's ``reference_at``: case times (N,) -> positions (N, 3) and yaws (N,).
Reference = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]
_CASE = TypeAdapter(Case)


class DivergedError(RuntimeError):
    """A flight stopped early: its state left the finite or went too far from its reference."""

    def __init__(self, t_s: float, reason: str) -> None:
        super().__init__(f"diverged at t = {t_s:.3f} s: {reason}")
        self.t_s = t_s
        self.reason = reason


def build_world(case: Case, *, sim_config: str | Path | None = None, world: WorldConfig | None = None,
                sim_overrides: dict[str, Any] | None = None) -> World:
    """The world of case ``case``: the plant of ``sim_config`` (and ``sim_overrides``) in ``world`` (default:
    ideal), no ground."""
    simc = load_sim_config(sim_config, overrides=sim_overrides)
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


def resolve_world(world: WorldConfig | str | None, *, overrides: dict[str, Any] | None = None,
                  seed: int | None = None) -> WorldConfig:
    """``world`` (a ``WorldConfig``, a world name or file; default ideal), its seed set to ``seed`` (if given),
    then ``overrides`` (a mapping over the world's keys; an explicit ``seed`` there wins)."""
    wc = world if isinstance(world, WorldConfig) else load_world(world if world is not None else "ideal")
    if seed is None and not overrides:
        return wc
    data = world_params(wc)
    if seed is not None:
        data["seed"] = int(seed)
    return validate_world(merge(data, overrides or {}), source="world overrides")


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
    world: WorldConfig | str | None = None,
    seed: int | None = None,
    divergence_m: float | None = None,
    record: bool = True,
) -> Trace | None:
    """Fly case ``name`` with the named ``controller`` of the case book (``pd``, ``pd_eso``, ...) in ``world``
    (a ``WorldConfig``, a world name or file; default ideal) and return its trace (``None`` if not recording).

    ``fc_overrides`` lays over the controller's configuration, ``sim_overrides`` over the plant's,
    ``scenario_overrides`` over the case's own fields (duration_s, initial_position_m, disturbance, ...) and,
    under its ``world`` key, over the world's. ``seed`` becomes the world's seed (its noise, wind and dropouts).
    ``divergence_m``: stop early with ``DivergedError`` once the state is not finite or the position is farther
    from the reference than this plus the distance at release (checked every 10 ms of case time)."""
    case: Case = book.cases[name]
    world_overrides = None
    if scenario_overrides:
        scenario_overrides = dict(scenario_overrides)
        world_overrides = scenario_overrides.pop("world", None)
    if scenario_overrides:
        case = validate(_CASE, merge(_CASE.dump_python(case), scenario_overrides), source="scenario overrides")
        if case.gains != book.cases[name].gains:  # the case's gain set is overridden too: the book must know it
            book = dataclasses.replace(book, cases={**book.cases, name: case})
    overrides = book.controller_overrides(name, controller=controller)
    if fc_overrides:
        overrides = merge(overrides, fc_overrides)
    fcc = load_fc_config(fc_config, overrides=overrides)
    wc = resolve_world(world, overrides=world_overrides, seed=seed)
    plant = build_world(case, sim_config=sim_config, world=wc, sim_overrides=sim_overrides)
    cascade = Cascade(fcc)
    n_exchanges = round(case.duration_s * 1e6 / plant.period_us)
    n_rows = n_exchanges * plant.n_steps + 1
    states = np.empty((n_rows, 12)) if record else None
    env = np.empty((n_rows, 6)) if record else None
    ticks: list[tuple[Any, ...]] = []
    fly(plant, cascade, case.trajectory, n_exchanges=n_exchanges, states=states, env=env,
        ticks=ticks if record else None, divergence_m=divergence_m)
    if states is None or env is None:
        return None
    return _to_trace(states, env, ticks, plant, reference=case.trajectory.reference_at)


def fly(
    plant: World,
    cascade: Cascade,
    trajectory: Callable[[float], Setpoint],
    *,
    n_exchanges: int,
    states: np.ndarray | None = None,
    env: np.ndarray | None = None,
    ticks: list[tuple[Any, ...]] | None = None,
    divergence_m: float | None = None,
) -> None:
    """Release the vehicle and run ``n_exchanges`` lockstep exchanges of the closed loop.

    If given, ``states`` (n_exchanges * n_steps + 1, 12) receives the true state at every physics step (the last
    row the final state), ``env`` the injected disturbance there, and ``ticks`` one row per controller
    tick: (t_us, u_clip, setpoint position, setpoint yaw, ESO states). ``divergence_m``: raise
    ``DivergedError`` once (checked every ``DIVERGENCE_CHECK_US``) the true state is not finite or the position
    is farther from the reference than this plus its distance at release (a step case starts far from its goal).
    """
    n = plant.n_steps
    update = cascade.update
    exchange = plant.exchange
    t_us = 0
    check_us = 0 if divergence_m is not None else None
    start_error_m = None
    for k in range(n_exchanges + 1):
        if check_us is not None and t_us >= check_us:
            check_us = t_us + DIVERGENCE_CHECK_US
            state = plant.state
            if not math.isfinite(math.fsum(state)):
                raise DivergedError(t_us * 1e-6, "state not finite")
            error = math.dist(state[0:3], trajectory(t_us * 1e-6).pos)
            if start_error_m is None:
                start_error_m = error
            if error > divergence_m + start_error_m:
                raise DivergedError(t_us * 1e-6, f"position {error:.3g} m off the reference (limit "
                                    f"{divergence_m:g} m + {start_error_m:.3g} m at release)")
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


def _to_trace(states: np.ndarray, env: np.ndarray, ticks: list[tuple[Any, ...]], plant: World, *,
              reference: Reference | None = None) -> Trace:
    return trace_from_ticks(
        states,
        t_s=np.arange(states.shape[0]) * (plant.step_us * 1e-6),
        tick_us=np.array([r[0] for r in ticks], dtype=float),
        u_clip=np.array([r[1] for r in ticks], dtype=float),
        ref_pos=np.array([r[2] for r in ticks], dtype=float),
        ref_yaw=np.array([r[3] for r in ticks], dtype=float),
        eso=np.array([r[4] for r in ticks], dtype=float),
        d_inj=env,
        bounds=plant.params.input_bounds,
        reference=reference,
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
    reference: Reference | None = None,
) -> Trace:
    """The trace of a flight from the state at every physics step (case time ``t_s``) and one row per controller
    tick (``tick_us`` its time, then what it commanded, the setpoint and the observers' (6, 3) states), each
    held until the next tick; ``d_inj`` the injected disturbance at ``t_s``. With ``reference`` (a
    trajectory's ``reference_at``) the reference is the trajectory at every row's own time, as the SITL trace
    takes it (``gcs_scripts.logs``), rather than the tick's setpoint held between ticks: the metrics then hold
    the true state to the trajectory at the same instant (held, the helix's reference lags half the rows by one
    physics step: 3 mm at 3 m/s). The batch engine (``gcs_scripts.campaign.batch``) builds its traces here too."""
    held = np.searchsorted(tick_us * 1e-6, t_s + 1e-9, side="right") - 1
    u_cmd = u_clip[held]
    if reference is not None:
        row_pos, row_yaw = reference(t_s)
    else:
        row_pos, row_yaw = ref_pos[held], ref_yaw[held]
    return Trace(
        t_s=t_s,
        state=states,
        ref_pos=row_pos,
        ref_yaw=row_yaw,
        u_cmd=u_cmd,
        d_inj=d_inj,
        d_true=lumped_disturbance(states, u_cmd, d_inj, bounds=bounds),
        eso=eso[held],
    )
