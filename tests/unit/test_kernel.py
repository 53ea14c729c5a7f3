"""The compiled cascade tick (fc.control.kernel) against its own plain-Python source and the reference ESO."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.cascade import update as cascade_update

from fc.config import load_config
from fc.control import kernel as k
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.control.position import invert_virtual_inputs
from fc.estimation.eso import Eso, EsoGains

ALL = k.POS_DUE | k.ATT_DUE | k.OBS_DUE


def _params(overrides: dict | None = None) -> np.ndarray:
    return Cascade(load_config(None, overrides=overrides))._p.copy()


@pytest.mark.parametrize("overrides", [None, {"observer": {"enabled": False}}, {"attitude": {"feedforward": True}},
                                       {"attitude": {"feedforward": True, "feedforward_source": "reference"}},
                                       {"observer": {"output": "filtered_velocity"}},
                                       {"attitude": {"feedforward": True, "feedforward_source": "reference",
                                                     "feedforward_acceleration": True},
                                        "hover_thrust": {"enabled": True}}])
def test_compiled_tick_equals_its_python_source_bit_for_bit(overrides: dict | None) -> None:
    """Also catches a stale numba cache after an edit of the math modules the kernel calls."""
    p = _params(overrides)
    rng = np.random.default_rng(11)
    s_jit, s_py = np.zeros(k.S_SIZE), np.zeros(k.S_SIZE)
    for s in (s_jit, s_py):
        k.reset_hover_thrust(s, p)  # the estimator's start (Cascade.reset)
    for n in range(400):
        flags = int(rng.integers(1, 16))
        ov = tuple(rng.normal(size=3))
        meas, sp = rng.normal(size=12) * 0.5, rng.normal(size=11)
        out_jit = k.tick(s_jit, p, flags, *ov, meas, sp)
        out_py = k.cascade_tick(s_py, p, flags, *ov, meas, sp)
        assert out_jit == out_py, n
        assert np.array_equal(s_jit, s_py), n


def test_kernel_observers_step_like_six_reference_esos() -> None:
    """With every loop due each tick, the kernel's observers follow six ``Eso`` objects fed the same inputs."""
    config = load_config(None)
    p = _params()
    obs = config.observer
    damping = config.model.damping_per_s()
    refs = [Eso(EsoGains(beta1=obs.beta[0], beta2=obs.beta[1], beta3=obs.beta[2], alpha1=obs.alpha[0],
                         alpha2=obs.alpha[1], alpha3=obs.alpha[2], delta=obs.delta, damping_per_s=damping[i]))
            for i in range(6)]
    s = np.zeros(k.S_SIZE)
    rng = np.random.default_rng(3)
    dt = 1.0 / config.rates.observer_hz
    for _ in range(300):
        meas = rng.normal(size=12) * 0.2
        meas[8] = 0.0  # yaw near zero: the kernel's unwrapped yaw equals the measurement
        k.tick(s, p, ALL, 0.0, 0.0, 0.0, meas, rng.normal(size=11))
        u = s[k.S_U_CLIP:k.S_U_CLIP + 4]
        phi, theta, psi = meas[6], meas[7], meas[8]
        known = (u[0] * (np.cos(phi) * np.sin(theta) * np.cos(psi) + np.sin(phi) * np.sin(psi)),
                 u[0] * (np.cos(phi) * np.sin(theta) * np.sin(psi) - np.sin(phi) * np.cos(psi)),
                 u[0] * np.cos(phi) * np.cos(theta) - config.model.gravity_mps2, u[1], u[2], u[3])
        outputs = (meas[0], meas[1], meas[2], phi, theta, psi)
        for i, ref in enumerate(refs):
            ref.step(float(outputs[i]), float(known[i]), dt)
            assert (s[k.S_Z1 + i], s[k.S_Z2 + i], s[k.S_Z3 + i]) == pytest.approx((ref.z1, ref.z2, ref.z3),
                                                                                   rel=1e-12, abs=1e-12)


