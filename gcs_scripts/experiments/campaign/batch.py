"""The in-process closed loop: fc's cascade and the plant's world pipeline, no sockets, flown compiled (numba).

``fly_batch(book, runs)`` flies each ``BatchRun`` (a case of the book, a controller, configurations, overrides,
a world, a seed, a divergence limit) and returns, per run, its ``Trace`` or the ``DivergedError`` that stopped it.
This is the one closed loop: ``gcs_scripts.experiments.inprocess.run_case`` is ``fly_batch`` with one run, and a
campaign's
process pool gives each worker a chunk of runs. The same modules, the same scheduler and the same world
pipeline the SITL processes run, exchanged at the lockstep rate: each exchange the cascade is given the world's
measurement and its controls go back through the World's own exchange (``simlink.world.step.step``), exactly as
over the plant link (without the link's float32 quantisation). Case time starts at release (t = 0).

What is compiled, and from where (one source of the equations):

- the controller tick is ``fc.control.kernel.tick`` (the cascade's own compiled tick over ``position``,
  ``attitude`` and ``estimation.eso``), fed the parameter and state arrays a real ``Cascade`` builds
  (``configure`` and ``reset``), so gains, limits, observer settings and rates are the configuration's;
- the plant and its world are ``simlink.world.step.step``, what ``World.exchange`` runs: release, the
  compute-delay queue, the disturbance sampled at every RK4 stage time (``simlink.disturbance``'s shape
  functions), and ``simlink.world.kernel.exchange`` (actuator lag and rate limit, tanh, mismatch, disturbance +
  wind drag, RK4 over ``simlink.plant.derivative_kernel``, the sensors' delay line, contact, ``measure_core``),
  fed the arrays a real ``World`` builds;
- the divergence check (``divergence_m``), every ``DIVERGENCE_CHECK_US`` of case time.

What is precomputed in Python: per run, the world's sensor noise and wind blocks, drawn from the World's own
generators by its own ``Noise`` and ``Wind`` in the blocks it would draw (only for worlds that draw: ideal
sensors share one quiet block, still or steady air one short wind block); once per distinct value, the
configurations and cases, the loop schedule (at which exchanges the cascade ticks and which loops are due:
``fc.scheduler.Divider`` driven as the cascade drives it) per (exchange period, loop rates, duration), and the
setpoints per (schedule, trajectory), from the trajectory objects themselves (setpoints are a function of case
time only). Vehicles in one call may differ in every gain, rate, vehicle parameter, world, case, trajectory and
disturbance.

Recording: with ``record=True`` the kernel writes the state and the injected disturbance at every physics step
(the metrics read them at that rate) and the clipped command and the observer states per tick: everything
``Trace`` holds, assembled by ``trace_from_ticks``. With ``record=False`` it keeps nothing but the last state
(``final_states``).

``NUMBA_DISABLE_JIT=1`` runs the same functions interpreted. Not supported: the Euler integrator
(``sim.physics.integrator: euler``; the world pipeline integrates with RK4): ``UnsupportedRunError`` before
anything flies, naming the run (``supported`` says why).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any

import numba
import numpy as np
from numba.extending import register_jitable
from pydantic import TypeAdapter

from fc.config import FcConfig
from fc.config import load_config as load_fc_config
from fc.control import kernel
from fc.control.cascade import Cascade, Measurement
from fc.scheduler import Divider
from gcs_scripts.experiments.cases import Case, CaseBook
from gcs_scripts.experiments.trace import Trace, lumped_disturbance
from simlink import disturbance as dist
from simlink.config import SimConfig
from simlink.config import load_config as load_sim_config
from simlink.world import kernel as wk
from simlink.world import step as world_step
from simlink.world.config import WorldConfig, load_world, validate_world, world_params
from simlink.world.pipeline import World
from simlink.world.sensors import ROW as NOISE_ROW
from sitl_common import failures as fl
from sitl_common.config import ConfigError, merge, validate

__all__ = ["DIVERGENCE_CHECK_US", "BatchRun", "DivergedError", "UnsupportedRunError", "final_states", "fly_batch",
           "resolve_world", "supported", "trace_from_ticks"]

DIVERGENCE_CHECK_US = 10_000
#: A trajectory's ``reference_at``: case times (N,) -> positions (N, 3) and yaws (N,).
Reference = Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]]


class DivergedError(RuntimeError):
    """A flight stopped early: its state left the finite or went too far from its reference."""

    def __init__(self, t_s: float, reason: str) -> None:
        super().__init__(f"diverged at t = {t_s:.3f} s: {reason}")
        self.t_s = t_s
        self.reason = reason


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


@dataclass(frozen=True)
class BatchRun:
    """One flight: the case ``name`` and ``controller`` of the book, the configuration files, the overrides laid
    over the controller's configuration (``fc_overrides``), the plant's (``sim_overrides``) and the case's own
    fields (``scenario_overrides``: duration_s, initial_position_m, disturbance, ...; under its ``world`` key,
    the world's), the world (a ``WorldConfig``, a world name or file; default ideal), the run's seed (the world's
    seed: its noise, wind and dropouts) and the divergence limit (``divergence_m``: stop with ``DivergedError``
    once the state is not finite or the position is farther from the reference than this plus the distance at
    release, checked every ``DIVERGENCE_CHECK_US`` of case time)."""

    name: str
    controller: str
    fc_config: str | Path | None = None
    sim_config: str | Path | None = None
    fc_overrides: Mapping[str, Any] | None = None
    sim_overrides: Mapping[str, Any] | None = None
    scenario_overrides: Mapping[str, Any] | None = None
    world: WorldConfig | str | None = None
    seed: int | None = None
    divergence_m: float | None = None

    def kwargs(self) -> dict[str, Any]:
        """The fields as keyword arguments (``run_case(book, **run.kwargs())``; shallow, unlike
        ``dataclasses.asdict``: configuration objects stay objects)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class UnsupportedRunError(ConfigError):
    """A run the closed loop cannot fly (today: the Euler integrator)."""


# ---- compiled part ---------------------------------------------------------------------------------------
# status rows: outcome, case time (us) of the stop
OK, NOT_FINITE, TOO_FAR = 0, 1, 2
_CHECK_US = DIVERGENCE_CHECK_US
# ivec rows: schedule offset and rows (one per exchange), setpoint-table offset, components offset and count,
# state-record offset, tick-record offset, physics steps per exchange, delay-line offset and rows, noise-block
# offset and rows, wind-block offset and rows, compute delay (exchanges)
(_IV_SCHED, _IV_NX, _IV_SP, _IV_COMP, _IV_NCOMP, _IV_STATE, _IV_TICK, _IV_N, _IV_HIST, _IV_NHIST, _IV_NOISE,
 _IV_NNOISE, _IV_WIND, _IV_NWIND, _IV_DELAY) = range(15)
_IV_SIZE = 15


# divergence rows: the limit (m; NaN: no check), then the kernel's distance at release and at the stop
_DV_LIMIT, _DV_START, _DV_STOP = 0, 1, 2


@register_jitable
def off_reference(x, sp):
    """The divergence check's distance: state ``x``'s position from setpoint row ``sp``'s (m); NaN if any
    component of the state is NaN or infinite."""
    for j in range(12):
        if not math.isfinite(x[j]):
            return math.nan
    dx = x[0] - sp[0]
    dy = x[1] - sp[1]
    dz = x[2] - sp[2]
    return math.sqrt(dx * dx + dy * dy + dz * dz)


@register_jitable
def _fly_vehicle(v, ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, div, ivec, sched, sptab, comps,
                 states_out, dinj_out, ticks_u, ticks_z, tick_rows, status, record):
    """Vehicle ``v``'s whole flight: at every exchange the divergence check (every 10 ms of case time), the
    cascade's tick where the schedule has one (on the world's measurement), the world's exchange."""
    so = ivec[v, _IV_SCHED]
    nx = ivec[v, _IV_NX] - 1
    spo = ivec[v, _IV_SP]
    table = comps[ivec[v, _IV_COMP]: ivec[v, _IV_COMP] + ivec[v, _IV_NCOMP]]
    sto = ivec[v, _IV_STATE]
    to = ivec[v, _IV_TICK]
    n = ivec[v, _IV_N]
    hist = hist_all[ivec[v, _IV_HIST]: ivec[v, _IV_HIST] + ivec[v, _IV_NHIST]]
    noise = noise_all[ivec[v, _IV_NOISE]: ivec[v, _IV_NOISE] + ivec[v, _IV_NNOISE]]
    wind = wind_all[ivec[v, _IV_WIND]: ivec[v, _IV_WIND] + ivec[v, _IV_NWIND]]
    check = not math.isnan(div[v, _DV_LIMIT])
    check_us = 0
    status[v, 0] = OK
    s = s_all[v]
    p = par[v]
    w = ws[v]
    iv = wiv[v]
    d = np.zeros((2 * n + 1, 6))
    fifo = np.zeros((max(ivec[v, _IV_DELAY], 1), 4))
    scratch = np.empty((n, 12))
    no_env = np.zeros((0, 6))
    meas = np.empty(12)
    c1 = c2 = c3 = c4 = 0.0
    ti = 0
    for e in range(nx + 1):
        t_us = sched[so + e, 0]
        flags = sched[so + e, 1]
        if check and t_us >= check_us:
            check_us = t_us + _CHECK_US
            error = off_reference(w[wk.S_X: wk.S_X + 12], sptab[spo + e])
            if e == 0:  # the first check is at release: the limit counts from there (a step starts far off)
                div[v, _DV_START] = error
            if math.isnan(error) or error > div[v, _DV_LIMIT] + div[v, _DV_START]:
                status[v, 0] = NOT_FINITE if math.isnan(error) else TOO_FAR
                status[v, 1] = t_us
                div[v, _DV_STOP] = error
                return
        if flags != 0:  # the cascade ticks (t_us has reached its next tick)
            # Measurement from the world's measurement (plant layout): pos, vel, att, rates
            m0 = wk.S_MEAS
            meas[0] = w[m0]
            meas[1] = w[m0 + 1]
            meas[2] = w[m0 + 2]
            meas[3] = w[m0 + 6]
            meas[4] = w[m0 + 7]
            meas[5] = w[m0 + 8]
            meas[6] = w[m0 + 3]
            meas[7] = w[m0 + 4]
            meas[8] = w[m0 + 5]
            meas[9] = w[m0 + 9]
            meas[10] = w[m0 + 10]
            meas[11] = w[m0 + 11]
            c1, c2, c3, c4 = kernel.tick(s, p, flags, 0.0, 0.0, 0.0, meas, sptab[spo + e])
            if record:
                for j in range(4):
                    ticks_u[to + ti, j] = s[kernel.S_U_CLIP + j]
                for j in range(18):
                    ticks_z[to + ti, j] = s[kernel.S_Z1 + j]
                tick_rows[to + ti] = e
            ti += 1
        if e == nx:
            break
        rows = sto + e * n
        if record:
            world_step.step(w, wp[v], iv, (c1, c2, c3, c4), fifo, table, d, wind, hist, noise,
                            dinj_out[rows: rows + n], states_out[rows: rows + n])
        else:
            world_step.step(w, wp[v], iv, (c1, c2, c3, c4), fifo, table, d, wind, hist, noise, no_env, scratch)
    if record:
        rows = sto + nx * n
        for j in range(12):
            states_out[rows, j] = w[wk.S_X + j]
        for j in range(6):
            dinj_out[rows, j] = d[2 * n, j]  # the last exchange's end (zero if it was quiet)


def _fly_all(ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, div, ivec, sched, sptab, comps,
             states_out, dinj_out, ticks_u, ticks_z, tick_rows, status, record):
    for v in range(s_all.shape[0]):
        _fly_vehicle(v, ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, div, ivec, sched, sptab,
                     comps, states_out, dinj_out, ticks_u, ticks_z, tick_rows, status, record)


def _fly_all_prange(a_ws, a_wp, a_wiv, a_hist, a_noise, a_wind, a_s, a_par, a_div, a_ivec, a_sched, a_sptab,
                    a_comps, a_states, a_dinj, a_ticks_u, a_ticks_z, a_tick_rows, a_status, a_record):
    for v in numba.prange(a_s.shape[0]):
        _fly_vehicle(v, a_ws, a_wp, a_wiv, a_hist, a_noise, a_wind, a_s, a_par, a_div, a_ivec, a_sched,
                     a_sptab, a_comps, a_states, a_dinj, a_ticks_u, a_ticks_z, a_tick_rows, a_status, a_record)


KERNELS = {
    False: numba.njit(cache=True)(_fly_all),
    True: numba.njit(cache=True, parallel=True)(_fly_all_prange),
}


# ---- preparation in Python -------------------------------------------------------------------------------
def supported(book: CaseBook, run: BatchRun) -> str | None:
    """Why the closed loop cannot fly ``run`` (``None`` if it can)."""
    return _Prep(book).reason(run)


def _key(path: str | Path | None, overrides: Mapping[str, Any] | None) -> str:
    return json.dumps([None if path is None else str(path), overrides or {}], sort_keys=True, default=repr)


#: loop schedules and setpoint tables of this process, by value (a campaign's executor calls ``fly_batch`` once
#: per chunk of runs of one case: these are built once, not per chunk); bounded, oldest dropped first
_SCHEDULES: dict[tuple[int, ...], np.ndarray] = {}
_SETPOINTS: dict[tuple[Any, ...], np.ndarray] = {}
_CACHE_MAX = 64


@dataclass(frozen=True)
class _Prepared:
    """A run's world as the kernel starts it (read-only arrays): a function of the world, its seed, the plant's
    configuration and the case only."""

    measurement: Measurement
    ws: np.ndarray
    wp: np.ndarray
    wiv: np.ndarray
    hist: np.ndarray
    noise: np.ndarray | None  # None: sensors that draw nothing (the shared quiet rows)
    wind: np.ndarray
    components: np.ndarray
    n_exchanges: int
    period_us: int
    n_steps: int
    step_us: int
    compute_delay_exchanges: int


#: prepared worlds of this process (about 1.3 MB each for a 10 s case with noise and turbulence), oldest dropped
#: first: a tune's worker keeps the worlds of its trials' runs (common random numbers) from trial to trial
_PREPARED: dict[tuple[str, str, str], _Prepared] = {}
_PREPARED_MAX = 256


def _remember(cache: dict[Any, np.ndarray], key: Any, value: np.ndarray) -> np.ndarray:
    if len(cache) >= _CACHE_MAX:
        del cache[next(iter(cache))]
    value.flags.writeable = False
    cache[key] = value
    return value


class _Prep:
    """Configurations and cases (once per distinct value in one call), schedules and setpoint tables (per
    process)."""

    def __init__(self, book: CaseBook) -> None:
        self.book = book
        self._fc: dict[str, FcConfig] = {}
        self._sim: dict[str, SimConfig] = {}
        self._case: dict[str, Case] = {}
        self._world: dict[str, WorldConfig] = {}
        self._sched = _SCHEDULES
        self._sp = _SETPOINTS

    def world(self, run: BatchRun) -> WorldConfig:
        """The run's world: ``run.world`` with the run's seed and the scenario's ``world`` overrides."""
        overrides = (run.scenario_overrides or {}).get("world")
        if isinstance(run.world, WorldConfig) and run.seed is None and not overrides:
            return run.world
        key = _key(repr(run.world) if isinstance(run.world, WorldConfig) else run.world, {"seed": run.seed,
                                                                                          "world": overrides})
        got = self._world.get(key)
        if got is None:
            got = self._world[key] = resolve_world(run.world, overrides=overrides, seed=run.seed)
        return got

    def configs(self, run: BatchRun) -> tuple[Case, FcConfig, SimConfig]:
        """The case (with the scenario overrides) and the two configurations of the run."""
        book = self.book
        case = book.cases[run.name]  # KeyError: an unknown case
        scenario = {k: v for k, v in (run.scenario_overrides or {}).items() if k != "world"}  # world: world()
        if scenario:
            key = _key(run.name, scenario)
            got = self._case.get(key)
            if got is None:
                got = self._case[key] = validate(_CASE, merge(_CASE.dump_python(case), scenario),
                                                 source="scenario overrides")
            case = got
            if case.gains != book.cases[run.name].gains:  # the case's gain set is overridden too: the book must know it
                book = dataclasses.replace(book, cases={**book.cases, run.name: case})
        overrides = book.controller_overrides(run.name, controller=run.controller)
        if run.fc_overrides:
            overrides = merge(overrides, dict(run.fc_overrides))
        key = _key(run.fc_config, overrides)
        fcc = self._fc.get(key)
        if fcc is None:
            fcc = self._fc[key] = load_fc_config(run.fc_config, overrides=overrides)
        sim_overrides = dict(run.sim_overrides) if run.sim_overrides else None
        key = _key(run.sim_config, sim_overrides)
        simc = self._sim.get(key)
        if simc is None:
            simc = self._sim[key] = load_sim_config(run.sim_config, overrides=sim_overrides)
        return case, fcc, simc

    def reason(self, run: BatchRun) -> str | None:
        _, fcc, simc = self.configs(run)
        if simc.physics.integrator != "rk4":
            return f"sim.physics.integrator = {simc.physics.integrator!r}: the world pipeline integrates with rk4 only"
        world = self.world(run)
        fc_units = sorted({w.unit for w in fl.windows_at(world.faults, fl.FC)})
        if fc_units:
            return (f"world.faults of {', '.join(fc_units)}: fc's own failures (its battery, its links) fly only "
                    "through the stack (--through sitl)")
        rotors = world.rotors.enabled
        if rotors != (fcc.allocation.rotor_count != 0):
            return (f"world.rotors.enabled = {rotors} but fc's allocation.rotor_count (CA_ROTOR_COUNT) = "
                    f"{fcc.allocation.rotor_count}: a world with rotors needs 4, one with virtual inputs 0")
        return None

    def prepared(self, run: BatchRun, case: Case, simc: SimConfig) -> _Prepared:
        """The run's world before it flies (its arrays, its noise and wind drawn), once per (world, seed, plant
        configuration, case) in this process: runs that differ only in fc's configuration (a tune's candidates on
        common random numbers) share it."""
        world_config = self.world(run)
        key = (repr(world_config), repr(simc), repr(case))  # by value: a book may give a case name other contents
        got = _PREPARED.get(key)
        if got is None:
            world = World(params=simc.vehicle, world=world_config, initial_state=case.initial_state,
                          disturbance=dist.Disturbance(case.disturbance), physics_hz=simc.physics.rate_hz,
                          exchange_hz=simc.link.exchange_hz)
            n_exchanges = round(case.duration_s * 1e6 / world.period_us)
            arrays = (world.arena[wk.F_S:wk.F_S + wk.S_SIZE].copy(), world.arena[wk.F_P:wk.F_P + wk.P_SIZE].copy(),
                      world.int_state.copy(), world.delay_line.copy())
            got = _Prepared(measurement=Measurement.from_state(world.measurement), ws=arrays[0], wp=arrays[1],
                            wiv=arrays[2], hist=arrays[3], noise=_noise_rows(world, n_exchanges + 2),
                            wind=_wind_rows(world, n_exchanges * world.n_steps + 1),
                            components=world.disturbance.table.copy(), n_exchanges=n_exchanges,
                            period_us=world.period_us, n_steps=world.n_steps, step_us=world.step_us,
                            compute_delay_exchanges=world.world.compute_delay_exchanges)
            for a in (got.ws, got.wp, got.wiv, got.hist, got.noise, got.wind, got.components):
                if a is not None:
                    a.flags.writeable = False
            if len(_PREPARED) >= _PREPARED_MAX:
                del _PREPARED[next(iter(_PREPARED))]
            _PREPARED[key] = got
        return got

    def schedule(self, period_us: int, rates: tuple[int, int, int], n_exchanges: int) -> np.ndarray:
        """Rows (t_us, flags), one per exchange: the cascade ticks where ``t_us`` has reached
        ``Cascade.next_tick_us()`` and runs the loops its dividers say are due (flags 0: no tick). State never
        enters it."""
        key = (period_us, *rates, n_exchanges)
        rows = self._sched.get(key)
        if rows is not None:
            return rows
        pos, att, obs = (Divider(r) for r in rates)
        out = []
        nxt = 0
        for k in range(n_exchanges + 1):
            t_us = k * period_us
            flags = 0
            if t_us >= nxt:
                flags = ((kernel.POS_DUE if pos.due(t_us) else 0) | (kernel.ATT_DUE if att.due(t_us) else 0)
                         | (kernel.OBS_DUE if obs.due(t_us) else 0))
                nxt = min(pos.next_us, att.next_us, obs.next_us)  # type: ignore[type-var]
            out.append((t_us, flags))
        return _remember(self._sched, key, np.array(out, dtype=np.int64))

    def setpoints(self, sched_key: tuple[int, ...], sched: np.ndarray, trajectory: Any) -> np.ndarray:
        key = (sched_key, trajectory)
        table = self._sp.get(key)
        if table is None:
            table = np.empty((sched.shape[0], 11))  # every exchange: the divergence check reads it without a tick
            for i, t_us in enumerate(sched[:, 0].tolist()):
                sp = trajectory(t_us * 1e-6)
                table[i] = (*sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps)
            table = _remember(self._sp, key, table)
        return table


_CASE = TypeAdapter(Case)


class _Batch:
    """The arrays of one kernel call."""

    def __init__(self, prep: _Prep, runs: Sequence[BatchRun], record: bool) -> None:
        n = len(runs)
        self.runs = runs
        self.s = np.zeros((n, kernel.S_SIZE))
        self.par = np.zeros((n, kernel.P_SIZE))
        self.ws = np.zeros((n, wk.S_SIZE))
        self.wp = np.zeros((n, wk.P_SIZE))
        self.wiv = np.zeros((n, wk.I_SIZE), dtype=np.int64)
        self.div = np.full((n, 3), math.nan)
        self.ivec = np.zeros((n, _IV_SIZE), dtype=np.int64)
        self.bounds: list[tuple[float, ...]] = []
        self.step_us: list[int] = []
        self.references: list[Any] = []  # each run's trajectory.reference_at (the trace's reference per row)
        scheds: list[np.ndarray] = []
        sched_at: dict[int, int] = {}
        tables: list[np.ndarray] = []
        table_at: dict[int, int] = {}
        comps: list[np.ndarray] = []
        n_comps = 0
        hists: list[np.ndarray] = []
        noises: list[np.ndarray] = []
        winds: list[np.ndarray] = []
        n_sched = n_sp = n_states = n_ticks = n_hist = n_noise = n_wind = quiet_rows = 0
        for v, run in enumerate(runs):
            case, fcc, simc = prep.configs(run)
            world = prep.prepared(run, case, simc)
            n_exchanges = world.n_exchanges
            rates = (fcc.rates.position_hz, fcc.rates.attitude_hz, fcc.rates.observer_hz)
            key = (world.period_us, *rates, n_exchanges)
            sched = prep.schedule(world.period_us, rates, n_exchanges)
            if id(sched) not in sched_at:
                sched_at[id(sched)] = n_sched
                scheds.append(sched)
                n_sched += sched.shape[0]
            table = prep.setpoints(key, sched, case.trajectory)
            self.references.append(case.trajectory.reference_at)
            if id(table) not in table_at:
                table_at[id(table)] = n_sp
                tables.append(table)
                n_sp += table.shape[0]
            cascade = Cascade(fcc)
            cascade.reset(world.measurement)  # what update() does at the first tick
            self.s[v] = cascade.arrays[:kernel.S_SIZE]
            self.par[v] = cascade.arrays[kernel.S_SIZE:kernel.S_SIZE + kernel.P_SIZE]
            self.ws[v] = world.ws
            self.wp[v] = world.wp
            self.wiv[v] = world.wiv
            hist = world.hist
            noise = world.noise  # None: no randomness, the shared quiet rows below
            wind = world.wind
            components = world.components
            if run.divergence_m is not None:
                self.div[v, _DV_LIMIT] = run.divergence_m
            n_rows = n_exchanges * world.n_steps + 1
            self.ivec[v] = (sched_at[id(sched)], sched.shape[0], table_at[id(table)], n_comps, components.shape[0],
                            n_states, n_ticks, world.n_steps, n_hist, hist.shape[0], -1 if noise is None else n_noise,
                            n_exchanges + 2 if noise is None else noise.shape[0], n_wind, wind.shape[0],
                            world.compute_delay_exchanges)
            self.bounds.append(simc.vehicle.input_bounds)
            self.step_us.append(world.step_us)
            comps.append(components)
            n_comps += components.shape[0]
            hists.append(hist)
            if noise is None:
                quiet_rows = max(quiet_rows, n_exchanges + 2)
            else:
                noises.append(noise)
                n_noise += noise.shape[0]
            winds.append(wind)
            n_states += n_rows
            n_ticks += int(np.count_nonzero(sched[:, 1]))
            n_hist += hist.shape[0]
            n_wind += wind.shape[0]
        self.sched = np.concatenate(scheds) if scheds else np.zeros((0, 2), dtype=np.int64)
        self.sptab = np.concatenate(tables) if tables else np.zeros((0, 11))
        self.comps = np.concatenate(comps) if comps else np.zeros((0, dist.C_SIZE))
        self.hist = np.concatenate(hists) if hists else np.zeros((0, 12))
        quiet = np.zeros((quiet_rows, NOISE_ROW))
        quiet[:, NOISE_ROW - 1] = 1.0  # as Noise without randomness: never below a dropout probability
        self.ivec[self.ivec[:, _IV_NOISE] < 0, _IV_NOISE] = n_noise
        self.noise = np.concatenate([*noises, quiet])
        self.wind = np.concatenate(winds) if winds else np.zeros((0, 3))
        rows = n_states if record else 0
        ticks = n_ticks if record else 0
        self.states = np.empty((rows, 12))
        self.dinj = np.empty((rows, 6))
        self.ticks_u = np.empty((ticks, 4))
        self.ticks_z = np.empty((ticks, 18))
        self.tick_rows = np.empty(ticks, dtype=np.int64)
        self.status = np.zeros((n, 2), dtype=np.int64)
        self.record = record

    def run(self, parallel: bool) -> None:
        KERNELS[parallel](self.ws, self.wp, self.wiv, self.hist, self.noise, self.wind, self.s, self.par,
                           self.div, self.ivec, self.sched, self.sptab, self.comps, self.states, self.dinj,
                           self.ticks_u, self.ticks_z, self.tick_rows, self.status, self.record)

    @property
    def xf(self) -> np.ndarray:
        return self.ws[:, wk.S_X:wk.S_X + 12].copy()

    def outcome(self, v: int) -> Trace | DivergedError | None:
        """Run ``v``'s trace (``None`` if not recording) or the DivergedError that stopped it."""
        status, t_us = self.status[v].tolist()
        if status == NOT_FINITE:
            return DivergedError(t_us * 1e-6, "state not finite")
        if status == TOO_FAR:
            limit, start, error = self.div[v].tolist()
            return DivergedError(t_us * 1e-6, f"position {error:.3g} m off the reference (limit "
                                 f"{limit:g} m + {start:.3g} m at release)")
        return self.trace(v) if self.record else None

    def trace(self, v: int) -> Trace:
        iv = self.ivec[v]
        so, nx1, spo, sto, to = (int(iv[i]) for i in (_IV_SCHED, _IV_NX, _IV_SP, _IV_STATE, _IV_TICK))
        n_rows = (nx1 - 1) * int(iv[_IV_N]) + 1
        nt = int(np.count_nonzero(self.sched[so:so + nx1, 1]))
        rows = self.tick_rows[to:to + nt]
        sp = self.sptab[spo + rows]
        return trace_from_ticks(
            self.states[sto:sto + n_rows],
            t_s=np.arange(n_rows) * (self.step_us[v] * 1e-6),
            tick_us=self.sched[so + rows, 0].astype(float),
            u_clip=self.ticks_u[to:to + nt],
            ref_pos=sp[:, 0:3],
            ref_yaw=sp[:, 9],
            eso=np.ascontiguousarray(self.ticks_z[to:to + nt].reshape(nt, 3, 6).transpose(0, 2, 1)),
            d_inj=self.dinj[sto:sto + n_rows],
            bounds=self.bounds[v],
            reference=self.references[v],
        )


def _noise_rows(world: World, rows: int) -> np.ndarray | None:
    """The sensor noise rows the world would take (block after block from its generator), at least ``rows``;
    ``None`` if its sensors draw nothing."""
    noise = world.noise
    if not noise.random:
        return None
    blocks = [noise.block.copy()]
    while sum(b.shape[0] for b in blocks) < rows:
        noise.refill()
        blocks.append(noise.block.copy())
    return np.concatenate(blocks)


def _wind_rows(world: World, rows: int) -> np.ndarray:
    """The wind at every step instant the world would see (its blocks, in order), at least ``rows`` (+ one
    exchange); still air or a steady wind: the world's one short block, which the kernel holds in place."""
    block = world.wind_block
    if not world.wind.turbulent:
        return block.copy()
    blocks = [block.copy()]
    while sum(b.shape[0] for b in blocks) < rows + world.n_steps + 1:
        blocks.append(world.wind.samples(4096))
    return np.concatenate(blocks)


# ---- the interface ---------------------------------------------------------------------------------------
Outcome = Trace | DivergedError | None


def fly_batch(book: CaseBook, runs: Sequence[BatchRun], *, record: bool = True, parallel: bool = False,
              chunk: int = 64) -> list[Outcome]:
    """Fly every run; per run its ``Trace`` (``None`` if not recording) or the ``DivergedError`` that stopped it
    early, in the order of ``runs``.

    ``parallel`` advances the vehicles of a chunk on numba threads (prange) instead of one after another (leave
    it off inside a process pool). Runs go to the kernel ``chunk`` at a time (memory: about 1.6 MB per 10 s of
    recorded flight). Before anything flies, a run that cannot be flown raises ``UnsupportedRunError``
    (``supported`` says why), a run naming an unknown case or controller ``KeyError``, a bad override
    ``ConfigError``."""
    outcomes, _ = _fly(book, runs, record=record, parallel=parallel, chunk=chunk)
    return outcomes


def final_states(book: CaseBook, runs: Sequence[BatchRun], *, parallel: bool = False,
                 chunk: int = 256) -> np.ndarray:
    """The state (n, 12) after each run's last physics step (or where a divergence check stopped it), recording
    nothing on the way."""
    _, xf = _fly(book, runs, record=False, parallel=parallel, chunk=chunk)
    return xf


def _fly(book: CaseBook, runs: Sequence[BatchRun], *, record: bool, parallel: bool,
         chunk: int) -> tuple[list[Outcome], np.ndarray]:
    if chunk < 1:
        raise ValueError(f"chunk = {chunk}: must be >= 1")
    prep = _Prep(book)
    for v, run in enumerate(runs):  # refuse before anything flies
        why = prep.reason(run)
        if why is not None:
            raise UnsupportedRunError(f"run {v} ({run.name}, {run.controller}): {why}")
    outcomes: list[Outcome] = []
    finals = []
    for start in range(0, len(runs), chunk):
        part = runs[start:start + chunk]
        batch = _Batch(prep, part, record)
        batch.run(parallel)
        finals.append(batch.xf)
        outcomes.extend(batch.outcome(v) for v in range(len(part)))
    return outcomes, (np.concatenate(finals) if finals else np.zeros((0, 12)))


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
    takes it (``gcs_scripts.experiments.logs``), rather than the tick's setpoint held between ticks: the metrics then
    hold
    the true state to the trajectory at the same instant (held, the helix's reference lags half the rows by one
    physics step: 3 mm at 3 m/s)."""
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


def warm_up(parallel: bool = False) -> None:
    """Load the compiled batch kernel (the threaded one if ``parallel``) from numba's cache, or compile it, by
    flying :func:`probe`'s short runs through it: a pool worker's first flight is then not slow. The cache holds
    today's code: ``sitl_common.jit.refresh_cache`` drops it whenever a kernel source changed."""
    probe(KERNELS[parallel])


_PROBE_CASES = {
    "_probe": {
        "duration_s": 0.024, "gains": "case_II", "initial_position_m": [0.0, 1.0, 0.5],
        "trajectory": {"kind": "helix", "radius_m": 1.0, "omega_radps": 3.0, "climb_mps": 1.0},
        "disturbance": [
            {"kind": "pulse", "channel": "z", "start_s": 0.0, "end_s": 0.005, "amplitude": 1.5},
            {"kind": "half_sine", "channel": "yaw", "start_s": 0.001, "end_s": 0.009, "amplitude": 2.0},
            {"kind": "one_minus_cosine", "channel": "x", "start_s": 0.0021, "end_s": 0.011, "amplitude": -1.0},
            {"kind": "sinusoid", "channel": "roll", "start_s": 0.0, "end_s": 0.02, "amplitude": 0.7,
             "frequency_hz": 40.0, "phase_rad": 0.3},
        ],
    },
    # far above its hold point: the position loop demands more than gravity downwards (u1z < 0)
    "_probe_down": {"duration_s": 0.012, "gains": "case_I", "initial_position_m": [0.0, 0.0, 50.0],
                    "trajectory": {"kind": "hold", "position_m": [1.0, -1.0, 0.0], "yaw_deg": 30.0}},
}
# every world model on, each taking its less common branch somewhere in the probe
_PROBE_WORLD = {
    "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.01], "bias": [0.01, 0.0, 0.0],
                             "bias_walk_sigma": [0.01, 0.01, 0.01]},
                "rates": {"noise_sigma": [0.02, 0.02, 0.02]}, "delay_steps": 2, "dropout_prob": 0.3},
    "actuators": {"tau_s": [0.02, 0.0, 0.01, 0.01], "rate_limit_per_s": [5.0, 100.0, 100.0, 100.0]},
    "wind": {"mean_mps": [5.0, 1.0, 0.0], "turbulence": "light"},
    "aero": {"rotor_drag_xy_kgps": 0.1},
    "mismatch": {"mass_scale": 1.1, "inertia_scale": 0.9},
    "compute_delay_exchanges": 2,
}


