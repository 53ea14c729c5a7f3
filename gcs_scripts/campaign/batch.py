"""The batch engine: many in-process flights advanced in one compiled call (numba), equal to ``run_case``'s.

``fly_batch(book, runs)`` flies each ``BatchRun`` (the keyword arguments of one
``gcs_scripts.inprocess.run_case`` call) and returns, per run, what that call returns or raises: the same
``Trace`` (the state at every physics step bit for bit, and so every trace array and every metric;
tests/unit/test_batch.py holds it against ``run_case`` on every paper case with both controllers, a
mass/inertia mismatch, every disturbance shape, changed gusts, other loop and physics rates and observer
settings), or the same ``DivergedError`` (same instant, same text) when the divergence limit stops it early.

What is compiled, and from where (one source of the equations):

- the controller tick is ``fc.control.kernel.tick`` (the cascade's own compiled tick over ``position``,
  ``attitude`` and ``estimation.eso``), fed the parameter and state arrays a real ``Cascade`` builds
  (``configure`` and ``reset``), so gains, limits, observer settings and rates are the configuration's;
- the plant is ``simlink.fast._rk4_steps`` (RK4 over ``simlink.plant.derivative_kernel``) with the tanh
  actuator applied to the held controls, as ``simlink.sim.Simulator.advance`` does;
- disturbances are ``simlink.disturbance``'s shape functions (``pulse_value`` ...), compiled, sampled at every
  RK4 stage time exactly as the Simulator samples them.

What is precomputed in Python, once per distinct value: the configurations and cases; the loop schedule (which
loops are due at which tick and how many physics steps follow it: ``fc.scheduler.Divider`` driven as the runner
drives it) per (physics rate, loop rates, duration); the setpoints per (schedule, trajectory), from the
trajectory objects themselves (setpoints are a function of case time only). Vehicles in one call may differ in
every gain, rate, vehicle parameter, case, trajectory and disturbance.

Recording: with ``record=True`` the kernel writes the state at every physics step (the metrics read it at that
rate), the clipped command and the observer states per tick and the injected disturbance per step: everything
``Trace`` holds, assembled by ``inprocess.trace_from_ticks`` as the runner does. With ``record=False`` it keeps
nothing but the last state (``final_states``).

The divergence check (``divergence_m``) runs compiled at ``run_case``'s instants; where its float arithmetic
could decide otherwise than ``math.fsum`` / ``math.dist`` (a distance within 1e-12 of the limit, infinities of
both signs, values near overflow) the run is flown again by ``run_case``, whose outcome it then is.

Not supported (``UnsupportedRunError`` before anything flies, naming the run and the reason; fly those with
``run_case``): the Euler integrator (``sim.physics.integrator: euler``; the compiled plant is RK4 only, as in
``Simulator``).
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
from gcs_scripts.inprocess import DIVERGENCE_CHECK_US, DivergedError, run_case, trace_from_ticks
from gcs_scripts.trace import Trace
from simlink import disturbance as dist
from simlink import fast
from simlink.config import SimConfig
from simlink.config import load_config as load_sim_config
from sitl_common.config import merge, validate

__all__ = ["BatchRun", "UnsupportedRunError", "final_states", "fly_batch", "supported"]


@dataclass(frozen=True)
class BatchRun:
    """One flight: exactly the keyword arguments of one ``run_case`` call (``run_case(book, **run.kwargs())``):
    the case ``name`` and ``controller`` of the book, the configuration files, the overrides laid over the
    controller's configuration, the plant's and the case's own fields, the run's seed (no model of the plant or
    controller draws random numbers yet; carried as ``run_case`` carries it) and the divergence limit."""

    name: str
    controller: str
    fc_config: str | Path | None = None
    sim_config: str | Path | None = None
    fc_overrides: Mapping[str, Any] | None = None
    sim_overrides: Mapping[str, Any] | None = None
    scenario_overrides: Mapping[str, Any] | None = None
    seed: int | None = None
    divergence_m: float | None = None

    def kwargs(self) -> dict[str, Any]:
        """The keyword arguments of the equivalent ``run_case(book, **run.kwargs())`` (shallow, unlike
        ``dataclasses.asdict``: configuration objects stay objects)."""
        return {f.name: getattr(self, f.name) for f in fields(self)}


class UnsupportedRunError(ValueError):
    """A run the batch engine cannot fly exactly as ``run_case`` would; fly it with ``run_case``."""


# ---- compiled part ---------------------------------------------------------------------------------------
for _fn in (dist.pulse_value, dist.half_sine_value, dist.one_minus_cosine_value, dist.sinusoid_value):
    register_jitable(_fn)  # plain Python when called from Python; compiled into the batch kernels

# comps rows: shape index (dist.SHAPES), channel index, start_s, end_s, amplitude, frequency_hz, phase_rad
_C_SHAPE, _C_CHANNEL, _C_START, _C_END, _C_AMP, _C_FREQ, _C_PHASE = range(7)
# plant rows: u_M (4), damping (6), gravity, step h_s, the end of the last disturbance window (-inf if none),
# the divergence threshold (limit + distance at release; NaN: no check)
_PL_BOUNDS, _PL_DAMPING, _PL_GRAVITY, _PL_H, _PL_UNTIL, _PL_THRESHOLD = 0, 4, 10, 11, 12, 13
_PL_SIZE = 14
# status rows: outcome, case time (us) and tick of the stop
OK, NOT_FINITE, TOO_FAR, UNDECIDED = 0, 1, 2, 3  # UNDECIDED: too close to call here; run_case decides
_CHECK_US = DIVERGENCE_CHECK_US
_CLOSE = 1e-12  # relative: math.dist and a sqrt of squares agree far closer than this
# ivec rows: schedule offset, length, setpoint-table offset, components offset, count, state-record offset,
# tick-record offset, physics step (us)
_IV_SCHED, _IV_NTICK, _IV_SP, _IV_COMP, _IV_NCOMP, _IV_STATE, _IV_TICK, _IV_STEP_US = range(8)
_IV_SIZE = 8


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
def _fly_vehicle(v, x0, s_all, par, plant, ivec, sched, sptab, comps, states_out, dinj_out, ticks_u, ticks_z,
                 xf, status, record):
    """Vehicle ``v``'s whole flight: ``inprocess.fly`` with ``Cascade.update`` and ``Simulator.advance``."""
    so = ivec[v, _IV_SCHED]
    nt = ivec[v, _IV_NTICK]
    spo = ivec[v, _IV_SP]
    c0 = ivec[v, _IV_COMP]
    nc = ivec[v, _IV_NCOMP]
    sto = ivec[v, _IV_STATE]
    to = ivec[v, _IV_TICK]
    step_s = ivec[v, _IV_STEP_US] * 1e-6
    pl = plant[v]
    b1, b2, b3, b4 = pl[0], pl[1], pl[2], pl[3]
    damping = (pl[4], pl[5], pl[6], pl[7], pl[8], pl[9])
    gravity = pl[_PL_GRAVITY]
    h = pl[_PL_H]
    until_s = pl[_PL_UNTIL]
    threshold = pl[_PL_THRESHOLD]
    check = not math.isnan(threshold)
    check_us = 0
    status[v, 0] = OK
    half = 0.5 * h
    s = s_all[v]
    p = par[v]
    nmax = 1
    for i in range(nt):
        nmax = max(nmax, sched[so + i, 2])
    dbuf = np.zeros((2 * nmax + 1, 6))
    scratch = np.empty((nmax, 12))
    meas = np.empty(12)
    x = (x0[v, 0], x0[v, 1], x0[v, 2], x0[v, 3], x0[v, 4], x0[v, 5], x0[v, 6], x0[v, 7], x0[v, 8], x0[v, 9],
         x0[v, 10], x0[v, 11])
    c1 = c2 = c3 = c4 = 0.0
    dirty = False
    k = 0
    for i in range(nt):
        t_us = sched[so + i, 0]
        flags = sched[so + i, 1]
        n = sched[so + i, 2]
        if check and t_us >= check_us:
            check_us = t_us + _CHECK_US
            outcome = _diverged(x, sptab[spo + i], threshold)
            if outcome == UNDECIDED:
                status[v, 0] = UNDECIDED  # flies on: run_case flies this run again and decides
                check = False
            elif outcome != OK:
                status[v, 0] = outcome
                status[v, 1] = t_us
                status[v, 2] = i
                break
        # Measurement.from_state: pos, vel, att, rates
        meas[0] = x[0]
        meas[1] = x[1]
        meas[2] = x[2]
        meas[3] = x[6]
        meas[4] = x[7]
        meas[5] = x[8]
        meas[6] = x[3]
        meas[7] = x[4]
        meas[8] = x[5]
        meas[9] = x[9]
        meas[10] = x[10]
        meas[11] = x[11]
        if flags != 0:
            c1, c2, c3, c4 = kernel.tick(s, p, flags, 0.0, 0.0, 0.0, meas, sptab[spo + i])
        if record:
            for j in range(4):
                ticks_u[to + i, j] = s[kernel.S_U_CLIP + j]
            for j in range(18):
                ticks_z[to + i, j] = s[kernel.S_Z1 + j]
        u = (b1 * math.tanh(c1), b2 * math.tanh(c2), b3 * math.tanh(c3), b4 * math.tanh(c4))
        t0_s = t_us * 1e-6
        t1_s = t0_s + n * h
        active = False
        for c in range(c0, c0 + nc):
            if comps[c, _C_START] <= t1_s and t0_s < comps[c, _C_END]:
                active = True
        d = dbuf[: 2 * n + 1]
        if active:
            for j in range(2 * n + 1):
                _disturbance_at(t0_s + j * half, comps, c0, nc, until_s, d[j])
            dirty = True
        elif dirty:
            dbuf[:] = 0.0
            dirty = False
        out = states_out[sto + k: sto + k + n] if record else scratch[:n]
        x = fast._rk4_steps(x, u, damping, gravity, h, d, out)
        k += n
    for j in range(12):
        xf[v, j] = x[j]
    if record and nc > 0 and status[v, 0] == OK:
        for kk in range(k):
            _disturbance_at(kk * step_s, comps, c0, nc, until_s, dinj_out[sto + kk])


