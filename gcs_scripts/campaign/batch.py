"""The batch engine: many in-process flights advanced in one compiled call (numba), equal to ``run_case``'s.

``fly_batch(book, runs)`` flies each ``BatchRun`` (the keyword arguments of one
``gcs_scripts.inprocess.run_case`` call) and returns, per run, what that call returns or raises: the same
``Trace`` (the state at every physics step bit for bit, and so every trace array and every metric;
tests/unit/test_batch.py holds it against ``run_case`` on every paper case with both controllers, a
mass/inertia mismatch, every disturbance shape, changed gusts, other loop and physics rates and observer
settings, every named world and one with every world model on), or the same ``DivergedError`` (same instant,
same text) when the divergence limit stops it early.

What is compiled, and from where (one source of the equations):

- the controller tick is ``fc.control.kernel.tick`` (the cascade's own compiled tick over ``position``,
  ``attitude`` and ``estimation.eso``), fed the parameter and state arrays a real ``Cascade`` builds
  (``configure`` and ``reset``), so gains, limits, observer settings and rates are the configuration's;
- the plant and its world are ``simlink.world.kernel.exchange`` (the world pipeline's own compiled exchange:
  actuator lag and rate limit, tanh, mismatch, disturbance + wind drag, RK4 over
  ``simlink.plant.derivative_kernel``, the sensors' delay line, contact, ``measure_core``), fed the parameter
  and state arrays a real ``World`` builds; the compute-delay queue of ``World.exchange`` runs in the kernel;
- disturbances are ``simlink.disturbance``'s shape functions (``pulse_value`` ...), compiled, sampled at every
  RK4 stage time of each exchange exactly as ``World`` samples them.

What is precomputed in Python: per run, the world's sensor noise and wind blocks, drawn from the World's own
generators by its own ``Noise`` and ``Wind`` in the blocks it would draw (only for worlds that draw: ideal
sensors share one quiet block, still or steady air one short wind block); once per distinct value, the
configurations and cases, the loop schedule (at which exchanges the cascade ticks and which loops are due:
``fc.scheduler.Divider`` driven as the runner drives it) per (exchange period, loop rates, duration), and the
setpoints per (schedule, trajectory), from the trajectory objects themselves (setpoints are a function of case
time only). Vehicles in one call may differ in every gain, rate, vehicle parameter, world, case, trajectory and
disturbance.

Recording: with ``record=True`` the kernel writes the state and the injected disturbance at every physics step
(the metrics read them at that rate) and the clipped command and the observer states per tick: everything
``Trace`` holds, assembled by ``inprocess.trace_from_ticks`` as the runner does. With ``record=False`` it keeps
nothing but the last state (``final_states``).

The divergence check (``divergence_m``) runs compiled at ``run_case``'s instants; where its float arithmetic
could decide otherwise than ``math.fsum`` / ``math.dist`` (a distance within 1e-12 of the limit, infinities of
both signs, values near overflow) the run is flown again by ``run_case``, whose outcome it then is.

Not supported, as in ``run_case``: the Euler integrator (``sim.physics.integrator: euler``; the world pipeline
integrates with RK4): ``UnsupportedRunError`` before anything flies, naming the run (``supported`` says why).
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Mapping, Sequence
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
from gcs_scripts.cases import Case, CaseBook
from gcs_scripts.inprocess import DIVERGENCE_CHECK_US, DivergedError, resolve_world, run_case, trace_from_ticks
from gcs_scripts.trace import Trace
from simlink import disturbance as dist
from simlink.config import SimConfig
from simlink.config import load_config as load_sim_config
from simlink.world import kernel as wk
from simlink.world.config import WorldConfig, load_world
from simlink.world.pipeline import World
from simlink.world.sensors import ROW as NOISE_ROW
from sitl_common.config import merge, validate

__all__ = ["BatchRun", "UnsupportedRunError", "final_states", "fly_batch", "supported"]


@dataclass(frozen=True)
class BatchRun:
    """One flight: exactly the keyword arguments of one ``run_case`` call (``run_case(book, **run.kwargs())``):
    the case ``name`` and ``controller`` of the book, the configuration files, the overrides laid over the
    controller's configuration, the plant's and the case's own fields (its ``world`` key: the world's), the world,
    the run's seed (the world's seed: its noise, wind and dropouts) and the divergence limit."""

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
        """The keyword arguments of the equivalent ``run_case(book, **run.kwargs())`` (shallow, unlike
        ``dataclasses.asdict``: configuration objects stay objects)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class UnsupportedRunError(ValueError):
    """A run the batch engine cannot fly exactly as ``run_case`` would (today: what ``run_case`` refuses too)."""


