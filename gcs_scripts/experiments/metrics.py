"""Metrics of the paper's cases, computed from the plant's true state (one implementation for every mode).

Each function takes a ``Trace`` and returns a flat dict of floats in SI units (degrees where the key says so).
The keys are the contract of ``metrics.json``.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from gcs_scripts.experiments.trace import Trace, tilt_deg

YAW = 5  # channel index of yaw in the 6-channel layout
Z = 2


def _window(trace: Trace, t0: float, t1: float = np.inf) -> np.ndarray:
    return (trace.t_s >= t0 - 1e-9) & (trace.t_s <= t1 + 1e-9)


def _last_time_above(t: np.ndarray, err: np.ndarray, threshold: float) -> float:
    """The last time ``err`` exceeds ``threshold`` (0 if it never does); the settling time of a step."""
    above = np.nonzero(err > threshold)[0]
    if above.size == 0:
        return 0.0
    k = above[-1]
    return float(t[min(k + 1, t.size - 1)])


def _value_at(trace: Trace, series: np.ndarray, t: float) -> float:
    return float(np.interp(t, trace.t_s, series))


def step_metrics(trace: Trace) -> dict[str, float]:
    """Settling (5 %, 2 %, worst axis), overshoot, steady error and deviation from the straight path."""
    start = trace.pos[0]
    goal = trace.ref_pos[-1]
    step = goal - start
    settle = {}
    for frac in (0.05, 0.02):
        times = [
            _last_time_above(trace.t_s, np.abs(trace.pos[:, i] - goal[i]), frac * abs(step[i]))
            for i in range(3)
            if abs(step[i]) > 1e-9
        ]
        settle[frac] = max(times, default=0.0)
    overshoot = 0.0
    for i in range(3):
        if abs(step[i]) > 1e-9:
            past = (trace.pos[:, i] - goal[i]) * np.sign(step[i])
            overshoot = max(overshoot, float(past.max()) / abs(step[i]) * 100.0)
    tail = trace.t_s >= trace.t_s[-1] - 1.0
    steady = float(np.mean(np.linalg.norm(trace.pos[tail] - goal, axis=1)))
    direction = step / np.linalg.norm(step)
    rel = trace.pos - start
    along = np.clip(rel @ direction, 0.0, np.linalg.norm(step))
    deviation = float(np.max(np.linalg.norm(rel - np.outer(along, direction), axis=1)))
    return {
        "settle_5pct_s": settle[0.05],
        "settle_2pct_s": settle[0.02],
        "overshoot_pct": max(0.0, overshoot),
        "steady_error_m": steady,
        "path_deviation_m": deviation,
    }


def _tracking_error(trace: Trace) -> np.ndarray:
    return np.linalg.norm(trace.pos - trace.ref_pos, axis=1)


def helix_metrics(trace: Trace) -> dict[str, float]:
    """Error at 1 s, the last time the error exceeds 5 cm, RMS error over 5-10 s, steady tilt and thrust."""
    err = _tracking_error(trace)
    steady = _window(trace, 5.0, 10.0)
    return {
        "error_at_1s_m": _value_at(trace, err, 1.0),
        "last_error_above_5cm_s": _last_time_above(trace.t_s, err, 0.05),
        "rms_error_5_10s_m": float(np.sqrt(np.mean(err[steady] ** 2))),
        "steady_tilt_deg": float(np.mean(tilt_deg(trace.state)[steady])),
        "steady_thrust_mps2": float(np.mean(trace.u_cmd[steady, 0])),
    }


def _onset(trace: Trace, channel: int) -> float:
    active = np.nonzero(np.abs(trace.d_inj[:, channel]) > 0.0)[0]
    if active.size == 0:
        raise ValueError(f"no disturbance on channel {channel} in this trace")
    return float(trace.t_s[active[0]])


def _eso_error_ratio(trace: Trace, channel: int, t0: float) -> float:
    w = _window(trace, t0)
    peak = float(np.max(np.abs(trace.d_inj[w, channel])))
    return float(np.max(np.abs(trace.d_hat[w, channel] - trace.d_true[w, channel]))) / peak


def yaw_gust_metrics(trace: Trace) -> dict[str, float]:
    """Peak yaw, largest deviation from the yaw setpoint after the gust's onset, worst ESO error ratio."""
    t0 = _onset(trace, YAW)
    yaw_deg = np.degrees(trace.att[:, 2])
    ref_deg = np.degrees(trace.ref_yaw)
    w = _window(trace, t0)
    return {
        "peak_yaw_deg": float(yaw_deg.max()),
        "peak_deviation_deg": float(np.max(np.abs(yaw_deg[w] - ref_deg[w]))),
        "eso_max_error_ratio": _eso_error_ratio(trace, YAW, t0),
    }


