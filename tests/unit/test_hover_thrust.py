"""PX4's hover thrust estimator (fc.estimation.hover_thrust) against closed forms, and in the cascade's tick."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.cascade import update as cascade_update

from fc.config import load_config
from fc.control import kernel as k
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.estimation.hover_thrust import VALID_HYSTERESIS_S, hover_range, hte_fuse, noise_scale

G = 9.8
H0 = 0.25  # the model's hover thrust: MDL_G / LIM_THR_MAX = 9.8 / 39.2
DT = 0.01  # the position loop's period: the estimator fuses once per position tick


def _run(acc: np.ndarray, thrust: float, *, h: float = H0, var: float = 0.01) -> list[tuple[float, ...]]:
    """PX4's start (HTE_HT_ERR_INIT 0.1, acceleration noise variance 5) and defaults (HTE_HT_NOISE, gate 3)."""
    lo, hi = hover_range(H0, 0.2)
    state = (h, var, 5.0, 0.0, 0.0)
    out = []
    for a in acc:
        *kept, ratio = hte_fuse(*state, float(a), thrust, DT, 0.0036, 3.0, 1.0, lo, hi, G)
        state = tuple(kept)
        out.append((*state, ratio))
    return out


def test_a_constant_mass_error_is_learnt_to_the_true_hover_thrust() -> None:
    """A vehicle 1.3x its model's mass hovering: the thrust that holds it is 1.3 x 0.25 and its acceleration is
    zero. The estimate reaches it within 1e-3 in 1 s (100 fusions) and 1e-4 in 5 s; its variance falls below
    PX4's validity threshold (1e-3) within 5 fusions (50 ms)."""
    truth = 1.3 * H0
    out = _run(np.zeros(500), truth)
    assert abs(out[99][0] - truth) < 1e-3
    assert abs(out[499][0] - truth) < 1e-4
    assert out[4][1] < 1e-3
    assert all(r[5] < 1.0 for r in out)  # every measurement passed the gate


def test_the_estimate_of_a_noisy_acceleration_is_within_its_own_three_sigma() -> None:
    """2 m/s^2 RMS of acceleration noise (the z observer's at 15 mm of position noise): after 5 s the estimate is
    within 3 sigma of its own variance of the truth, under 1.5 % of it, and the learnt noise variance is 4 +- 1."""
    truth = 1.3 * H0
    rng = np.random.default_rng(7)
    out = _run(rng.normal(0.0, 2.0, 1000), truth)
    h, var, acc_var = out[-1][0], out[-1][1], out[-1][2]
    assert abs(h - truth) < 3.0 * math.sqrt(var)
    assert abs(h - truth) < 0.015 * truth
    assert acc_var == pytest.approx(4.0, abs=1.0)


def test_an_outlier_is_gated_and_a_lasting_offset_bumps_the_variance() -> None:
    """After convergence one acceleration far outside the gate (30 m/s^2) changes nothing; a lasting offset the
    gate rejects (the hover thrust moved) raises the variance once the low-passed test ratio passes 0.2."""
    truth = 1.3 * H0
    out = _run(np.zeros(300), truth)
    h, var = out[-1][0], out[-1][1]
    lo, hi = hover_range(H0, 0.2)
    state = out[-1][:5]
    h1, var1, *_, ratio = hte_fuse(*state, 30.0, truth, DT, 0.0036, 3.0, 1.0, lo, hi, G)
    assert ratio > 1.0 and h1 == h and var1 == pytest.approx(var + (0.0036 * DT) ** 2, rel=1e-12)
    bumped = False
    for _ in range(300):
        before = state[1]
        *kept, ratio = hte_fuse(*state, 30.0, truth, DT, 0.0036, 3.0, 1.0, lo, hi, G)
        state = tuple(kept)
        bumped |= ratio > 1.0 and state[1] > before + 2.0 * (0.0036 * DT) ** 2
    assert bumped