# ---- compiled part ---------------------------------------------------------------------------------------
for _fn in (dist.pulse_value, dist.half_sine_value, dist.one_minus_cosine_value, dist.sinusoid_value):
    register_jitable(_fn)  # plain Python when called from Python; compiled into the batch kernels

# comps rows: shape index (dist.SHAPES), channel index, start_s, end_s, amplitude, frequency_hz, phase_rad
_C_SHAPE, _C_CHANNEL, _C_START, _C_END, _C_AMP, _C_FREQ, _C_PHASE = range(7)
# plant rows: step h_s, the end of the last disturbance window (-inf if none), the divergence threshold (limit +
# distance at release; NaN: no check)
_PL_H, _PL_UNTIL, _PL_THRESHOLD = 0, 1, 2
_PL_SIZE = 3
# status rows: outcome, case time (us) and tick of the stop
OK, NOT_FINITE, TOO_FAR, UNDECIDED = 0, 1, 2, 3  # UNDECIDED: too close to call here; run_case decides
_CHECK_US = DIVERGENCE_CHECK_US
_CLOSE = 1e-12  # relative: math.dist and a sqrt of squares agree far closer than this
# ivec rows: schedule offset and rows (one per exchange), setpoint-table offset, components offset and count,
# state-record offset, tick-record offset, physics steps per exchange, delay-line offset and rows, noise-block
# offset and rows, wind-block offset and rows, compute delay (exchanges)
(_IV_SCHED, _IV_NX, _IV_SP, _IV_COMP, _IV_NCOMP, _IV_STATE, _IV_TICK, _IV_N, _IV_HIST, _IV_NHIST, _IV_NOISE,
 _IV_NNOISE, _IV_WIND, _IV_NWIND, _IV_DELAY) = range(15)
_IV_SIZE = 15


@register_jitable
def _disturbance_at(t_s, comps, c0, nc, until_s, row):
    """``simlink.disturbance.Disturbance(t_s)`` of the components ``comps[c0:c0 + nc]`` into ``row`` (6)."""
    for ch in range(6):
        row[ch] = 0.0
    if t_s >= until_s:
        return
    for c in range(c0, c0 + nc):
        start = comps[c, _C_START]
        end = comps[c, _C_END]
        if start <= t_s < end:
            shape = int(comps[c, _C_SHAPE])
            amp = comps[c, _C_AMP]
            freq = comps[c, _C_FREQ]
            phase = comps[c, _C_PHASE]
            if shape == 0:
                v = dist.pulse_value(t_s, start, end, amp, freq, phase)
            elif shape == 1:
                v = dist.half_sine_value(t_s, start, end, amp, freq, phase)
            elif shape == 2:
                v = dist.one_minus_cosine_value(t_s, start, end, amp, freq, phase)
            else:
                v = dist.sinusoid_value(t_s, start, end, amp, freq, phase)
            row[int(comps[c, _C_CHANNEL])] += v


@register_jitable
def _diverged(x, sp, threshold):
    """``inprocess.fly``'s divergence check on state ``x`` and setpoint row ``sp``: OK, NOT_FINITE, TOO_FAR, or
    UNDECIDED where math.fsum / math.dist could decide otherwise (both infinities, near overflow, a distance
    within rounding of the threshold)."""
    pos_inf = neg_inf = nan = big = False
    for j in range(12):
        xj = x[j]
        if math.isnan(xj):
            nan = True
        elif xj == math.inf:
            pos_inf = True
        elif xj == -math.inf:
            neg_inf = True
        elif abs(xj) > 1e300:
            big = True
    if pos_inf and neg_inf:
        return UNDECIDED  # math.fsum raises
    if nan or pos_inf or neg_inf:
        return NOT_FINITE
    if big:
        return UNDECIDED  # math.fsum may overflow
    dx = x[0] - sp[0]
    dy = x[1] - sp[1]
    dz = x[2] - sp[2]
    error = math.sqrt(dx * dx + dy * dy + dz * dz)
    if abs(error - threshold) <= _CLOSE * threshold:
        return UNDECIDED
    return TOO_FAR if error > threshold else OK


