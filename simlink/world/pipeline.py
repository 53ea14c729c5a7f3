"""The world pipeline: the one plant interface both the plant process and the in-process runner use.

    actuators (lag, rate limit, tanh) -> environment (disturbance + wind, once per step) -> contact (ground)
    -> sensors (what fc measures)

``World`` holds the true rigid-body state, the state beyond it (actuator lags, the wind filters, the delay
line, the bias walks, the compute-delay queue) and the seeded generators; one ``exchange(controls, armed)`` per
lockstep period. The protocol is the lockstep's: fc is given ``measurement`` (of the state at ``t``), answers
with controls, ``exchange`` applies them (after ``compute_delay_exchanges`` more exchanges) and integrates to
``t + T``. The vehicle is held at its initial state, and case time does not run, until the first armed controls;
the exchange they answer is case time 0.

Randomness: ``numpy.random.SeedSequence(world.seed)`` spawns one generator per model (wind, sensors), each
drawing in fixed-size blocks, so the noise depends only on the seed and on how many samples were taken: the same
in-process as in SITL, at any speed.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from simlink.disturbance import Disturbance
from simlink.plant import VehicleParams
from simlink.world import kernel as wk
from simlink.world import step as ws
from simlink.world.actuators import lag_coefficients
from simlink.world.config import WorldConfig
from simlink.world.faults import OFF, OK, STUCK, VIO_DELAY_S, WRONG, Active, Faults
from simlink.world.rotors import FREE, rotor_effectiveness, set_effectiveness, stick
from simlink.world.sensors import BLOCK, ROW, Noise, measure_core, sensor_arrays
from simlink.world.wind import Wind
from sitl_common import failures as fl

_WIND_BLOCK = 2048  # physics steps per draw of the wind's noise


def regions(sizes: Sequence[tuple[str, int]], *, start: int = 0) -> tuple[dict[str, int], int]:
    """The byte offset of each ``(name, bytes)`` region laid end to end from ``start``, each 8-aligned, and the
    end (8-aligned): the layout of one buffer from its table of regions."""
    at: dict[str, int] = {}
    pos = (start + 7) // 8 * 8
    for name, nbytes in sizes:
        at[name] = pos
        pos = (pos + nbytes + 7) // 8 * 8
    return at, pos


def true_damping(params: VehicleParams, world: WorldConfig) -> tuple[float, ...]:
    """The plant's linear damping per channel (1/s) with the world's rotor drag and mismatch applied."""
    mm, aero = world.mismatch, world.aero
    m = params.mass_kg * mm.mass_scale
    arm = params.arm_length_m
    s = mm.drag_scale
    return (
        (params.drag_x_kgps * s + aero.rotor_drag_xy_kgps) / m,
        (params.drag_y_kgps * s + aero.rotor_drag_xy_kgps) / m,
        (params.drag_z_kgps * s + aero.rotor_drag_z_kgps) / m,
        arm * params.drag_roll * s / (params.inertia_x_kgm2 * mm.inertia_scale),
        arm * params.drag_pitch * s / (params.inertia_y_kgm2 * mm.inertia_scale),
        arm * params.drag_yaw * s / (params.inertia_z_kgm2 * mm.inertia_scale),
    )


class World:
    """One vehicle in its world. ``measurement`` is what fc is told now; ``state`` the truth."""

    def __init__(
        self,
        *,
        params: VehicleParams,
        world: WorldConfig | None = None,
        initial_state: tuple[float, ...] = (0.0,) * 12,
        disturbance: Disturbance | None = None,
        physics_hz: int = 1000,
        exchange_hz: int = 500,
        ground: bool = False,
        reserve_bytes: int = 0,
    ) -> None:
        """``reserve_bytes``: leading bytes of :attr:`memory` left to its owner (simlink's link keeps its record and
        buffers there, ``simlink.link.hotpath``), the World's arrays after them."""
        if len(initial_state) != 12:
            raise ValueError(f"initial_state needs 12 entries, got {len(initial_state)}")
        if 1_000_000 % physics_hz or physics_hz % exchange_hz:
            raise ValueError(f"physics_hz={physics_hz} must divide 1e6 and be a multiple of exchange_hz="
                             f"{exchange_hz}")
        self.params = params
        self.world = world if world is not None else WorldConfig()
        self.physics_hz = physics_hz
        self.step_us = 1_000_000 // physics_hz
        self.n_steps = physics_hz // exchange_hz
        self.period_us = self.n_steps * self.step_us
        h = 1.0 / physics_hz
        self.h_s = h
        self.initial_state = tuple(float(v) for v in initial_state)
        self.ground = ground
        self.disturbance = disturbance if disturbance is not None else Disturbance()
        self.damping = true_damping(params, self.world)
        w = self.world
        n = self.n_steps
        # The delay line: the sensors' delay and a delayed odometry's (simlink.world.faults) behind the newest row.
        vio_delay = round(VIO_DELAY_S * physics_hz)
        rows = w.sensors.delay_steps + vio_delay + 1
        _, scratch, hist, size = wk.arena_offsets(n, rows)
        self.wind = Wind(w.wind, h_s=h)
        # The wind block's rows at most: a refill keeps the rows after the current instant's (< n) and the current.
        wind_rows = _WIND_BLOCK + n if self.wind.turbulent else n + 1
        # The World's arrays in one buffer (``memory``, laid out by ``layout``): the float arena (``simlink.world.
        # kernel``'s F_* layout: the exchange's state, parameters, delay line), the wind block, the noise block,
        # the integer state; float64 end to end from the float arena to the integer state.
        self.layout, end = regions((("f", size * 8), ("wind", wind_rows * 3 * 8), ("noise", BLOCK * ROW * 8),
                                    ("iv", wk.I_SIZE * 8)), start=reserve_bytes)
        self.memory = np.zeros(end, dtype=np.uint8)
        at = self.layout
        self._f = self.memory[at["f"]:at["f"] + size * 8].view(np.float64)
        self._wind_store = self.memory[at["wind"]:at["noise"]].view(np.float64)[:wind_rows * 3].reshape(wind_rows, 3)
        p = self._f[wk.F_P:wk.F_P + wk.P_SIZE]
        p[wk.P_BOUNDS:wk.P_BOUNDS + 4] = params.input_bounds
        ms, js = w.mismatch.mass_scale, w.mismatch.inertia_scale
        p[wk.P_IN_SCALE:wk.P_IN_SCALE + 4] = (1.0 / ms, 1.0 / js, 1.0 / js, 1.0 / js)
        p[wk.P_DAMPING:wk.P_DAMPING + 6] = self.damping
        p[wk.P_GRAVITY] = params.gravity_mps2
        p[wk.P_H] = h
        decay, max_step = lag_coefficients(w.actuators, h_s=h)
        p[wk.P_DECAY:wk.P_DECAY + 4] = decay
        p[wk.P_MAX_STEP:wk.P_MAX_STEP + 4] = max_step
        sigma, bias, walk = sensor_arrays(w.sensors, period_s=self.period_us * 1e-6)
        p[wk.P_SIGMA:wk.P_SIGMA + 12] = sigma
        p[wk.P_BIAS:wk.P_BIAS + 12] = bias
        p[wk.P_WALK:wk.P_WALK + 12] = walk
        p[wk.P_DROPOUT] = w.sensors.dropout_prob
        p[wk.P_GROUND] = float(ground)
        self.rotors = w.rotors.enabled
        if self.rotors:
            p[wk.P_ROTORS] = 1.0
            p[wk.P_ROTOR_B:wk.P_ROTOR_B + 16] = rotor_effectiveness(params, w.rotors).ravel()
        # The world's failures: the scenario's odometry window in the parameters, a commanded one in the integer
        # state (the kernel's sensor step applies both); the GPS receiver asks ``faults`` itself.
        self.faults = Faults(w.faults)
        p[wk.P_VIO_TYPE], p[wk.P_VIO_START], p[wk.P_VIO_END] = self.faults.window(fl.UNIT_VIO)
        p[wk.P_VIO_DELAY] = vio_delay
        self.faults.listeners.append(self._on_fault)
        if self.rotors:
            self.faults.motors = self._motor_failure
        self._p = p
        noise = self.memory[at["noise"]:at["noise"] + BLOCK * ROW * 8].view(np.float64).reshape(BLOCK, ROW)
        self.noise = Noise(random=w.sensors.random, block=noise)
        self._hist = self._f[hist:hist + rows * 12].reshape(rows, 12)
        self._s = self._f[wk.F_S:wk.F_S + wk.S_SIZE]
        self._x = self._s[wk.S_X:wk.S_X + 12]
        self._act = self._s[wk.S_ACT:wk.S_ACT + 4]
        self._walk = self._s[wk.S_WALK:wk.S_WALK + 12]
        self._meas = self._s[wk.S_MEAS:wk.S_MEAS + 12]
        self._applied = self._s[wk.S_APPLIED:wk.S_APPLIED + 4]
        self._iv = self.memory[at["iv"]:at["iv"] + wk.I_SIZE * 8].view(np.int64)
        self._f[wk.F_DIST_LO], self._f[wk.F_DIST_HI] = self.disturbance.span
        self._no_env = np.zeros((0, 6))
        self._scratch = self._f[scratch:hist].reshape(n, 12)
        self._delay = w.compute_delay_exchanges
        self._fifo = np.zeros((max(self._delay, 1), 4))  # the compute-delay queue (``simlink.world.step``)
        self._dist_rows = np.zeros((2 * n + 1, 6))  # the disturbance at the last exchange's RK4 stage times
        self.reset()

    # --- state ----------------------------------------------------------------------------------------------

    def reset(self) -> None:
        """Back to the initial state, unreleased, case time zero, every generator re-seeded."""
        wind_seq, sensor_seq = np.random.SeedSequence(self.world.seed).spawn(2)
        self.wind.reset(np.random.default_rng(wind_seq))
        self.noise.reset(np.random.default_rng(sensor_seq))
        self._x[:] = self.initial_state
        self._hist[:] = self._x
        self._act[:] = 0.0
        self._walk[:] = 0.0
        self._applied[:] = 0.0
        self._s[wk.S_EFF:wk.S_EFF + 4] = 1.0
        fault = self.world.rotors.fault
        self._s[wk.S_FAULT:wk.S_FAULT + 5] = (fault.rotor, fault.loss, fault.at_s * 1e6, 0.0, float(fault.stuck))
        self._s[wk.S_STUCK:wk.S_STUCK + 4] = FREE
        iv = self._iv
        iv[:] = 0
        iv[wk.I_DELAY] = self.world.sensors.delay_steps
        iv[wk.I_LANDED] = int(self.ground and self.initial_state[2] <= 0.0)
        iv[wk.I_TURBULENT] = int(self.wind.turbulent)
        iv[wk.I_COMPUTE_DELAY] = self._delay
        iv[wk.I_N] = self.n_steps
        iv[wk.I_R] = self._hist.shape[0]
        iv[wk.I_PERIOD] = self.period_us
        vio = self.faults.commanded.get(fl.UNIT_VIO)
        self._on_fault(fl.UNIT_VIO, vio)
        self._fifo[:] = 0.0
        self._dist_rows[:] = 0.0
        store = self._wind_store
        if self.wind.turbulent:
            store[:_WIND_BLOCK] = self.wind.samples(_WIND_BLOCK)
            self._wind_block = store[:_WIND_BLOCK]
        else:
            store[:] = self.wind.mean
            self._wind_block = store
        self.released = False  # mirrored in iv[I_RELEASED] for the compiled hot path (which never releases)
        iv[wk.I_WIND_LEFT] = self._wind_block.shape[0] - 1  # rows after the current instant's
        iv[wk.I_NOISE_LEFT] = BLOCK - 1 - self.noise.index  # rows after the current measurement's
        # The held vehicle's measurement: sample 0, not committed until release.
        p = self._p
        self._iv[wk.I_NOISE] = self.noise.index
        measure_core(self._x, self.noise.row(), self._walk, p[wk.P_SIGMA:wk.P_SIGMA + 12], p[wk.P_BIAS:wk.P_BIAS + 12],
                     p[wk.P_WALK:wk.P_WALK + 12], p[wk.P_DROPOUT], False, self._meas)

    def _motor_failure(self, instance: int, ftype: int, loss: float) -> str:
        """MAV_CMD_INJECT_FAILURE motor (``Faults.command``): rotor ``instance - 1`` (0: all) delivers nothing
        (off), ``1 - loss`` of its thrust (wrong), holds the command it delivers now (stuck) or is healthy
        again (ok: all of its thrust, following its command), from the next exchange on."""
        for rotor in range(4) if instance == 0 else (instance - 1,):
            if ftype == STUCK:
                stick(self._s[wk.S_STUCK:wk.S_STUCK + 4], self._act, rotor)
                continue
            if ftype == OK:
                self._s[wk.S_STUCK + rotor] = FREE
            self.set_rotor_effectiveness(rotor, {OK: 1.0, OFF: 0.0, WRONG: 1.0 - loss}[ftype])
        return ""

    def _on_fault(self, unit: int, active: Active | None) -> None:
        """A commanded failure of ``unit`` changed (``Faults.command``): the odometry's into the kernel state."""
        if unit == fl.UNIT_VIO:
            self._iv[wk.I_VIO_CMD] = OK if active is None else active.type
            self._iv[wk.I_VIO_ONSET] = 0 if active is None else round(active.onset_s * 1e6)

    # The arrays the compiled exchanges step in place (``simlink.world.kernel``'s layout): views, not copies.

    @property
    def arena(self) -> np.ndarray:
        """The float arena (``F_*``): the float state (``S_*``), the parameters (``P_*``), the delay line."""
        return self._f

    @property
    def int_state(self) -> np.ndarray:
        """The integer state (``I_*``)."""
        return self._iv

    @property
    def wind_block(self) -> np.ndarray:
        """The wind at every physics step instant from row ``int_state[I_WIND]`` on: its rows are ``int_state[I_WIND]
        + int_state[I_WIND_LEFT] + 1`` (a view of :attr:`memory`, replaced when refilled)."""
        return self._wind_block

    @property
    def delay_line(self) -> np.ndarray:
        """The sensors' delay line (rows, 12): the true state of the last steps, newest at ``int_state[I_HEAD]``."""
        return self._hist

    # Case time and the dropped flag live in the integer state (the compiled hot path of the plant
    # process advances them too, ``simlink.link.hotpath``).

    @property
    def t_us(self) -> int:
        """Case time (us): 0 until release."""
        return int(self._iv[wk.I_T])

    @property
    def dropped(self) -> bool:
        """The last measurement was dropped (``measurement`` is the one before)."""
        return bool(self._iv[wk.I_DROPPED])

    @property
    def measurement(self) -> tuple[float, ...]:
        """What fc is told now (the world's sensors of the state at the current instant)."""
        return tuple(self._meas.tolist())

    @property
    def state(self) -> tuple[float, ...]:
        """The true rigid-body state (paper frame, ``simlink.plant`` layout)."""
        return tuple(self._x.tolist())

    @property
    def landed(self) -> bool:
        return bool(self._iv[wk.I_LANDED])

    @property
    def applied(self) -> tuple[float, float, float, float]:
        """The inputs applied over the last physics step (m/s^2, rad/s^2; zeros while held)."""
        return tuple(self._applied.tolist())  # type: ignore[return-value]

    @property
    def rotor_effectiveness(self) -> tuple[float, float, float, float]:
        """Each rotor's effectiveness (1 healthy, 0 off; with ``world.rotors`` on)."""
        return tuple(self._s[wk.S_EFF:wk.S_EFF + 4].tolist())  # type: ignore[return-value]

    @property
    def rotor_stuck(self) -> tuple[float, float, float, float]:
        """Each rotor's stuck command (negative: it follows fc's; with ``world.rotors`` on)."""
        return tuple(self._s[wk.S_STUCK:wk.S_STUCK + 4].tolist())  # type: ignore[return-value]

    def set_rotor_effectiveness(self, rotor: int, value: float) -> None:
        """Fail (or restore) rotor ``rotor`` (0..3, PX4's numbering) from the next exchange on: ``value`` in [0, 1]
        of its commanded thrust (MAV_CMD_INJECT_FAILURE motor off: 0, wrong: 1 - loss, ok: 1)."""
        if not self.rotors:
            raise ValueError("set_rotor_effectiveness: this world flies virtual inputs (world.rotors.enabled is off)")
        if not 0 <= rotor < 4:
            raise ValueError(f"rotor = {rotor}: 0..3")
        set_effectiveness(self._s[wk.S_EFF:wk.S_EFF + 4], int(rotor), float(value))

    @property
    def actuator_state(self) -> tuple[float, float, float, float]:
        return tuple(self._act.tolist())  # type: ignore[return-value]

    def environment(self) -> tuple[float, ...]:
        """The environment's acceleration (disturbance + wind drag) at the current instant, per channel."""
        if not self.released:
            return (0.0,) * 6
        d = self._dist_rows[2 * self.n_steps]
        w = self._wind_block[self._iv[wk.I_WIND]]
        D = self.damping
        return (float(d[0] + D[0] * w[0]), float(d[1] + D[1] * w[1]), float(d[2] + D[2] * w[2]), float(d[3]),
                float(d[4]), float(d[5]))

    def sensor_inputs(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Views (not copies, valid until the next ``exchange``) of what the state datagram is made of: the float
        state (``simlink.world.kernel``'s ``S_*`` layout: the measurement, the true state, the inputs applied over
        the last step, ...), the injected disturbance (6) and the wind (3, ENU) at the current instant
        (``simlink.link.fastlink``; ``environment()`` is the disturbance plus ``damping * wind``)."""
        return self._s, self._dist_rows[2 * self.n_steps], self._wind_block[self._iv[wk.I_WIND]]

    def wind_now(self) -> tuple[float, float, float]:
        """The wind velocity (ENU, m/s) at the current instant."""
        w = self._wind_block[self._iv[wk.I_WIND]]
        return (float(w[0]), float(w[1]), float(w[2]))

    # --- stepping -------------------------------------------------------------------------------------------

    def release(self, controls: tuple[float, float, float, float]) -> None:
        """Start the case with ``controls`` (the first armed command): the motors have been delivering it while
        held, and it fills the compute-delay queue; the held measurement becomes sample 0."""
        self.released = True
        ws.release(self._s, self._iv, self._fifo, controls)

    def exchange(self, controls: tuple[float, float, float, float], armed: bool, *,
                 out: np.ndarray | None = None, env: np.ndarray | None = None) -> None:
        """The answer ``controls`` to the current measurement: release (if ``armed`` and not yet released),
        apply (after the compute delay), integrate one period, contact, next measurement
        (``simlink.world.step.step``, compiled). ``out`` (n, 12), if given, gets the true state at each physics step's
        start; ``env`` (n, 6) the injected disturbance there."""
        if not self.released:
            if not armed:
                if out is not None:
                    out[:] = self._x
                return
            self.released = True  # step releases
        n = self.n_steps
        iv = self._iv
        # The rows left in the wind and noise blocks (the kernel advances the indices; Python refills).
        if iv[wk.I_WIND_LEFT] < n:  # the rows from the current instant's on to the store's start, new ones after
            i = int(iv[wk.I_WIND])
            kept = self._wind_block.shape[0] - i
            store = self._wind_store
            store[:kept] = store[i:i + kept]
            store[kept:kept + _WIND_BLOCK] = self.wind.samples(_WIND_BLOCK)
            self._wind_block = store[:kept + _WIND_BLOCK]
            iv[wk.I_WIND] = 0
            iv[wk.I_WIND_LEFT] = self._wind_block.shape[0] - 1
        if self.wind.turbulent:
            iv[wk.I_WIND_LEFT] -= n
        if iv[wk.I_NOISE_LEFT] == 0:
            self.noise.refill()
            iv[wk.I_NOISE] = -1
            iv[wk.I_NOISE_LEFT] = BLOCK
        iv[wk.I_NOISE_LEFT] -= 1
        c0, c1, c2, c3 = controls  # as floats: the one signature the compiled step is checked in
        ws.step_compiled(self._s, self._p, iv, (float(c0), float(c1), float(c2), float(c3)), self._fifo,
                         self.disturbance.table, self._dist_rows, self._wind_block, self._hist, self.noise.block,
                         self._no_env if env is None else env, self._scratch if out is None else out)
