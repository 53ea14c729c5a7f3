"""The plant as a stepped object: state, simulated time, actuator model and disturbance; no I/O, no clock.

Time is an integer count of microseconds of *case time* (zero when the vehicle is released). Before release
the plant holds the vehicle at its initial state (DECISIONS.md: the paper's cases start without ground contact).
Controls arrive normalised, ``control_i = U_i / u_M_i`` in [-1, 1] (the flight controller has already clipped
them); the plant applies ``u_M tanh(U / u_M)`` (Eq. 3) and integrates with the inputs held over the step.
"""

from __future__ import annotations

import math

import numpy as np

from simlink import fast
from simlink.disturbance import Disturbance
from simlink.integrate import INTEGRATORS
from simlink.plant import VehicleParams, derivative

HOVER_AT_ORIGIN: tuple[float, ...] = (0.0,) * 12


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
            self.state = fast.rk4_steps(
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
