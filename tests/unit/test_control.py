"""Controller math: Eq. 13 inversion, Eq. 17 error dynamics, attitude PD, the cascade's zero-order hold."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.cascade import update as cascade_update
from reference.closed_forms import virtual_inputs

from fc.config import load_config
from fc.control.attitude import attitude_pd, clip, wrap_pi
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.control.position import invert_virtual_inputs, position_pd


def test_inversion_round_trip() -> None:
    rng = np.random.default_rng(7)
    for _ in range(500):
        thrust = rng.uniform(0.5, 40.0)
        phi, theta = rng.uniform(-1.0, 1.0, size=2)  # within the 60 deg tilt limit
        psi = rng.uniform(-math.pi, math.pi)
        u = virtual_inputs(thrust, phi, theta, psi)
        back = invert_virtual_inputs(u, psi, tilt_max_rad=math.radians(60))
        assert back == pytest.approx((thrust, phi, theta), abs=1e-9)


def test_inversion_applies_the_tilt_limit_and_handles_zero() -> None:
    thrust, phi, theta = invert_virtual_inputs((100.0, 0.0, 1.0), 0.0, tilt_max_rad=math.radians(60))
    assert theta == pytest.approx(math.radians(60)) and phi == 0.0
    assert thrust == pytest.approx(math.hypot(100.0, 1.0))
    assert invert_virtual_inputs((0.0, 0.0, 0.0), 0.3, tilt_max_rad=1.0) == (0.0, 0.0, 0.0)


def test_inversion_gives_no_downward_thrust() -> None:
    """u1z < 0 asks for more than free fall: no thrust along z (not |u| pointed down by a flip)."""
    assert invert_virtual_inputs((0.0, 0.0, -3.0), 0.2, tilt_max_rad=1.0) == (0.0, 0.0, 0.0)
    thrust, phi, theta = invert_virtual_inputs((0.5, 0.0, -3.0), 0.0, tilt_max_rad=math.radians(60))
    assert thrust == pytest.approx(0.5) and phi == 0.0 and theta == pytest.approx(math.radians(60))


def test_position_pd_error_dynamics_follow_eq17() -> None:
    """z_e'' + (kd + K/m) z_e' + kp z_e = 0 for the z channel of Eq. 14 under the law of Eq. 15."""
    kp, kd, c, g = 5.0, 5.0, 0.01 / 1.06, 9.8
    z, vz, h = 0.0, 0.0, 1e-4
    ref = 10.0
    ts, errs = [], []
    for k in range(round(4.0 / h)):
        # Eq. 14 with u1z from Eq. 15 held over each tiny step (a zero-order hold at 10 kHz).
        u = position_pd(pos=(0.0, 0.0, z), vel=(0.0, 0.0, vz), ref_pos=(0.0, 0.0, ref), ref_vel=(0.0,) * 3,
                        ref_acc=(0.0,) * 3, d_hat=(0.0,) * 3, kp=(kp,) * 3, kd=(kd,) * 3,
                        damping_per_s=(c,) * 3, gravity_mps2=g, k_comp=(1.0,) * 3)[2]

        def f(z_: float, v_: float, u: float = u) -> tuple[float, float]:
            return v_, u - g - c * v_

        k1 = f(z, vz)
        k2 = f(z + h / 2 * k1[0], vz + h / 2 * k1[1])
        k3 = f(z + h / 2 * k2[0], vz + h / 2 * k2[1])
        k4 = f(z + h * k3[0], vz + h * k3[1])
        z += h / 6 * (k1[0] + 2 * k2[0] + 2 * k3[0] + k4[0])
        vz += h / 6 * (k1[1] + 2 * k2[1] + 2 * k3[1] + k4[1])
        ts.append((k + 1) * h)
        errs.append(z - ref)
    a = kd + c
    r1 = (-a + math.sqrt(a * a - 4 * kp)) / 2
    r2 = (-a - math.sqrt(a * a - 4 * kp)) / 2
    e0 = -ref
    t = np.array(ts)
    exact = e0 * (r2 * np.exp(r1 * t) - r1 * np.exp(r2 * t)) / (r2 - r1)
    assert np.max(np.abs(np.array(errs) - exact)) < 2e-3  # the ZOH of a 10 kHz loop, nothing more


def test_attitude_pd_and_helpers() -> None:
    u = attitude_pd(angle_error_rad=0.1, rate_radps=0.5, rate_ref_radps=0.0, acc_ref_radps2=0.0, d_hat=2.0,
                    kp=100.0, kd=10.0, damping_per_s=0.15, k_comp=1.0)
    assert u == pytest.approx(-10.0 - 5.0 - 2.0)
    assert clip(5.0, 3.0) == 3.0 and clip(-5.0, 3.0) == -3.0 and clip(1.0, 3.0) == 1.0
    assert wrap_pi(3 * math.pi / 2) == pytest.approx(-math.pi / 2)
    assert wrap_pi(-0.1) == pytest.approx(-0.1)


def _hover_meas(z: float = 0.0, psi: float = 0.0) -> Measurement:
    return Measurement((0.0, 0.0, z), (0.0, 0.0, 0.0), (0.0, 0.0, psi), (0.0, 0.0, 0.0))


def test_cascade_holds_outputs_between_ticks_at_configured_rates() -> None:
    cascade = Cascade(load_config())
    sp = Setpoint(pos=(1.0, 0.0, 0.0))
    thrusts, yaws = [], []
    # A slow climb (0.1 m/s): a faster ramp with zero measured velocity winds the z observer up past g, and the
    # thrust then sits at the no-downward-thrust floor, unchanging from one position tick to the next.
    meas_seq = [_hover_meas(z=0.0001 * k, psi=0.0001 * k) for k in range(40)]
    for k in range(40):  # 40 ms at 1 kHz
        cascade_update(cascade, k * 1000, meas_seq[k], sp)
        thrusts.append(cascade.u_raw[0])
        yaws.append(cascade.u_raw[3])
    changes_thrust = [k for k in range(1, 40) if thrusts[k] != thrusts[k - 1]]
    changes_yaw = [k for k in range(1, 40) if yaws[k] != yaws[k - 1]]
    assert changes_thrust == [10, 20, 30]  # position loop at 100 Hz
    assert set(changes_yaw) <= set(range(0, 40, 2)) and len(changes_yaw) >= 15  # attitude at 500 Hz


def test_cascade_normalises_clipped_commands() -> None:
    cascade = Cascade(load_config())
    controls = cascade_update(cascade, 0, _hover_meas(), Setpoint(pos=(0.0, 0.0, 100.0)))  # huge climb: clipped
    assert controls[0] == 1.0
    assert cascade.u_raw[0] > cascade.u_clip[0] == 39.2


@pytest.mark.parametrize("eso", [True, False])
def test_yaw_unwrapping_avoids_observer_jumps(eso: bool) -> None:
    cascade = Cascade(load_config(overrides={"observer": {"enabled": eso}}))
    sp = Setpoint(pos=(0.0, 0.0, 0.0), yaw_rad=math.pi - 0.01)
    for k in range(200):
        psi = wrap_pi(math.pi - 0.02 + 0.0002 * k)  # crosses +pi -> -pi at k = 100
        cascade_update(cascade, k * 2000, _hover_meas(psi=psi), sp)
    assert abs(cascade.observer(5)[0] - (math.pi - 0.02 + 0.0002 * 199)) < 0.01  # continuous, no 2 pi jump
    if not eso:
        # PD alone: kp * wrapped error (0.03 rad) + kd * 0 rate: the law sees the short way round.
        assert abs(cascade.u_raw[3]) < 0.2