@register_jitable
def _fly_vehicle(v, ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, plant, ivec, sched, sptab, comps,
                 states_out, dinj_out, ticks_u, ticks_z, tick_rows, status, record):
    """Vehicle ``v``'s whole flight: ``inprocess.fly`` with ``Cascade.update`` and ``World.exchange``."""
    so = ivec[v, _IV_SCHED]
    nx = ivec[v, _IV_NX] - 1
    spo = ivec[v, _IV_SP]
    c0 = ivec[v, _IV_COMP]
    nc = ivec[v, _IV_NCOMP]
    sto = ivec[v, _IV_STATE]
    to = ivec[v, _IV_TICK]
    n = ivec[v, _IV_N]
    hist = hist_all[ivec[v, _IV_HIST]: ivec[v, _IV_HIST] + ivec[v, _IV_NHIST]]
    noise = noise_all[ivec[v, _IV_NOISE]: ivec[v, _IV_NOISE] + ivec[v, _IV_NNOISE]]
    wind = wind_all[ivec[v, _IV_WIND]: ivec[v, _IV_WIND] + ivec[v, _IV_NWIND]]
    delay = ivec[v, _IV_DELAY]
    pl = plant[v]
    h = pl[_PL_H]
    until_s = pl[_PL_UNTIL]
    threshold = pl[_PL_THRESHOLD]
    check = not math.isnan(threshold)
    check_us = 0
    status[v, 0] = OK
    half = 0.5 * h
    s = s_all[v]
    p = par[v]
    w = ws[v]
    d = np.zeros((2 * n + 1, 6))
    scratch = np.empty((n, 12))
    no_env = np.zeros((0, 6))
    fifo = np.empty((max(delay, 1), 4))
    head = 0
    meas = np.empty(12)
    c1 = c2 = c3 = c4 = 0.0
    dirty = False
    ti = 0
    for e in range(nx + 1):
        t_us = sched[so + e, 0]
        flags = sched[so + e, 1]
        if check and t_us >= check_us:  # run_case's divergence check: every exchange of a new 10 ms
            check_us = t_us + _CHECK_US
            outcome = _diverged(w[wk.S_X: wk.S_X + 12], sptab[spo + e], threshold)
            if outcome == UNDECIDED:
                status[v, 0] = UNDECIDED  # flies on: run_case flies this run again and decides
                check = False
            elif outcome != OK:
                status[v, 0] = outcome
                status[v, 1] = t_us
                status[v, 2] = e
                return
        if flags != 0:  # the runner ticks the cascade (t_us >= its next tick)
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
        if e == 0:  # World.release: the motors deliver the first command, which fills the compute-delay queue
            w[wk.S_ACT] = c1
            w[wk.S_ACT + 1] = c2
            w[wk.S_ACT + 2] = c3
            w[wk.S_ACT + 3] = c4
            for j in range(delay):
                fifo[j, 0] = c1
                fifo[j, 1] = c2
                fifo[j, 2] = c3
                fifo[j, 3] = c4
        ctrl = (c1, c2, c3, c4)
        if delay > 0:
            ctrl = (fifo[head, 0], fifo[head, 1], fifo[head, 2], fifo[head, 3])
            fifo[head, 0] = c1
            fifo[head, 1] = c2
            fifo[head, 2] = c3
            fifo[head, 3] = c4
            head = head + 1 if head + 1 < delay else 0
        t0_s = t_us * 1e-6
        t1_s = t0_s + n * h
        active = False
        for c in range(c0, c0 + nc):
            if comps[c, _C_START] <= t1_s and t0_s < comps[c, _C_END]:
                active = True
        if active:
            for j in range(2 * n + 1):
                _disturbance_at(t0_s + j * half, comps, c0, nc, until_s, d[j])
            dirty = True
        elif dirty:
            d[:] = 0.0
            dirty = False
        rows = sto + e * n
        if record:
            wk.exchange(w, ctrl, wp[v], d, wind, hist, wiv[v], noise, dinj_out[rows: rows + n],
                        states_out[rows: rows + n])
        else:
            wk.exchange(w, ctrl, wp[v], d, wind, hist, wiv[v], noise, no_env, scratch)
    if record:
        rows = sto + nx * n
        for j in range(12):
            states_out[rows, j] = w[wk.S_X + j]
        for j in range(6):
            dinj_out[rows, j] = d[2 * n, j]  # World.injected(): the last exchange's end (zero if it was quiet)


