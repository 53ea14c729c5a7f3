"""The tests' reference plant: a stepped object (state, simulated time, actuator model, disturbance; no I/O, no
clock) over ``simlink.plant``'s derivative, integrated by ``reference.integrate`` or by the compiled RK4 step the
world pipeline uses (``simlink.fast.rk4_step_into``, many steps per call).

Time is an integer count of microseconds of *case time* (zero when the vehicle is released). Before release
the plant holds the vehicle at its initial state (DECISIONS.md: the paper's cases start without ground contact).
Controls arrive normalised, ``control_i = U_i / u_M_i`` in [-1, 1] (the flight controller has already clipped
them); the plant applies ``u_M tanh(U / u_M)`` (Eq. 3) and integrates with the inputs held over the step.
"""

from __future__ import annotations

import math

import numba
import numpy as np

from reference import jitcheck
from reference.integrate import INTEGRATORS
from simlink.disturbance import Disturbance
from simlink.fast import rk4_step_into
from simlink.plant import VehicleParams, derivative

HOVER_AT_ORIGIN: tuple[float, ...] = (0.0,) * 12


@numba.njit(cache=True)
def _rk4_steps(x0, u, damping, gravity, h, dist, out):
    # dist has 2 n + 1 rows: the disturbance at t_k, t_k + h/2, ... t_n. out[k] receives the state at t_k.
    n = out.shape[0]
    x = np.empty(12)
    for i in range(12):
        x[i] = x0[i]
    xt = np.empty(12)
    half = 0.5 * h
    sixth = h / 6.0
    for k in range(n):
        for i in range(12):
            out[k, i] = x[i]
        d0 = (dist[2 * k, 0], dist[2 * k, 1], dist[2 * k, 2], dist[2 * k, 3], dist[2 * k, 4], dist[2 * k, 5])
        j = 2 * k + 1
        dm = (dist[j, 0], dist[j, 1], dist[j, 2], dist[j, 3], dist[j, 4], dist[j, 5])
        j = 2 * k + 2
        d1 = (dist[j, 0], dist[j, 1], dist[j, 2], dist[j, 3], dist[j, 4], dist[j, 5])
        rk4_step_into(x, xt, u, d0, dm, d1, damping, gravity, h, half, sixth)
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])


def rk4_steps(
    x0: tuple[float, ...],
    u_applied: tuple[float, float, float, float],
    *,
    damping: tuple[float, ...],
    gravity_mps2: float,
    h_s: float,
    dist: np.ndarray,
    out: np.ndarray,
) -> tuple[float, ...]:
    """Advance ``out.shape[0]`` RK4 steps of ``h_s`` with inputs held; ``out[k]`` gets the state at step k.

    ``dist`` (2 n + 1, 6) holds the disturbance at every RK4 stage time ``t_0, t_0 + h/2, ..., t_0 + n h``.
    Returns the state after the last step.
    """
    return _rk4_steps(x0, u_applied, damping, gravity_mps2, h_s, dist, out)


def _probe(fn: object) -> list:
    x = tuple(0.1 * (i + 1) for i in range(12))
    dist = np.tile(np.array([0.1, -0.2, 0.3, 0.01, -0.02, 0.03]), (5, 1))
    out = np.empty((2, 12))
    return [fn(x, (10.0, 0.5, -0.3, 0.2), (0.01, 0.01, 0.01, 0.15, 0.15, 0.06), 9.8, 1e-3, dist, out), out]


jitcheck.verify(_rk4_steps, _probe, name="reference.sim")  # cached on this file only: check it compiles today's step