def test_cascade_accepts_integer_inputs_without_a_new_compiled_signature() -> None:
    cascade = Cascade(load_config(None))
    k.warm_up()
    before = len(k.tick.signatures)
    meas = Measurement((0, 0, 1), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    out = cascade_update(cascade, 0, meas, Setpoint((1, 0, 1)))
    assert all(isinstance(x, float) for x in out)
    assert len(k.tick.signatures) == before


OPTIONS = {"observer": {"bandwidth_radps": [30.0, 30.0, 20.0, 0.0, 60.0, 0.0],
                        "delta_per_channel": [0.0, 0.0, 0.0, 0.05, 0.0, 0.02],
                        "prefilter_tau_s": [0.005, 0.0, 0.01, 0.002, 0.0, 0.0]}}


def test_compiled_tick_equals_its_python_source_with_the_per_channel_observer_options() -> None:
    p = _params(OPTIONS)
    rng = np.random.default_rng(12)
    s_jit, s_py = np.zeros(k.S_SIZE), np.zeros(k.S_SIZE)
    for n in range(400):
        flags = int(rng.integers(1, 16))
        ov = tuple(rng.normal(size=3))
        meas, sp = rng.normal(size=12) * 0.5, rng.normal(size=11)
        assert k.tick(s_jit, p, flags, *ov, meas, sp) == k.cascade_tick(s_py, p, flags, *ov, meas, sp), n
        assert np.array_equal(s_jit, s_py), n


def test_kernel_observers_follow_reference_esos_with_per_channel_options() -> None:
    """Per channel: the linear ESO's beta = 3w, 3w^2, w^3, its own delta and prefilter, as ``Eso`` has them."""
    config = load_config(None, overrides=OPTIONS)
    obs = config.observer
    damping = config.model.damping_per_s()
    assert obs.channel_gains(0) == ((90.0, 2700.0, 27000.0), (1.0, 1.0, 1.0), 0.01)
    assert obs.channel_gains(3) == ((100.0, 950.0, 6800.0), (1.0, 0.5, 0.25), 0.05)
    refs = []
    for i in range(6):
        beta, alpha, delta = obs.channel_gains(i)
        refs.append(Eso(EsoGains(beta1=beta[0], beta2=beta[1], beta3=beta[2], alpha1=alpha[0], alpha2=alpha[1],
                                 alpha3=alpha[2], delta=delta, damping_per_s=damping[i],
                                 prefilter_tau_s=obs.prefilter_tau_s[i])))
    cascade = Cascade(config)
    meas0 = Measurement((0.1, -0.2, 0.3), (0.0, 0.0, 0.0), (0.01, -0.02, 0.0), (0.0, 0.0, 0.0))
    cascade.reset(meas0)
    for i, ref in enumerate(refs):
        ref.reset(y=(*meas0.pos, *meas0.att)[i])
    s, p = cascade._s, cascade._p
    rng = np.random.default_rng(4)
    dt = 1.0 / config.rates.observer_hz
    for _ in range(300):
        meas = rng.normal(size=12) * 0.05
        meas[8] = 0.0
        k.tick(s, p, ALL, 0.0, 0.0, 0.0, meas, rng.normal(size=11))
        u = s[k.S_U_CLIP:k.S_U_CLIP + 4]
        phi, theta = meas[6], meas[7]
        known = (u[0] * np.cos(phi) * np.sin(theta), -u[0] * np.sin(phi),
                 u[0] * np.cos(phi) * np.cos(theta) - config.model.gravity_mps2, u[1], u[2], u[3])
        outputs = (meas[0], meas[1], meas[2], phi, theta, 0.0)
        for i, ref in enumerate(refs):
            ref.step(float(outputs[i]), float(known[i]), dt)
            assert (s[k.S_Z1 + i], s[k.S_Z2 + i], s[k.S_Z3 + i]) == pytest.approx((ref.z1, ref.z2, ref.z3),
                                                                                   rel=1e-9, abs=1e-9)


def test_paper_default_parameters_are_the_shared_table3_gains_on_every_channel() -> None:
    """Zeros in the per-channel options keep the paper's observer: same beta, alpha, delta on all six, no prefilter."""
    p = _params()
    assert np.array_equal(p[k.P_BETA:k.P_BETA + 18], np.tile([100.0, 950.0, 6800.0], 6))
    assert np.array_equal(p[k.P_ALPHA:k.P_ALPHA + 18], np.tile([1.0, 0.5, 0.25], 6))
    assert np.array_equal(p[k.P_DELTA:k.P_DELTA + 6], np.full(6, 0.01))
    assert not p[k.P_PF_GAIN:k.P_PF_GAIN + 6].any()


def test_the_first_tilt_reference_after_a_reset_feeds_no_rate_forward() -> None:
    """The attitude feed-forward is the tilt reference's change over one position period; the first position tick
    after a reset has no earlier reference, so it feeds forward nothing (the helix's first tilt reference, 44 deg
    from the zeros a reset leaves, would otherwise command 77 rad/s and tumble the vehicle past 90 deg of pitch).
    The next tick differences the two references it has."""
    config = load_config(None, overrides={"attitude": {"feedforward": True}})
    cascade = Cascade(config)
    level = Measurement((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    helix = Setpoint(pos=(0.0, 1.0, 0.0), vel=(3.0, 0.0, 1.0), acc=(0.0, -9.0, 0.0))
    cascade.reset(level)
    cascade_update(cascade, 0, level, helix)
    s = cascade._s
    first = s[k.S_ATT_REF:k.S_ATT_REF + 2].copy()
    assert abs(first[0]) > 0.3  # a large tilt reference from the start...
    assert s[k.S_RATE_REF] == 0.0 and s[k.S_RATE_REF + 1] == 0.0  # ...with no rate fed forward
    dt_pos_us = round(1e6 / config.rates.position_hz)
    cascade_update(cascade, dt_pos_us, level, helix._replace(acc=(0.0, -8.0, 0.0)))
    second = s[k.S_ATT_REF:k.S_ATT_REF + 2]
    assert s[k.S_RATE_REF] == pytest.approx((second[0] - first[0]) * 1e6 / dt_pos_us, rel=1e-12)
    assert s[k.S_RATE_REF] != 0.0
    cascade.reset(level)  # a new flight: no predecessor again
    cascade_update(cascade, 0, level, helix)
    assert s[k.S_RATE_REF] == 0.0


def test_the_reference_feed_forward_is_the_trajectorys_own_tilt_rate_whatever_is_measured() -> None:
    """``feedforward_source: reference``: the roll/pitch rate fed forward is the change over one position period of
    the tilt the trajectory alone demands (its acceleration, the damping of its velocity and gravity, along the
    setpoint's yaw); the measurement does not enter it, so position noise is not differenced into it. Nothing on
    the first tick after a reset or after an attitude override."""
    config = load_config(None, overrides={"attitude": {"feedforward": True, "feedforward_source": "reference"}})
    dt_pos_us = round(1e6 / config.rates.position_hz)
    helix = Setpoint(pos=(0.0, 1.0, 0.0), vel=(3.0, 0.0, 1.0), acc=(0.0, -9.0, 0.0), yaw_rad=0.2)
    later = helix._replace(acc=(0.5, -8.0, 0.1))

    def tilt(sp: Setpoint, damping: np.ndarray) -> tuple[float, float]:
        u1 = (sp.acc[0] + damping[0] * sp.vel[0], sp.acc[1] + damping[1] * sp.vel[1],
              sp.acc[2] + damping[2] * sp.vel[2] + config.model.gravity_mps2)
        _, phi, theta = invert_virtual_inputs(u1, sp.yaw_rad, tilt_max_rad=config.limits.tilt_max_rad)
        return phi, theta

    rates = []
    for offset in (0.0, 0.05):  # two different measurements: the same rate fed forward
        cascade = Cascade(config)
        level = Measurement((offset, 1.0, -offset), (offset, 0.0, 0.0), (0.0, offset, 0.1), (0.0, 0.0, 0.0))
        cascade.reset(level)
        cascade_update(cascade, 0, level, helix)
        s = cascade._s
        assert s[k.S_RATE_REF] == 0.0 and s[k.S_RATE_REF + 1] == 0.0
        moved = level._replace(pos=(2 * offset, 1.0 + offset, 0.0))
        cascade_update(cascade, dt_pos_us, moved, later)
        damping = cascade._p[k.P_DAMPING:k.P_DAMPING + 3]
        (a_phi, a_theta), (b_phi, b_theta) = tilt(helix, damping), tilt(later, damping)
        assert s[k.S_RATE_REF] == pytest.approx((b_phi - a_phi) * 1e6 / dt_pos_us, rel=1e-12)
        assert s[k.S_RATE_REF + 1] == pytest.approx((b_theta - a_theta) * 1e6 / dt_pos_us, rel=1e-12)
        rates.append(s[k.S_RATE_REF:k.S_RATE_REF + 2].copy())
        cascade.attitude_override = (9.8, 0.1, 0.0)  # an offboard attitude setpoint, then the trajectory again
        cascade_update(cascade, 2 * dt_pos_us, moved, later)
        cascade.attitude_override = None
        cascade_update(cascade, 3 * dt_pos_us, moved, helix)
        assert s[k.S_RATE_REF] == 0.0 and s[k.S_RATE_REF + 1] == 0.0
    assert np.array_equal(rates[0], rates[1]) and abs(rates[0][0]) > 1.0


def test_the_acceleration_feed_forward_is_the_trajectorys_tilt_second_difference_in_the_attitude_law() -> None:
    """``feedforward_acceleration`` with the reference feed-forward: from the third position tick after a reset the
    roll/pitch angular acceleration fed forward is the change of the reference tilt's rate over one position
    period (the tilt's second difference), and the attitude law adds it to Eq. 20 (the roll command moves by it
    exactly: kp, kd, damping and the rest equal); nothing before, nothing after an attitude override."""
    base = {"attitude": {"feedforward": True, "feedforward_source": "reference"}}
    configs = [load_config(None, overrides=base),
               load_config(None, overrides={"attitude": {**base["attitude"], "feedforward_acceleration": True}})]
    dt_pos_us = round(1e6 / configs[0].rates.position_hz)
    level = Measurement((0.0, 1.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    samples = [Setpoint(pos=(0.0, 1.0, 0.0), acc=(3.0 * math.sin(0.3 * i), -9.0 * math.cos(0.3 * i), 0.0))
               for i in range(4)]
    cascades = [Cascade(c) for c in configs]
    for cascade in cascades:
        cascade.reset(level)
    tilts = []
    for i, sp in enumerate(samples):
        for cascade in cascades:
            cascade_update(cascade, i * dt_pos_us, level, sp)
        s = cascades[1]._s
        tilts.append(s[k.S_FF_TILT:k.S_FF_TILT + 2].copy())
        if i < 2:
            assert s[k.S_ACC_REF] == 0.0 and s[k.S_ACC_REF + 1] == 0.0
    dt = dt_pos_us * 1e-6
    second = (tilts[3] - 2.0 * tilts[2] + tilts[1]) / (dt * dt)
    s = cascades[1]._s
    assert s[k.S_ACC_REF:k.S_ACC_REF + 2] == pytest.approx(second, rel=1e-9)
    assert abs(second[0]) > 10.0
    off = cascades[0]._s
    assert off[k.S_ACC_REF] == 0.0 and off[k.S_ACC_REF + 1] == 0.0
    assert s[k.S_U_RAW + 1] - off[k.S_U_RAW + 1] == pytest.approx(s[k.S_ACC_REF], rel=1e-9)
    cascades[1].attitude_override = (9.8, 0.1, 0.0)
    cascade_update(cascades[1], 4 * dt_pos_us, level, samples[0])
    assert s[k.S_ACC_REF] == 0.0 and s[k.S_ACC_REF + 1] == 0.0
