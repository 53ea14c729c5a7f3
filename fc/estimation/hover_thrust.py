"""The hover thrust estimator: PX4's zero-order hover thrust EKF (``mc_hover_thrust_estimator``), one state, pure.

State: the hover thrust ``h``, the normalised thrust (``U1 / u_M``) that holds the vehicle's weight. The
measurement is the vertical acceleration ``a_z`` (up positive) with the normalised vertical thrust ``T`` as the
model's input (PX4's ``ZeroOrderHoverThrustEkf``):

    h[k+1] = h[k] + v,            v ~ N(0, (q dt)^2)          (noise-driven constant: predict adds (q dt)^2)
    a_z    = g T / h - g + w,     w ~ N(0, R)                 H = -g T / h^2

with PX4's measures around it: the innovation is gated (normalised innovation squared under ``gate^2``, else
rejected); a low-passed signed test ratio above 0.2 (1 s) means the hover thrust moved (or the filter diverged)
and bumps the variance by ``1e3 (q dt)^2``; ``R`` is learned from the de-biased residual (Akhlaghi et al. 2017,
2 s), within [1, 400] (m/s^2)^2, and scaled by ``noise_scale^2`` (PX4 raises it above HTE_VXY_THR / HTE_VZ_THR);
the estimate stays within [h_min, h_max] and its variance within [1e-10, 1].

Plain floats, ``dt`` passed in; ``fc.control.kernel`` compiles :func:`hte_fuse` into the cascade's tick.
"""

from __future__ import annotations

import math

#: PX4's constants: the residual's and test ratio's low-pass (s), the noise learning time (s), the offset
#: detection threshold on the low-passed signed test ratio, the variance that makes an estimate valid.
LPF_TIME_CONSTANT_S = 1.0
NOISE_LEARNING_TIME_CONSTANT_S = 2.0
LARGE_OFFSET_RATIO = 0.2
ACC_VAR_INIT = 5.0  # (m/s^2)^2, PX4's resetAccelNoise
ACC_VAR_MIN = 1.0
ACC_VAR_MAX = 400.0
VALID_VAR = 0.001  # normalised thrust^2: PX4's validity threshold on the estimate's variance
VALID_HYSTERESIS_S = 2.0  # PX4: valid only after the condition held this long
H_FLOOR = 0.01  # the estimate's lowest bound (normalised thrust)


def noise_scale(vxy_mps: float, vz_mps: float, vxy_thr_mps: float, vz_thr_mps: float) -> float:
    """PX4's measurement-noise coefficient: 1, rising by 1 per m/s above the horizontal (HTE_VXY_THR) or
    vertical (HTE_VZ_THR) speed threshold (drag and prop wash bias the measurement there)."""
    return max(abs(vxy_mps) - vxy_thr_mps + 1.0, abs(vz_mps) - vz_thr_mps + 1.0, 1.0)


def hte_fuse(h: float, var: float, acc_var: float, res_lpf: float, ratio_lpf: float, acc_z: float, thrust: float,
             dt: float, process_noise: float, gate: float, noise_coeff: float, h_min: float, h_max: float,
             gravity: float) -> tuple[float, float, float, float, float, float]:
    """One predict and one fusion of ``acc_z`` (m/s^2, up) at normalised vertical thrust ``thrust``.

    Returns ``(h, var, acc_var, res_lpf, ratio_lpf, test_ratio)``: the new estimate, its variance, the learned
    acceleration noise variance, the two low-passes and this measurement's test ratio (< 1: fused)."""
    q = process_noise * dt
    var += q * q  # predict: the state is constant, only its variance grows
    big_h = -gravity * thrust / (h * h)
    r = acc_var * noise_coeff * noise_coeff
    innov_var = max(big_h * var * big_h + r, r)
    innov = acc_z - (gravity * thrust / h - gravity)
    gain = var * big_h / innov_var
    test_ratio = innov * innov / (gate * gate * innov_var)
    residual = innov
    if test_ratio < 1.0:
        h = min(h_max, max(h_min, h + gain * innov))
        var = min(1.0, max(1e-10, (1.0 - gain * big_h) * var))
        residual = acc_z - (gravity * thrust / h - gravity)
    elif abs(ratio_lpf) > LARGE_OFFSET_RATIO:
        var += 1e3 * q * q
    alpha = dt / (LPF_TIME_CONSTANT_S + dt)
    res_lpf = (1.0 - alpha) * res_lpf + alpha * residual
    signed = min(1.0, max(-1.0, math.copysign(test_ratio, innov)))
    ratio_lpf = (1.0 - alpha) * ratio_lpf + alpha * signed
    beta = dt / (NOISE_LEARNING_TIME_CONSTANT_S + dt)
    unbiased = residual - res_lpf
    acc_var = min(ACC_VAR_MAX, max(ACC_VAR_MIN, (1.0 - beta) * acc_var
                                   + beta * (unbiased * unbiased + big_h * var * big_h)))
    return h, var, acc_var, res_lpf, ratio_lpf, test_ratio


def hover_range(h0: float, thr_range: float) -> tuple[float, float]:
    """PX4's bounds on the estimate: ``h0 -+ HTE_THR_RANGE``, the lower within [0, 0.8], the upper within
    [0.2, 0.9]; the lower never below ``H_FLOOR`` (PX4's may reach 0, where ``g T / h`` divides by zero)."""
    return min(0.8, max(H_FLOOR, h0 - thr_range)), min(0.9, max(0.2, h0 + thr_range))