class Simulator:
    """One vehicle: ``step(controls)`` advances one physics step of ``1 / physics_hz`` seconds."""

    def __init__(
        self,
        *,
        params: VehicleParams,
        initial_state: tuple[float, ...] = HOVER_AT_ORIGIN,
        disturbance: Disturbance | None = None,
        physics_hz: int = 1000,
        integrator: str = "rk4",
        compiled: bool = True,
    ) -> None:
        if len(initial_state) != 12:
            raise ValueError(f"initial_state needs 12 entries, got {len(initial_state)}")
        if 1_000_000 % physics_hz:
            raise ValueError(f"physics_hz={physics_hz} must divide 1e6 (integer microsecond steps)")
        self.params = params
        self.physics_hz = physics_hz
        self.step_us = 1_000_000 // physics_hz
        self._h_s = 1.0 / physics_hz
        self._integrate = INTEGRATORS[integrator]
        # The compiled kernel implements RK4 only; other integrators (and compiled=False) take the reference path.
        self._compiled = compiled and integrator == "rk4"
        self._zeros: dict[int, np.ndarray] = {}
        self._scratch: dict[int, np.ndarray] = {}
        self._disturbance = disturbance if disturbance is not None else Disturbance()
        self._damping = params.damping()
        self._gravity = params.gravity_mps2
        self._bounds = params.input_bounds
        self.initial_state = tuple(float(v) for v in initial_state)
        self.reset()

    def reset(self) -> None:
        """Back to the initial state, unreleased, case time zero."""
        self.state = self.initial_state
        self.t_us = 0
        self.released = False
        self.applied = (0.0, 0.0, 0.0, 0.0)

    def release(self) -> None:
        """Start the case: from now on the dynamics act and case time runs."""
        self.released = True

    def applied_inputs(self, controls: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
        """What the motors deliver for normalised controls: ``u_M tanh(control)`` per channel."""
        b1, b2, b3, b4 = self._bounds
        c1, c2, c3, c4 = controls
        return (b1 * math.tanh(c1), b2 * math.tanh(c2), b3 * math.tanh(c3), b4 * math.tanh(c4))

    def step(self, controls: tuple[float, float, float, float]) -> None:
        """Advance one physics step with ``controls`` (normalised, held over the step)."""
        self.advance(controls, 1)

    def advance(
        self, controls: tuple[float, float, float, float], n_steps: int, out: np.ndarray | None = None
    ) -> None:
        """Advance ``n_steps`` physics steps with ``controls`` held; ``out[k]`` (if given) gets the state at the
        start of step k. Before release the state is held and case time does not run."""
        if not self.released:
            if out is not None:
                out[:n_steps] = self.state
            return
        applied = self.applied_inputs(controls)
        self.applied = applied
        h = self._h_s
        t0_s = self.t_us * 1e-6
        if self._compiled:
            dist = self._disturbance_samples(t0_s, n_steps)
            buf = out if out is not None else self._scratch_rows(n_steps)
            self.state = rk4_steps(
                self.state, applied, damping=self._damping, gravity_mps2=self._gravity, h_s=h, dist=dist, out=buf
            )
        else:
            dist_fn, damping, gravity = self._disturbance, self._damping, self._gravity

            def f(t_s: float, x: tuple[float, ...]) -> tuple[float, ...]:
                return derivative(x, applied, dist_fn(t_s), damping=damping, gravity_mps2=gravity)

            state = self.state
            for k in range(n_steps):
                if out is not None:
                    out[k] = state
                state = self._integrate(f, t0_s + k * h, state, h)
            self.state = state
        self.t_us += n_steps * self.step_us

    def _disturbance_samples(self, t0_s: float, n_steps: int) -> np.ndarray:
        """The disturbance at every RK4 stage time of the next ``n_steps`` steps, shape (2 n + 1, 6)."""
        h = self._h_s
        if not self._disturbance.active_between(t0_s, t0_s + n_steps * h):
            zeros = self._zeros.get(n_steps)
            if zeros is None:
                zeros = self._zeros[n_steps] = np.zeros((2 * n_steps + 1, 6))
            return zeros
        half = 0.5 * h
        return np.array([self._disturbance(t0_s + j * half) for j in range(2 * n_steps + 1)])

    def _scratch_rows(self, n_steps: int) -> np.ndarray:
        buf = self._scratch.get(n_steps)
        if buf is None:
            buf = self._scratch[n_steps] = np.empty((n_steps, 12))
        return buf

    def disturbance(self, t_s: float) -> tuple[float, ...]:
        """The injected disturbance at case time ``t_s``."""
        return self._disturbance(t_s)
