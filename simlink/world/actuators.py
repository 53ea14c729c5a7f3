"""Actuators: per control a first-order lag with time constant tau, an optional rate limit, then ``u_M tanh``.

The lag acts on the normalised command ``c = U / u_M`` the flight controller sends; its state ``a`` (one per
control, the motors' delivered command) is advanced once per physics step of ``h`` seconds by the exact
discretisation of ``da/dt = (c - a) / tau`` with ``c`` held over the step: ``a' = c + (a - c) exp(-h / tau)``;
the rate limit clips the change to ``rate_limit * h``. The plant then applies ``u_M tanh(a')`` over the step
(Eq. 3). ``tau = 0`` and no rate limit is today's instant actuator, bit for bit.
"""

from __future__ import annotations

import math

import numpy as np

from simlink.world.config import ActuatorsConfig


def lag_coefficients(config: ActuatorsConfig, *, h_s: float) -> tuple[np.ndarray, np.ndarray]:
    """``(decay, max_step)`` per control: ``exp(-h / tau)`` (0 for tau = 0) and ``rate_limit * h`` (inf: none)."""
    decay = np.array([math.exp(-h_s / tau) if tau > 0.0 else 0.0 for tau in config.tau_s])
    limits = config.rate_limit_per_s
    max_step = np.full(4, np.inf) if limits is None else np.array([r * h_s for r in limits])
    return decay, max_step


def lag_step(a, c, decay, max_step):
    """One physics step of one control's lag: ``a`` the state, ``c`` the held command. Plain float math
    (``simlink.world.kernel`` compiles this very source)."""
    target = c + (a - c) * decay
    step = target - a
    if step > max_step:
        return a + max_step
    if step < -max_step:
        return a - max_step
    return target


class Actuators:
    """The four lags as a small stateful piece: ``reset(controls)``, ``step(controls) -> delivered``."""

    def __init__(self, config: ActuatorsConfig, *, h_s: float) -> None:
        self.config = config
        self.decay, self.max_step = lag_coefficients(config, h_s=h_s)
        self.state = np.zeros(4)

    def reset(self, controls: tuple[float, ...] = (0.0, 0.0, 0.0, 0.0)) -> None:
        """Motors at ``controls`` (the vehicle is held, motors spinning, until release)."""
        self.state[:] = controls

    def step(self, controls: tuple[float, ...]) -> np.ndarray:
        """Advance one physics step with ``controls`` held; the delivered normalised commands."""
        for i in range(4):
            self.state[i] = lag_step(self.state[i], controls[i], self.decay[i], self.max_step[i])
        return self.state.copy()
