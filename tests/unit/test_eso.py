"""Han's NLESO (Eq. 24-25) on a known channel: constant and ramp disturbances."""

from __future__ import annotations

import math

import pytest

from fc.estimation.eso import Eso, EsoGains, fal


def test_fal_is_odd_continuous_and_linear_inside_delta() -> None:
    delta = 0.01
    for alpha in (1.0, 0.5, 0.25):
        assert fal(0.0, alpha, delta) == 0.0
        assert fal(-0.3, alpha, delta) == -fal(0.3, alpha, delta)
        inside = fal(delta, alpha, delta)
        outside = fal(delta * (1 + 1e-9), alpha, delta)
        assert inside == pytest.approx(outside, rel=1e-6)
        assert fal(0.5 * delta, alpha, delta) == pytest.approx(0.5 * delta ** alpha)
    assert fal(4.0, 0.5, 0.01) == pytest.approx(2.0)


def _run(disturbance: object, *, seconds: float, dt: float = 0.002) -> list[tuple[float, float, float]]:
    """A channel x'' = a - c x' + d(t), simulated finely; the ESO sampled at ``dt`` (500 Hz)."""
    c = 0.153
    eso = Eso(EsoGains(damping_per_s=c))
    eso.reset(y=0.0, rate=0.0)
    x, v, a = 0.0, 0.0, 0.0
    sub = 20
    h = dt / sub
    out = []
    for k in range(round(seconds / dt)):
        t = k * dt
        a = -2.0 * x - 1.5 * v  # some known input the observer is told about
        eso.step(x, a, dt)
        for j in range(sub):
            d = disturbance(t + j * h)  # type: ignore[operator]
            acc = a - c * v + d
            x += h * v + 0.5 * h * h * acc
            v += h * acc
        out.append((t + dt, eso.z3, disturbance(t + dt)))  # type: ignore[operator]
    return out


def test_eso_converges_on_a_constant_disturbance() -> None:
    run = _run(lambda t: 3.0, seconds=2.0)
    t_settle = next(t for t, z3, d in run if abs(z3 - d) < 0.1 * 3.0)
    assert t_settle < 0.2
    assert all(abs(z3 - 3.0) < 0.01 for t, z3, _ in run if t > 1.0)


def test_eso_tracks_a_ramp_disturbance_with_bounded_lag() -> None:
    rate = 2.0  # m/s^3
    run = _run(lambda t: rate * t, seconds=3.0)
    late = [abs(z3 - d) for t, z3, d in run if t > 1.5]
    assert max(late) < 0.05 * rate  # a type-1 observer: a small constant lag behind the ramp
    assert max(late) > 1e-5  # and not zero: a ramp cannot be followed without lag by this ESO


def test_filtered_velocity_output_estimates_the_disturbance_too() -> None:
    # Eq. 22-24's reading: y is the low-passed velocity. With Table 3's gains its linearised poles sit near
    # 700 rad/s, beyond what forward Euler at 500 Hz holds (it limit-cycles there), so run it at 5 kHz.
    eso = Eso(EsoGains(output="filtered_velocity", tau_s=0.02))
    eso.reset(y=0.0, rate=0.0)
    v, lpf, dt = 0.0, 0.0, 0.0002
    for _ in range(15000):
        eso.step(lpf, 0.0, dt)
        v += dt * 1.0  # d = 1, a = 0, no damping
        lpf += (1 - math.exp(-dt / 0.02)) * (v - lpf)
    assert eso.z3 == pytest.approx(1.0, abs=1e-3)
    assert eso.z2 == pytest.approx(v, abs=1e-3)
    with pytest.raises(ValueError, match="output"):
        Eso(EsoGains(output="bogus"))
