"""Attitude loop: the PD law of Eq. 20 (errata applied), one axis, pure.

``U = -kp (angle - angle_ref) - kd (rate - rate_ref) + acc_ref + c rate_ref - k d_hat`` with ``c = l K / I``
(1/s) so the feed-forward cancels the plant's damping exactly. Angles rad, rates rad/s, output rad/s^2.
"""

from __future__ import annotations

from sitl_common.frames import wrap_pi

__all__ = ["attitude_pd", "attitude_pd_core", "clip", "wrap_pi"]


def attitude_pd(
    *,
    angle_error_rad: float,
    rate_radps: float,
    rate_ref_radps: float,
    acc_ref_radps2: float,
    d_hat: float,
    kp: float,
    kd: float,
    damping_per_s: float,
    k_comp: float,
) -> float:
    """Eq. 20 for one axis; ``angle_error_rad`` is ``angle - angle_ref`` (wrapped by the caller for yaw)."""
    return attitude_pd_core(angle_error_rad, rate_radps, rate_ref_radps, acc_ref_radps2, d_hat, kp, kd,
                            damping_per_s, k_comp)


def attitude_pd_core(angle_error_rad: float, rate_radps: float, rate_ref_radps: float, acc_ref_radps2: float,
                     d_hat: float, kp: float, kd: float, damping_per_s: float, k_comp: float) -> float:
    """:func:`attitude_pd` with positional arguments (compiled by ``fc.control.kernel``)."""
    return (
        -kp * angle_error_rad
        - kd * (rate_radps - rate_ref_radps)
        + acc_ref_radps2
        + damping_per_s * rate_ref_radps
        - k_comp * d_hat
    )


def clip(u: float, bound: float) -> float:
    """Eq. 2: the hard saturation ``sign(u) min(|u|, u_M)`` the flight controller applies before sending."""
    return bound if u > bound else (-bound if u < -bound else u)