def probe(fn: Any) -> list[Any]:
    """Short flights with every world model and disturbance shape, a position loop at 250 Hz, a downward demand,
    a divergence check and the rotor-level vehicle with a rotor fault (with the trajectory's feed-forward and the
    hover thrust estimator), recorded, through ``fn`` (one of :data:`KERNELS`, or its ``py_func``); returns the
    recorded arrays as lists."""
    from gcs_scripts.experiments.cases import load_cases

    book = load_cases(overrides={"cases": _PROBE_CASES})
    world = load_world("ideal", overrides=_PROBE_WORLD)
    rotors = load_world("ideal", overrides={**_PROBE_WORLD, "rotors": {"enabled": True, "fault": {
        "rotor": 1, "loss": 0.5, "at_s": 0.004}}})  # the rotor-level vehicle, a rotor failing mid-probe
    runs = [BatchRun("_probe", "pd_eso", fc_overrides={"rates": {"position_hz": 250}}, world=world,
                     divergence_m=100.0),
            BatchRun("_probe_down", "pd_eso", fc_overrides={"attitude": {"feedforward": True}}, world=world),
            BatchRun("_probe", "pd_eso", fc_overrides={  # the trajectory's feed-forward, the hover thrust estimator
                "allocation": {"rotor_count": 4}, "hover_thrust": {"enabled": True},
                "attitude": {"feedforward": True, "feedforward_source": "reference", "feedforward_acceleration": True}},
                world=rotors)]
    b = _Batch(_Prep(book), runs, True)
    fn(b.ws, b.wp, b.wiv, b.hist, b.noise, b.wind, b.s, b.par, b.div, b.ivec, b.sched, b.sptab, b.comps,
       b.states, b.dinj, b.ticks_u, b.ticks_z, b.tick_rows, b.status, True)
    return [a.tolist() for a in (b.ws, b.wiv, b.hist, b.s, b.states, b.dinj, b.ticks_u, b.ticks_z, b.tick_rows,
                                 b.status)]