def test_the_measurement_noise_rises_above_the_speed_thresholds() -> None:
    assert noise_scale(3.0, 1.0, 10.0, 2.0) == 1.0
    assert noise_scale(12.0, 1.0, 10.0, 2.0) == 3.0
    assert noise_scale(3.0, -4.5, 10.0, 2.0) == 3.5
    assert hover_range(0.25, 0.2) == (pytest.approx(0.05), pytest.approx(0.45))
    assert hover_range(0.5, 0.4) == (pytest.approx(0.1), 0.9)  # PX4's clamps: [0, 0.8] and [0.2, 0.9]


def _hover(mass_scale: float, *, enabled: bool, seconds: float = 6.0) -> tuple[Cascade, float]:
    """The cascade hovering a level point mass ``mass_scale`` x its model at 1 kHz (the loops at their rates, the
    robust observers): ``z'' = U1 / mass_scale - g`` stepped at the observers' 500 Hz, the attitude held level.
    Returns the cascade and the height."""
    config = load_config(overrides={
        "observer": {"bandwidth_radps": [30.0, 30.0, 30.0, 150.0, 150.0, 30.0], "compensation": [1, 1, 1, 0, 0, 1]},
        "attitude": {"kp": [196.0, 196.0, 5.0], "kd": [28.0, 28.0, 5.0]},
        "hover_thrust": {"enabled": enabled}})
    cascade = Cascade(config)
    sp = Setpoint(pos=(0.0, 0.0, 0.0))
    z = vz = 0.0
    for i in range(int(seconds * 500)):
        cascade_update(cascade, i * 2000, Measurement((0.0, 0.0, z), (0.0, 0.0, vz), (0.0, 0.0, 0.0),
                                                      (0.0, 0.0, 0.0)), sp)
        vz += (cascade.u_clip[0] / mass_scale - G) * 2e-3
        z += vz * 2e-3
    return cascade, z


def test_the_cascade_learns_the_hover_thrust_and_moves_the_shortfall_out_of_the_z_observer() -> None:
    """Hovering 1.3x heavier than its model: without the estimator the z observer holds the 0.3 g shortfall;
    with it the estimate reaches the true hover thrust (1.3 x 0.25) within 0.5 % in 6 s, the loops' thrust scale
    is u_M h / g, the z observer's estimate is back near zero and the height held within 1 mm."""
    off, _ = _hover(1.3, enabled=False)
    assert off.disturbance_estimates[2] == pytest.approx(-G * 0.3, abs=0.02)
    on, z = _hover(1.3, enabled=True)
    h, var, scale = on.hover_thrust
    assert h == pytest.approx(1.3 * H0, rel=5e-3)
    assert scale == pytest.approx(39.2 * h / G, rel=1e-12)
    assert var < 1e-3
    assert abs(on.disturbance_estimates[2]) < 0.05
    assert abs(z) < 1e-3


def test_the_scale_follows_the_estimate_only_once_it_has_been_valid_for_two_seconds() -> None:
    """PX4's validity hysteresis: the thrust scale stays the model's (1) for the first 2 s of valid estimate."""
    early, _ = _hover(1.3, enabled=True, seconds=VALID_HYSTERESIS_S - 0.2)
    assert early.hover_thrust[2] == pytest.approx(1.0, abs=1e-12)
    assert early.hover_thrust[0] == pytest.approx(1.3 * H0, rel=0.02)


def test_on_the_ground_the_estimator_fuses_nothing() -> None:
    cascade, _ = _hover(1.3, enabled=True, seconds=0.5)
    before = cascade.hover_thrust
    meas = Measurement((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    for i in range(250, 300):
        cascade.reset_observers(meas)
        cascade_update(cascade, i * 2000, meas, Setpoint(pos=(0.0, 0.0, 0.0)))
    assert cascade.hover_thrust[:2] == before[:2]
    assert cascade.arrays[k.S_HT_VALID_S] == 0.0
