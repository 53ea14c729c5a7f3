"""gcs_scripts.experiments.metrics on synthetic traces whose answers are known in closed form (every verdict of the
report
rests on these functions): a first-order step (settling times tau ln 20, tau ln 50), a second-order step
(overshoot exp(-pi zeta / sqrt(1 - zeta^2))), a path with a known deviation from the straight line, a tracking
error with known RMS, and a disturbance estimate with a known first-order lag (90 % after tau ln 10).

Traces are sampled at 1 ms; a settling time is the first sample at or below the band, so it is within one
sample of the closed form.
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from gcs_scripts.experiments.metrics import helix_metrics, step_metrics, yaw_gust_metrics, z_gust_metrics
from gcs_scripts.experiments.trace import Trace

DT = 1e-3


def _trace(t: np.ndarray, pos: np.ndarray, ref_pos: np.ndarray, *, att: np.ndarray | None = None,
           ref_yaw: np.ndarray | None = None, u_cmd: np.ndarray | None = None, d_inj: np.ndarray | None = None,
           d_true: np.ndarray | None = None, d_hat: np.ndarray | None = None) -> Trace:
    n = t.size
    state = np.zeros((n, 12))
    state[:, 0:3] = pos
    if att is not None:
        state[:, 3:6] = att
    eso = np.zeros((n, 6, 3))
    if d_hat is not None:
        eso[:, :, 2] = d_hat
    zeros6 = np.zeros((n, 6))
    return Trace(t_s=t, state=state, ref_pos=ref_pos, ref_yaw=np.zeros(n) if ref_yaw is None else ref_yaw,
                 u_cmd=np.zeros((n, 4)) if u_cmd is None else u_cmd, d_inj=zeros6 if d_inj is None else d_inj,
                 d_true=zeros6 if d_true is None else d_true, eso=eso)


def _time(duration_s: float) -> np.ndarray:
    return np.arange(round(duration_s / DT) + 1) * DT


def test_first_order_step_settling_times_and_steady_error() -> None:
    tau, goal = 0.5, np.array([2.0, 0.0, 0.0])
    t = _time(8.0)
    pos = np.outer(1.0 - np.exp(-t / tau), goal)
    m = step_metrics(_trace(t, pos, np.tile(goal, (t.size, 1))))
    assert m["settle_5pct_s"] == pytest.approx(tau * math.log(20.0), abs=DT)
    assert m["settle_2pct_s"] == pytest.approx(tau * math.log(50.0), abs=DT)
    assert m["overshoot_pct"] == 0.0
    # Mean of |goal| e^{-t/tau} over the last second, [7, 8] s.
    steady = 2.0 * tau * (math.exp(-7.0 / tau) - math.exp(-8.0 / tau))
    assert m["steady_error_m"] == pytest.approx(steady, rel=1e-3)
    assert m["path_deviation_m"] == pytest.approx(0.0, abs=1e-12)


@pytest.mark.parametrize("zeta", [0.3, 0.5, 0.7])
def test_second_order_step_overshoot(zeta: float) -> None:
    wn = 4.0
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    t = _time(10.0)
    x = 1.0 - np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta / math.sqrt(1.0 - zeta * zeta) * np.sin(wd * t))
    goal = np.array([0.0, 0.0, 1.0])
    m = step_metrics(_trace(t, np.outer(x, goal), np.tile(goal, (t.size, 1))))
    expected = 100.0 * math.exp(-math.pi * zeta / math.sqrt(1.0 - zeta * zeta))
    assert m["overshoot_pct"] == pytest.approx(expected, rel=1e-4)


def test_path_deviation_from_the_straight_line() -> None:
    """A diagonal step (3, 4, 0) m whose path bulges sideways by a sin(pi s) at progress s: deviation = a."""
    a, tau = 0.15, 0.4
    step = np.array([3.0, 4.0, 0.0])
    normal = np.array([-4.0, 3.0, 0.0]) / 5.0
    t = _time(6.0)
    s = 1.0 - np.exp(-t / tau)
    pos = np.outer(s, step) + np.outer(a * np.sin(np.pi * s), normal)
    m = step_metrics(_trace(t, pos, np.tile(step, (t.size, 1))))
    assert m["path_deviation_m"] == pytest.approx(a, rel=1e-5)


def test_tracking_error_metrics_on_a_known_error() -> None:
    """Error 0.1 e^{-t} m along x on a moving reference; tilt 30 deg (roll); thrust 12 m/s^2."""
    t = _time(10.0)
    ref = np.stack([np.cos(t), np.sin(t), 0.5 * t], axis=1)
    err = 0.1 * np.exp(-t)
    pos = ref + np.outer(err, [1.0, 0.0, 0.0])
    att = np.zeros((t.size, 3))
    att[:, 0] = math.radians(30.0)
    u = np.zeros((t.size, 4))
    u[:, 0] = 12.0
    m = helix_metrics(_trace(t, pos, ref, att=att, u_cmd=u))
    assert m["error_at_1s_m"] == pytest.approx(0.1 * math.exp(-1.0), rel=1e-9)
    assert m["last_error_above_5cm_s"] == pytest.approx(math.log(2.0), abs=DT)
    rms = math.sqrt(0.01 * (math.exp(-10.0) - math.exp(-20.0)) / (2.0 * 5.0))
    assert m["rms_error_5_10s_m"] == pytest.approx(rms, rel=1e-3)
    assert m["steady_tilt_deg"] == pytest.approx(30.0, abs=1e-9)
    assert m["steady_thrust_mps2"] == pytest.approx(12.0)


def test_disturbance_estimate_with_a_known_lag() -> None:
    """A step gust of 4 m/s^2 on z at 5 s, estimated with a first-order lag tau: 90 % after tau ln 10, error
    4 e^{-1/tau} one second in; the vehicle's z deviation is a known pulse."""
    tau, amp, t0 = 0.05, 4.0, 5.0
    t = _time(8.0)
    on = t >= t0 - 1e-12
    d = np.zeros((t.size, 6))
    d[on, 2] = amp
    d_hat = np.zeros((t.size, 6))
    d_hat[on, 2] = amp * (1.0 - np.exp(-(t[on] - t0) / tau))
    ref = np.tile([0.0, 0.0, 10.0], (t.size, 1))
    pos = ref.copy()
    pos[on, 2] += 0.02 * (t[on] - t0) * np.exp(1.0 - (t[on] - t0) / 0.1) / 0.1  # peaks at 0.02 m, 0.1 s in
    m = z_gust_metrics(_trace(t, pos, ref, d_inj=d, d_true=d, d_hat=d_hat))
    assert m["eso_90pct_s"] == pytest.approx(tau * math.log(10.0), abs=DT)
    assert m["eso_error_at_6s"] == pytest.approx(amp * math.exp(-1.0 / tau), rel=1e-6)
    assert m["peak_deviation_m"] == pytest.approx(0.02, rel=1e-6)
    assert m["peak_z_m"] == pytest.approx(10.02, rel=1e-6)


