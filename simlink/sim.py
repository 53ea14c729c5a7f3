"""The plant as a stepped object: state, simulated time, actuator model and disturbance; no I/O, no clock.

Time is an integer count of microseconds of *case time* (zero when the vehicle is released). Before release
the plant holds the vehicle at its initial state (DECISIONS.md: the paper's cases start without ground contact).
Controls arrive normalised, ``control_i = U_i / u_M_i`` in [-1, 1] (the flight controller has already clipped
them); the plant applies ``u_M tanh(U / u_M)`` (Eq. 3) and integrates with the inputs held over the step.
"""

from __future__ import annotations

import math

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
        if not self.released:
            return
        applied = self.applied_inputs(controls)
        self.applied = applied
        dist = self._disturbance
        damping = self._damping
        gravity = self._gravity
        t0_s = self.t_us * 1e-6

        def f(t_s: float, x: tuple[float, ...]) -> tuple[float, ...]:
            return derivative(x, applied, dist(t_s), damping=damping, gravity_mps2=gravity)

        self.state = self._integrate(f, t0_s, self.state, self._h_s)
        self.t_us += self.step_us

    def disturbance(self, t_s: float) -> tuple[float, ...]:
        """The injected disturbance at case time ``t_s``."""
        return self._disturbance(t_s)