def z_gust_metrics(trace: Trace) -> dict[str, float]:
    """Peak z, deviation caused by the gust, ESO time to 90 % of the step and its error 1 s in."""
    t0 = _onset(trace, Z)
    w = _window(trace, t0)
    z = trace.pos[:, 2]
    dev = np.abs(z - trace.ref_pos[:, 2])
    amplitude = float(np.max(np.abs(trace.d_inj[w, Z])))
    err = np.abs(trace.d_hat[:, Z] - trace.d_true[:, Z])
    within = np.nonzero(w & (err <= 0.1 * amplitude))[0]
    return {
        "peak_z_m": float(z.max()),
        "peak_deviation_m": float(dev[w].max()),
        "eso_90pct_s": float(trace.t_s[within[0]] - t0) if within.size else float("inf"),
        "eso_error_at_6s": _value_at(trace, err, t0 + 1.0),
    }


def helix_z_gust_metrics(trace: Trace) -> dict[str, float]:
    """Largest z tracking error after the gust's onset and the RMS 3-D error over 5-9 s."""
    t0 = _onset(trace, Z)
    w = _window(trace, t0)
    err = _tracking_error(trace)
    return {
        "peak_z_deviation_m": float(np.max(np.abs(trace.pos[w, 2] - trace.ref_pos[w, 2]))),
        "rms_error_5_9s_m": float(np.sqrt(np.mean(err[_window(trace, 5.0, 9.0)] ** 2))),
    }


def _fault_metrics(trace: Trace, t0: float) -> dict[str, float]:
    """A flight with a rotor fault (its onset is the world's, not in the trace): the largest 3-D error from
    ``t0`` on, the last times it is above 0.1 m and 0.5 m (case time; 0 if never), the error at the end."""
    err = _tracking_error(trace)
    w = _window(trace, t0)
    return {
        "peak_deviation_m": float(err[w].max()),
        "last_error_above_0p1m_s": _last_time_above(trace.t_s[w], err[w], 0.1),
        "last_error_above_0p5m_s": _last_time_above(trace.t_s[w], err[w], 0.5),
        "final_error_m": float(err[-1]),
    }


def rotor_loe_metrics(trace: Trace) -> dict[str, float]:
    """Hover with a rotor fault: ``_fault_metrics`` over the whole flight (it starts at the hover point)."""
    return _fault_metrics(trace, 0.0)


def rotor_loe_helix_metrics(trace: Trace) -> dict[str, float]:
    """The helix with a rotor fault: ``_fault_metrics`` from 3 s on (after the helix's start-up transient)."""
    return _fault_metrics(trace, 3.0)


METRICS: dict[str, Callable[[Trace], dict[str, float]]] = {
    "step": step_metrics,
    "helix": helix_metrics,
    "yaw_gust": yaw_gust_metrics,
    "z_gust": z_gust_metrics,
    "helix_z_gust": helix_z_gust_metrics,
    "rotor_loe": rotor_loe_metrics,
    "rotor_loe_helix": rotor_loe_helix_metrics,
}