def test_yaw_gust_metrics_on_a_known_response() -> None:
    """Yaw 10 deg * sin(pi (t - t0) / 0.5) for 0.5 s from t0 (setpoint 0); an estimate lagging a half-sine
    gust (period T) by L: the error sin(a) - sin(a - b) = 2 sin(b/2) cos(a - b/2), b = pi L / T, is largest
    where both are in the pulse at a = b (and equally at the pulse's end): sin(pi L / T) of the peak."""
    t0, T, L = 2.0, 1.0, 0.05
    t = _time(5.0)
    u = t - t0
    d = np.where((u >= 0) & (u <= T), np.sin(np.pi * np.clip(u, 0, T) / T), 0.0)
    ul = u - L
    d_lag = np.where((ul >= 0) & (ul <= T), np.sin(np.pi * np.clip(ul, 0, T) / T), 0.0)
    gust = np.zeros((t.size, 6))
    gust[:, 5] = d
    est = np.zeros((t.size, 6))
    est[:, 5] = d_lag
    att = np.zeros((t.size, 3))
    att[:, 2] = np.radians(10.0) * np.where((u >= 0) & (u <= 0.5), np.sin(np.pi * np.clip(u, 0, 0.5) / 0.5), 0.0)
    m = yaw_gust_metrics(_trace(t, np.zeros((t.size, 3)), np.zeros((t.size, 3)), att=att, d_inj=gust,
                                d_true=gust, d_hat=est))
    assert m["peak_yaw_deg"] == pytest.approx(10.0, rel=1e-6)
    assert m["peak_deviation_deg"] == pytest.approx(10.0, rel=1e-6)
    assert m["eso_max_error_ratio"] == pytest.approx(math.sin(math.pi * L / T), rel=1e-6)
