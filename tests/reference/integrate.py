"""Fixed-step integrators over tuples of floats (the tests' reference for the compiled RK4).

``f(t_s, x) -> dx/dt`` is any pure derivative; the step size ``h_s`` is passed in. Tuples of plain floats
beat numpy arrays by an order of magnitude on a 12-state problem (numpy's per-call overhead dominates).
"""

from __future__ import annotations

from collections.abc import Callable

Vector = tuple[float, ...]
Derivative = Callable[[float, Vector], Vector]


def rk4_step(f: Derivative, t_s: float, x: Vector, h_s: float) -> Vector:
    """One classical fourth-order Runge-Kutta step from ``t_s`` to ``t_s + h_s``."""
    half = 0.5 * h_s
    k1 = f(t_s, x)
    k2 = f(t_s + half, tuple([a + half * b for a, b in zip(x, k1)]))
    k3 = f(t_s + half, tuple([a + half * b for a, b in zip(x, k2)]))
    k4 = f(t_s + h_s, tuple([a + h_s * b for a, b in zip(x, k3)]))
    sixth = h_s / 6.0
    return tuple([a + sixth * (b + 2.0 * (c + e) + k) for a, b, c, e, k in zip(x, k1, k2, k3, k4)])


def euler_step(f: Derivative, t_s: float, x: Vector, h_s: float) -> Vector:
    """One explicit Euler step (first order; for comparison and tests)."""
    return tuple([a + h_s * b for a, b in zip(x, f(t_s, x))])


INTEGRATORS: dict[str, Callable[[Derivative, float, Vector, float], Vector]] = {
    "rk4": rk4_step,
    "euler": euler_step,
}
