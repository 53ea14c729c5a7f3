"""Han's NLESO (Eq. 24-25) on a known channel: constant and ramp disturbances."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fc.estimation.eso import Eso, EsoGains, fal, linear_gains, prefilter_gain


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


# ---- the options for noisy measurements (per channel in ObserverConfig) -----------------------------------------
def _disturbance_step(gains: EsoGains, *, seconds: float, dt: float, d: float = 2.0) -> list[tuple[float, float]]:
    """x'' = d (a constant from t = 0), measured exactly; the ESO's z3 at each step."""
    eso = Eso(gains)
    eso.reset(y=0.0, rate=0.0)
    x = v = 0.0
    out = []
    for k in range(round(seconds / dt)):
        eso.step(x, 0.0, dt)
        x += dt * v + 0.5 * dt * dt * d  # exact for a constant acceleration
        v += dt * d
        out.append(((k + 1) * dt, eso.z3))
    return out


def test_linear_gains_put_the_three_error_poles_at_minus_w() -> None:
    w = 30.0
    b1, b2, b3 = linear_gains(w)
    assert (b1, b2, b3) == (90.0, 2700.0, 27000.0)
    error_dynamics = np.array([[-b1, 1.0, 0.0], [-b2, 0.0, 1.0], [-b3, 0.0, 0.0]])  # A - L C of the ESO
    poles = np.linalg.eigvals(error_dynamics)
    assert np.allclose(poles, -w, atol=0.05 * w)  # a triple root: eigvals resolve it to ~1e-5 relative
    assert np.allclose(np.poly(error_dynamics), np.poly([-w, -w, -w]), rtol=1e-12)


def test_linear_eso_step_response_is_the_analytic_triple_pole_response() -> None:
    """z3 after a disturbance step D: Z3/D = w^3 / (s (s + w)^3), i.e. D (1 - e^-wt (1 + wt + (wt)^2 / 2))."""
    w, d, dt = 20.0, 2.0, 1e-4
    run = _disturbance_step(EsoGains.linear(w), seconds=0.6, dt=dt, d=d)
    worst = 0.0
    for t, z3 in run:
        wt = w * t
        expected = d * (1.0 - math.exp(-wt) * (1.0 + wt + 0.5 * wt * wt))
        worst = max(worst, abs(z3 - expected))
    assert worst < 0.01 * d  # forward Euler at 10 kHz against the continuous answer
    t63 = next(t for t, z3 in run if z3 >= 0.5 * d)
    assert t63 == pytest.approx(2.674 / w, rel=0.02)  # the median of a Gamma(3, 1/w): 2.674 / w


def test_inside_delta_han_eso_is_the_linear_eso_with_gains_beta_delta_to_alpha_minus_one() -> None:
    delta = 0.5  # wide enough that every error of this run stays inside
    han = Eso(EsoGains(delta=delta))
    b = han.gains
    slopes = han.fal_slopes
    assert slopes == pytest.approx((delta ** (b.alpha1 - 1), delta ** (b.alpha2 - 1), delta ** (b.alpha3 - 1)))
    lin = Eso(EsoGains(beta1=b.beta1 * slopes[0], beta2=b.beta2 * slopes[1], beta3=b.beta3 * slopes[2],
                       alpha1=1.0, alpha2=1.0, alpha3=1.0))
    rng = np.random.default_rng(5)
    for _ in range(500):
        y, a = float(rng.normal(scale=0.01)), float(rng.normal())
        han.step(y, a, 0.002)
        lin.step(y, a, 0.002)
        assert abs(han.e) <= delta
        assert (han.z1, han.z2, han.z3) == pytest.approx((lin.z1, lin.z2, lin.z3), rel=1e-9, abs=1e-12)


def test_prefilter_is_the_exact_first_order_lag_of_y() -> None:
    tau, dt = 0.01, 0.002
    eso = Eso(EsoGains.linear(10.0, prefilter_tau_s=tau))
    eso.reset(y=0.0)
    for n in range(1, 30):
        eso.step(1.0, 0.0, dt)  # a unit step in y
        assert eso.y_f == pytest.approx(1.0 - math.exp(-n * dt / tau), rel=1e-12)
    assert prefilter_gain(tau, dt) == pytest.approx(1.0 - math.exp(-0.2))


def test_prefilter_cuts_white_measurement_noise_in_the_disturbance_estimate() -> None:
    """The point of the option: with 5 mm white noise on y at 500 Hz, a 10 ms prefilter lowers the spread of z3
    of a 60 rad/s linear ESO to about half (0.53 measured; the filter's corner, 100 rad/s, sits near w)."""
    def spread(tau: float) -> float:
        eso = Eso(EsoGains.linear(60.0, prefilter_tau_s=tau))
        eso.reset(y=0.0)
        rng = np.random.default_rng(9)
        z3 = []
        for _ in range(5000):
            eso.step(float(rng.normal(scale=0.005)), 0.0, 0.002)
            z3.append(eso.z3)
        return float(np.std(z3[1000:]))

    ratio = spread(0.01) / spread(0.0)
    assert 0.4 < ratio < 0.65