def _fly_all(x0, s_all, par, plant, ivec, sched, sptab, comps, states_out, dinj_out, ticks_u, ticks_z, xf, status,
             record):
    for v in range(x0.shape[0]):
        _fly_vehicle(v, x0, s_all, par, plant, ivec, sched, sptab, comps, states_out, dinj_out, ticks_u, ticks_z,
                     xf, status, record)


def _fly_all_prange(a_x0, a_s, a_par, a_plant, a_ivec, a_sched, a_sptab, a_comps, a_states, a_dinj, a_ticks_u,
                    a_ticks_z, a_xf, a_status, a_record):
    for v in numba.prange(a_x0.shape[0]):
        _fly_vehicle(v, a_x0, a_s, a_par, a_plant, a_ivec, a_sched, a_sptab, a_comps, a_states, a_dinj, a_ticks_u,
                     a_ticks_z, a_xf, a_status, a_record)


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
        self._sched = _SCHEDULES
        self._sp = _SETPOINTS

    def configs(self, run: BatchRun) -> tuple[Case, FcConfig, SimConfig]:
        """What ``run_case`` builds from the same arguments: the case (with the scenario overrides) and the two
        configurations."""
        book = self.book
        case = book.cases[run.name]  # KeyError as run_case's
        if run.scenario_overrides:
            key = _key(run.name, run.scenario_overrides)
            got = self._case.get(key)
            if got is None:
                got = self._case[key] = validate(_CASE, merge(_CASE.dump_python(case), dict(run.scenario_overrides)),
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

    def schedule(self, step_us: int, rates: tuple[int, int, int], n_steps: int) -> np.ndarray:
        """Rows (t_us, flags, physics steps until the next row) of ``inprocess.fly``'s loop: the dividers of
        ``Cascade.update`` and the runner's skip to ``Cascade.next_tick_us``. State never enters it."""
        key = (step_us, *rates, n_steps)
        rows = self._sched.get(key)
        if rows is not None:
            return rows
        pos, att, obs = (Divider(r) for r in rates)
        out = []
        k = 0
        t_us = 0
        while k <= n_steps:
            flags = ((kernel.POS_DUE if pos.due(t_us) else 0) | (kernel.ATT_DUE if att.due(t_us) else 0)
                     | (kernel.OBS_DUE if obs.due(t_us) else 0))
            nxt = min(pos.next_us, att.next_us, obs.next_us)  # type: ignore[type-var]
            n = max(1, min(n_steps + 1 - k, -(-(nxt - t_us) // step_us)))
            out.append((t_us, flags, n))
            k += n
            t_us += n * step_us
        return _remember(self._sched, key, np.array(out, dtype=np.int64))

    def setpoints(self, sched_key: tuple[int, ...], sched: np.ndarray, trajectory: Any) -> np.ndarray:
        key = (sched_key, trajectory)
        table = self._sp.get(key)
        if table is None:
            table = np.empty((sched.shape[0], 11))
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
        self.x0 = np.zeros((n, 12))
        self.s = np.zeros((n, kernel.S_SIZE))
        self.par = np.zeros((n, kernel.P_SIZE))
        self.plant = np.zeros((n, _PL_SIZE))
        self.ivec = np.zeros((n, _IV_SIZE), dtype=np.int64)
        self.bounds: list[tuple[float, ...]] = []
        self.start_error: list[float] = []
        self.n_rows: list[int] = []
        scheds: list[np.ndarray] = []
        sched_at: dict[int, int] = {}
        tables: list[np.ndarray] = []
        table_at: dict[int, int] = {}
        comps: list[tuple[float, ...]] = []
        n_sched = n_sp = n_states = n_ticks = 0
        for v, run in enumerate(runs):
            case, fcc, simc = prep.configs(run)
            physics_hz = simc.physics.rate_hz
            step_us = 1_000_000 // physics_hz
            n_steps = round(case.duration_s * physics_hz)
            rates = (fcc.rates.position_hz, fcc.rates.attitude_hz, fcc.rates.observer_hz)
            key = (step_us, *rates, n_steps)
            sched = prep.schedule(step_us, rates, n_steps)
            if id(sched) not in sched_at:
                sched_at[id(sched)] = n_sched
                scheds.append(sched)
                n_sched += sched.shape[0]
            table = prep.setpoints(key, sched, case.trajectory)
            if id(table) not in table_at:
                table_at[id(table)] = n_sp
                tables.append(table)
                n_sp += table.shape[0]
            cascade = Cascade(fcc)
            cascade.reset(Measurement.from_state(case.initial_state))
            self.s[v] = cascade._s
            self.par[v] = cascade._p
            self.x0[v] = case.initial_state
            vehicle = simc.vehicle
            components = _components(case)
            self.plant[v, _PL_BOUNDS:_PL_BOUNDS + 4] = vehicle.input_bounds
            self.plant[v, _PL_DAMPING:_PL_DAMPING + 6] = vehicle.damping()
            self.plant[v, _PL_GRAVITY] = vehicle.gravity_mps2
            self.plant[v, _PL_H] = 1.0 / physics_hz
            self.plant[v, _PL_UNTIL] = max((c[_C_END] for c in components), default=-math.inf)
            # run_case's distance at release: the first check is at t = 0, on the initial state
            start_error = math.dist(case.initial_state[0:3], table[0, 0:3].tolist())
            self.start_error.append(start_error)
            self.plant[v, _PL_THRESHOLD] = math.nan if run.divergence_m is None else run.divergence_m + start_error
            self.ivec[v] = (sched_at[id(sched)], sched.shape[0], table_at[id(table)], len(comps), len(components),
                            n_states, n_ticks, step_us)
            self.bounds.append(vehicle.input_bounds)
            self.n_rows.append(n_steps + 1)
            comps.extend(components)
            n_states += n_steps + 1
            n_ticks += sched.shape[0]
        self.sched = np.concatenate(scheds) if scheds else np.zeros((0, 3), dtype=np.int64)
        self.sptab = np.concatenate(tables) if tables else np.zeros((0, 11))
        self.comps = np.array(comps, dtype=float).reshape(-1, 7)
        rows = n_states if record else 0
        ticks = n_ticks if record else 0
        self.states = np.empty((rows, 12))
        self.dinj = np.zeros((rows, 6))
        self.ticks_u = np.empty((ticks, 4))
        self.ticks_z = np.empty((ticks, 18))
        self.xf = np.empty((n, 12))
        self.status = np.zeros((n, 3), dtype=np.int64)
        self.record = record

    def run(self, parallel: bool) -> None:
        _KERNELS[parallel](self.x0, self.s, self.par, self.plant, self.ivec, self.sched, self.sptab, self.comps,
                           self.states, self.dinj, self.ticks_u, self.ticks_z, self.xf, self.status, self.record)

    def outcome(self, v: int) -> Trace | DivergedError | None:
        """What ``run_case`` returns for run ``v`` (or the DivergedError it raises); UNDECIDED is the caller's."""
        status, t_us, tick = self.status[v].tolist()
        if status == NOT_FINITE:
            return DivergedError(t_us * 1e-6, "state not finite")
        if status == TOO_FAR:
            divergence_m = self.runs[v].divergence_m
            sp = self.sptab[self.ivec[v, _IV_SP] + tick]
            error = math.dist(tuple(self.xf[v, 0:3].tolist()), tuple(sp[0:3].tolist()))
            start = self.start_error[v]
            return DivergedError(t_us * 1e-6, f"position {error:.3g} m off the reference (limit "
                                 f"{divergence_m:g} m + {start:.3g} m at release)")
        return self.trace(v) if self.record else None

    def trace(self, v: int) -> Trace:
        so, nt, spo, _, _, sto, to, step_us = self.ivec[v].tolist()
        run_states = self.n_rows[v]
        states = self.states[sto:sto + run_states]
        sp = self.sptab[spo:spo + nt]
        return trace_from_ticks(
            states,
            t_s=np.arange(run_states) * (step_us * 1e-6),
            tick_us=self.sched[so:so + nt, 0].astype(float),
            u_clip=self.ticks_u[to:to + nt],
            ref_pos=sp[:, 0:3],
            ref_yaw=sp[:, 9],
            eso=np.ascontiguousarray(self.ticks_z[to:to + nt].reshape(nt, 3, 6).transpose(0, 2, 1)),
            d_inj=self.dinj[sto:sto + run_states],
            bounds=self.bounds[v],
        )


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
            raise UnsupportedRunError(f"run {v} ({run.name}, {run.controller}): {why}; fly it with run_case")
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
    fast.verify()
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


def _probe(fn: Any) -> list[Any]:
    n_steps = 12
    cascade = Cascade(load_fc_config(None, overrides={"rates": {"position_hz": 250}}))
    x0 = np.linspace(0.1, -0.2, 12)[None, :]
    cascade.reset(Measurement.from_state(tuple(x0[0])))
    s = cascade._s.copy()[None, :]
    par = cascade._p.copy()[None, :]
    plant = np.array([[39.2, 1000.0, 1000.0, 1000.0, 0.01, 0.01, 0.01, 0.15, 0.15, 0.06, 9.8, 1e-3, 0.011, 100.0]])
    sched = np.array([[0, 7, 2], [2000, 6, 2], [4000, 7, 2], [6000, 6, 2], [8000, 7, 2], [10000, 6, 2],
                      [12000, 7, 1]], dtype=np.int64)
    ivec = np.array([[0, sched.shape[0], 0, 0, 4, 0, 0, 1000]], dtype=np.int64)
    sptab = np.linspace(-1.0, 2.0, sched.shape[0] * 11).reshape(-1, 11)
    comps = np.array([[0, 2, 0.0, 0.005, 1.5, 0, 0], [1, 5, 0.001, 0.009, 2.0, 0, 0],
                      [2, 0, 0.0021, 0.011, -1.0, 0, 0], [3, 3, 0.0, 0.01, 0.7, 40.0, 0.3]])
    out = [np.empty((n_steps + 1, 12)), np.zeros((n_steps + 1, 6)), np.empty((sched.shape[0], 4)),
           np.empty((sched.shape[0], 18)), np.empty((1, 12)), np.zeros((1, 3), dtype=np.int64)]
    fn(x0, s, par, plant, ivec, sched, sptab, comps, *out, True)
    return [a.tolist() for a in (*out, s)]