def _fly_all(ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, plant, ivec, sched, sptab, comps, states_out,
             dinj_out, ticks_u, ticks_z, tick_rows, status, record):
    for v in range(s_all.shape[0]):
        _fly_vehicle(v, ws, wp, wiv, hist_all, noise_all, wind_all, s_all, par, plant, ivec, sched, sptab, comps,
                     states_out, dinj_out, ticks_u, ticks_z, tick_rows, status, record)


def _fly_all_prange(a_ws, a_wp, a_wiv, a_hist, a_noise, a_wind, a_s, a_par, a_plant, a_ivec, a_sched, a_sptab,
                    a_comps, a_states, a_dinj, a_ticks_u, a_ticks_z, a_tick_rows, a_status, a_record):
    for v in numba.prange(a_s.shape[0]):
        _fly_vehicle(v, a_ws, a_wp, a_wiv, a_hist, a_noise, a_wind, a_s, a_par, a_plant, a_ivec, a_sched, a_sptab,
                     a_comps, a_states, a_dinj, a_ticks_u, a_ticks_z, a_tick_rows, a_status, a_record)


_KERNELS = {
    False: numba.njit(cache=True)(_fly_all),
    True: numba.njit(cache=True, parallel=True)(_fly_all_prange),
}


# ---- preparation in Python -------------------------------------------------------------------------------
def supported(book: CaseBook, run: BatchRun) -> str | None:
    """Why the batch engine cannot fly ``run`` exactly as ``run_case`` (``None`` if it can)."""
    return _Prep(book).reason(run)


def _key(path: str | Path | None, overrides: Mapping[str, Any] | None) -> str:
    return json.dumps([None if path is None else str(path), overrides or {}], sort_keys=True, default=repr)


#: loop schedules and setpoint tables of this process, by value (a campaign's executor calls ``fly_batch`` once
#: per chunk of runs of one case: these are built once, not per chunk); bounded, oldest dropped first
_SCHEDULES: dict[tuple[int, ...], np.ndarray] = {}
_SETPOINTS: dict[tuple[Any, ...], np.ndarray] = {}
_CACHE_MAX = 64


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
        """``run_case``'s world: ``run.world`` with the run's seed and the scenario's ``world`` overrides."""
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
        """What ``run_case`` builds from the same arguments: the case (with the scenario overrides) and the two
        configurations."""
        book = self.book
        case = book.cases[run.name]  # KeyError as run_case's
        scenario = {k: v for k, v in (run.scenario_overrides or {}).items() if k != "world"}  # world: world()
        if scenario:
            key = _key(run.name, scenario)
            got = self._case.get(key)
            if got is None:
                got = self._case[key] = validate(_CASE, merge(_CASE.dump_python(case), scenario),
                                                 source="scenario overrides")
            case = got
            if case.gains != book.cases[run.name].gains:  # as run_case: the overridden case's gain set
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
        _, _, simc = self.configs(run)
        if simc.physics.integrator != "rk4":
            return f"sim.physics.integrator = {simc.physics.integrator!r}: the batch engine integrates with rk4 only"
        return None

    def schedule(self, period_us: int, rates: tuple[int, int, int], n_exchanges: int) -> np.ndarray:
        """Rows (t_us, flags) of ``inprocess.fly``'s loop, one per exchange: the cascade ticks where ``t_us`` has
        reached ``Cascade.next_tick_us()`` and runs the loops its dividers say are due (flags 0: no tick). State
        never enters it."""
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


