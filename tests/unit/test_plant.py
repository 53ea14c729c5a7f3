"""The plant against what can be known exactly: equilibrium, closed-form decay, RK4's order, saturation."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.closed_forms import hover_thrust_mps2
from reference.integrate import euler_step, rk4_step
from reference.sim import Simulator

from simlink.plant import VehicleParams, actuator, derivative

P = VehicleParams()
DAMPING = P.damping()


def hover_controls(params: VehicleParams = P) -> tuple[float, float, float, float]:
    """Normalised controls whose tanh image is exactly g."""
    return (hover_thrust_mps2(params) / params.thrust_max_mps2, 0.0, 0.0, 0.0)


def test_hover_is_an_equilibrium() -> None:
    state = (1.0, -2.0, 3.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    applied = actuator((hover_thrust_mps2(P), 0.0, 0.0, 0.0), bounds=P.input_bounds)
    dx = derivative(state, applied, (0.0,) * 6, damping=DAMPING, gravity_mps2=P.gravity_mps2)
    assert max(abs(v) for v in dx) < 1e-12
    sim = Simulator(params=P, initial_state=state)
    sim.release()
    sim.advance(hover_controls(), 2000)
    assert max(abs(a - b) for a, b in zip(sim.state, state)) < 1e-10


@pytest.mark.parametrize("compiled", [True, False])
def test_free_decay_under_drag_matches_closed_form(compiled: bool) -> None:
    v0 = (2.0, -1.0, 0.5)
    w0 = (0.3, -0.2, 0.4)
    state = (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, *v0, *w0)
    # Rotating at constant rates the attitude drifts; use a tiny rate so thrust stays vertical to 1e-3,
    # and check translation with the rates zero, rotation with the translation zero.
    sim = Simulator(params=P, initial_state=(0.0,) * 6 + (*v0, 0.0, 0.0, 0.0), compiled=compiled)
    sim.release()
    t = 3.0
    sim.advance(hover_controls(), round(t * 1000))
    for i in range(3):
        c = DAMPING[i]
        assert sim.state[6 + i] == pytest.approx(v0[i] * math.exp(-c * t), abs=1e-10)
        assert sim.state[i] == pytest.approx(v0[i] / c * (1.0 - math.exp(-c * t)), abs=1e-9)
    sim = Simulator(params=P, initial_state=(0.0,) * 9 + w0, compiled=compiled)
    sim.release()
    sim.advance((0.0, 0.0, 0.0, 0.0), round(t * 1000))
    for i in range(3):
        c = DAMPING[3 + i]
        assert sim.state[9 + i] == pytest.approx(w0[i] * math.exp(-c * t), abs=1e-10)
        assert sim.state[3 + i] == pytest.approx(w0[i] / c * (1.0 - math.exp(-c * t)), abs=1e-9)
    del state


def _flight(h: float, step: object) -> tuple[float, ...]:
    applied = (14.0, 3.0, -2.0, 1.0)

    def f(t: float, x: tuple[float, ...]) -> tuple[float, ...]:
        d = (0.5 * math.sin(3 * t), 0.0, 1.0, 0.2 * math.cos(2 * t), 0.0, 0.0)
        return derivative(x, applied, d, damping=DAMPING, gravity_mps2=P.gravity_mps2)

    x = (0.0, 1.0, 0.0, 0.1, -0.1, 0.2, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    n = round(0.5 / h)
    for k in range(n):
        x = step(f, k * h, x, h)  # type: ignore[operator]
    return x


def test_rk4_converges_at_fourth_order_and_euler_at_first() -> None:
    reference = np.array(_flight(1e-4, rk4_step))
    errors = {h: np.max(np.abs(np.array(_flight(h, rk4_step)) - reference)) for h in (0.02, 0.01)}
    order = math.log2(errors[0.02] / errors[0.01])
    assert 3.7 < order < 4.3, order
    e_errors = {h: np.max(np.abs(np.array(_flight(h, euler_step)) - reference)) for h in (0.002, 0.001)}
    assert 0.8 < math.log2(e_errors[0.002] / e_errors[0.001]) < 1.2


def test_compiled_kernel_matches_reference_integrator() -> None:
    start = (0.0, 1.0, 0.0, 0.1, -0.1, 0.2, 1.0, 0.0, 0.0, 0.5, 0.0, -0.3)
    from simlink.disturbance import Disturbance, HalfSine

    dist = Disturbance((HalfSine(channel="z", start_s=0.1, end_s=0.4, amplitude=3.0),
                        HalfSine(channel="roll", start_s=0.0, end_s=0.3, amplitude=-2.0)))
    runs = []
    for compiled in (True, False):
        sim = Simulator(params=P, initial_state=start, disturbance=dist, compiled=compiled)
        sim.release()
        for k in range(250):
            sim.advance((0.4, 0.002 * math.sin(k), -0.001, 0.0005), 2)
        runs.append(np.array(sim.state))
    assert np.max(np.abs(runs[0] - runs[1])) < 1e-12


def test_saturation_bound_and_eq5() -> None:
    """``actuator`` (Eq. 3) swept over +-5 u_M in every channel with the vehicle's own bounds, against the closed
    forms: its image stays inside +-u_M, is odd and strictly increasing with slope 1 at 0 (g(u) = u - u^3 /
    (3 u_M^2) + O(u^5)); its distance to the hard clip, D(u) = |clip(u) - g(u)|, is u - u_M tanh(u / u_M)
    inside the band and u_M (1 - tanh(|u| / u_M)) outside, rises to Eq. 5's bound u_M (1 - tanh 1) at
    |u| = u_M and falls after, never above it."""
    bounds = P.input_bounds
    n = 4001  # odd: includes 0 and +-u_M exactly (the sweep is in steps of u_M / 400)
    for ch, bound in enumerate(bounds):
        u = np.arange(-(n // 2), n // 2 + 1) * (bound / 400.0)  # exactly symmetric
        g = np.empty(n)
        for k, uk in enumerate(u):
            controls = [0.0, 0.0, 0.0, 0.0]
            controls[ch] = float(uk)
            g[k] = actuator(tuple(controls), bounds=bounds)[ch]  # type: ignore[arg-type]
        assert np.all(np.abs(g) < bound)
        assert np.all(np.diff(g) > 0.0)
        np.testing.assert_array_equal(g, -g[::-1])  # odd
        small = np.abs(u) <= 0.01 * bound
        np.testing.assert_allclose(g[small], u[small] - u[small] ** 3 / (3.0 * bound**2), rtol=0, atol=1e-9 * bound)
        dev = np.abs(np.clip(u, -bound, bound) - g)
        inside = np.abs(u) <= bound
        au = np.abs(u)
        closed = np.where(inside, au - bound * np.tanh(au / bound), bound * (1.0 - np.tanh(au / bound)))
        np.testing.assert_allclose(dev, closed, rtol=1e-9, atol=1e-12 * bound)
        eq5 = bound * (1.0 - math.tanh(1.0))
        assert dev.max() <= eq5 * (1.0 + 1e-12)
        assert au[np.argmax(dev)] == pytest.approx(bound, rel=1e-12)  # attained at |u| = u_M
        assert dev.max() == pytest.approx(eq5, rel=1e-12)
        half = n // 2
        assert np.all(np.diff(dev[half:][inside[half:]]) > 0.0)  # rising inside the band
        assert np.all(np.diff(dev[half:][~inside[half:]]) < 0.0)  # falling outside it


def test_unreleased_plant_holds_its_initial_state() -> None:
    start = (0.0, 1.0, 0.0) + (0.0,) * 9
    sim = Simulator(params=P, initial_state=start)
    sim.advance((0.0, 0.0, 0.0, 0.0), 100)
    assert sim.state == start and sim.t_us == 0
    sim.release()
    sim.advance((0.0, 0.0, 0.0, 0.0), 100)
    assert sim.t_us == 100_000
    assert sim.state[2] == pytest.approx(-0.5 * P.gravity_mps2 * 0.1**2, rel=1e-2)  # free fall