def _components(case: Case) -> list[tuple[float, ...]]:
    return [(float(dist.SHAPES.index(c.kind)), float(c.index), c.start_s, c.end_s, c.amplitude,
             getattr(c, "frequency_hz", 0.0), getattr(c, "phase_rad", 0.0)) for c in case.disturbance]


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
        self.plant = np.zeros((n, _PL_SIZE))
        self.ivec = np.zeros((n, _IV_SIZE), dtype=np.int64)
        self.bounds: list[tuple[float, ...]] = []
        self.start_error: list[float] = []
        self.step_us: list[int] = []
        self.references: list[Any] = []  # each run's trajectory.reference_at (the trace's reference per row)
        scheds: list[np.ndarray] = []
        sched_at: dict[int, int] = {}
        tables: list[np.ndarray] = []
        table_at: dict[int, int] = {}
        comps: list[tuple[float, ...]] = []
        hists: list[np.ndarray] = []
        noises: list[np.ndarray] = []
        winds: list[np.ndarray] = []
        n_sched = n_sp = n_states = n_ticks = n_hist = n_noise = n_wind = quiet_rows = 0
        for v, run in enumerate(runs):
            case, fcc, simc = prep.configs(run)
            world = World(params=simc.vehicle, world=prep.world(run), initial_state=case.initial_state,
                          disturbance=dist.Disturbance(case.disturbance), physics_hz=simc.physics.rate_hz,
                          exchange_hz=simc.link.exchange_hz)
            n_exchanges = round(case.duration_s * 1e6 / world.period_us)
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
            cascade.reset(Measurement.from_state(world.measurement))  # what update() does at the first tick
            self.s[v] = cascade._s
            self.par[v] = cascade._p
            self.ws[v] = world._s
            self.wp[v] = world._p
            self.wiv[v] = world._iv
            hist = world._hist.copy()
            noise = _noise_rows(world, n_exchanges + 2)  # None: no randomness, the shared quiet rows below
            wind = _wind_rows(world, n_exchanges * world.n_steps + 1)
            components = _components(case)
            self.plant[v, _PL_H] = world.h_s
            self.plant[v, _PL_UNTIL] = max((c[_C_END] for c in components), default=-math.inf)
            # run_case's distance at release: the first check is at t = 0, on the initial state
            start_error = math.dist(case.initial_state[0:3], table[0, 0:3].tolist())
            self.start_error.append(start_error)
            self.plant[v, _PL_THRESHOLD] = math.nan if run.divergence_m is None else run.divergence_m + start_error
            n_rows = n_exchanges * world.n_steps + 1
            self.ivec[v] = (sched_at[id(sched)], sched.shape[0], table_at[id(table)], len(comps), len(components),
                            n_states, n_ticks, world.n_steps, n_hist, hist.shape[0], -1 if noise is None else n_noise,
                            n_exchanges + 2 if noise is None else noise.shape[0], n_wind, wind.shape[0],
                            world.world.compute_delay_exchanges)
            self.bounds.append(simc.vehicle.input_bounds)
            self.step_us.append(world.step_us)
            comps.extend(components)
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
        self.comps = np.array(comps, dtype=float).reshape(-1, 7)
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
        self.status = np.zeros((n, 3), dtype=np.int64)
        self.record = record

    def run(self, parallel: bool) -> None:
        _KERNELS[parallel](self.ws, self.wp, self.wiv, self.hist, self.noise, self.wind, self.s, self.par,
                           self.plant, self.ivec, self.sched, self.sptab, self.comps, self.states, self.dinj,
                           self.ticks_u, self.ticks_z, self.tick_rows, self.status, self.record)

    @property
    def xf(self) -> np.ndarray:
        return self.ws[:, wk.S_X:wk.S_X + 12].copy()

    def outcome(self, v: int) -> Trace | DivergedError | None:
        """What ``run_case`` returns for run ``v`` (or the DivergedError it raises); UNDECIDED is the caller's."""
        status, t_us, tick = self.status[v].tolist()
        if status == NOT_FINITE:
            return DivergedError(t_us * 1e-6, "state not finite")
        if status == TOO_FAR:
            divergence_m = self.runs[v].divergence_m
            sp = self.sptab[self.ivec[v, _IV_SP] + tick]
            error = math.dist(tuple(self.ws[v, wk.S_X:wk.S_X + 3].tolist()), tuple(sp[0:3].tolist()))
            start = self.start_error[v]
            return DivergedError(t_us * 1e-6, f"position {error:.3g} m off the reference (limit "
                                 f"{divergence_m:g} m + {start:.3g} m at release)")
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
    block = world._wind_block
    if not world.wind.turbulent:
        return block.copy()
    blocks = [block.copy()]
    while sum(b.shape[0] for b in blocks) < rows + world.n_steps + 1:
        blocks.append(world.wind.samples(4096))
    return np.concatenate(blocks)


# ---- the interface ---------------------------------------------------------------------------------------
Outcome = Trace | None | Exception


def fly_batch(book: CaseBook, runs: Sequence[BatchRun], *, record: bool = True, parallel: bool = False,
              chunk: int = 64) -> list[Outcome]:
    """Fly every run; per run what ``run_case(book, **run.kwargs(), record=record)`` returns (its ``Trace``, the
    state at every physics step bit for bit; ``None`` if not recording) or the exception it raises (a
    ``DivergedError`` when the run stops early; with the same text), in the order of ``runs``.

    ``parallel`` advances the vehicles of a chunk on numba threads (prange) instead of one after another (leave
    it off inside a process pool). Runs go to the kernel ``chunk`` at a time (memory: about 1.6 MB per 10 s of
    recorded flight). Before anything flies, a run that cannot be flown exactly raises ``UnsupportedRunError``
    (``supported`` says why), a run naming an unknown case or controller ``KeyError``, a bad override
    ``ConfigError``, as ``run_case`` would."""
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
    verify(parallel)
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
        for v, run in enumerate(part):
            if batch.status[v, 0] == UNDECIDED:
                outcomes.append(_run_case(book, run, record))
            else:
                outcomes.append(batch.outcome(v))
    return outcomes, (np.concatenate(finals) if finals else np.zeros((0, 12)))


def _run_case(book: CaseBook, run: BatchRun, record: bool) -> Outcome:
    """The per-flight runner's answer, where the batch engine's divergence check could not decide exactly."""
    try:
        return run_case(book, **run.kwargs(), record=record)
    except Exception as exc:  # what run_case raises is this run's outcome, as its return value would be
        return exc


_verified: set[bool] = set()


def verify(parallel: bool = False) -> None:
    """Make sure the compiled batch kernel (the threaded one if ``parallel``) is today's code (numba keys its
    cache on this file only, not on the kernel, plant and disturbance modules it compiles in): a short probe
    flight with every disturbance shape, compiled and in plain Python (over the compiled tick and RK4, which
    check themselves), must agree bit for bit; if not, the kernel is compiled afresh. Once per process."""
    if parallel in _verified:
        return
    kernel.warm_up()
    wk.warm_up()
    compiled = _KERNELS[parallel]
    for attempt in range(2):
        if _probe(compiled) == _probe(compiled.py_func):
            break
        if attempt == 0:
            compiled.recompile()
    else:
        raise RuntimeError(f"gcs_scripts.campaign.batch: compiled {compiled.py_func.__name__} disagrees with its "
                           "source")
    _verified.add(parallel)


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


def _probe(fn: Any) -> list[Any]:
    """Short flights with every world model and disturbance shape, a position loop at 250 Hz, a downward demand
    and a divergence check, recorded."""
    from gcs_scripts.cases import load_cases

    book = load_cases(overrides={"cases": _PROBE_CASES})
    world = load_world("ideal", overrides=_PROBE_WORLD)
    runs = [BatchRun("_probe", "pd_eso", fc_overrides={"rates": {"position_hz": 250}}, world=world,
                     divergence_m=100.0),
            BatchRun("_probe_down", "pd_eso", fc_overrides={"attitude": {"feedforward": True}}, world=world)]
    b = _Batch(_Prep(book), runs, True)
    fn(b.ws, b.wp, b.wiv, b.hist, b.noise, b.wind, b.s, b.par, b.plant, b.ivec, b.sched, b.sptab, b.comps, b.states,
       b.dinj, b.ticks_u, b.ticks_z, b.tick_rows, b.status, True)
    return [a.tolist() for a in (b.ws, b.wiv, b.hist, b.s, b.states, b.dinj, b.ticks_u, b.ticks_z, b.tick_rows,
                                 b.status)]
