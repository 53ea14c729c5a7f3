"""The plant's derivative and RK4 step compiled with numba, from the same source as ``simlink.plant``.

``rk4_step_into`` is the one RK4 step the world's exchange (``simlink.world.kernel``) compiles in; plain CPython
costs about 7 us per RK4 step (numpy is slower still on a problem this small). ``measured_fields`` is the numbers
of one state datagram, compiled (``simlink.app``'s encoding for values beyond float32). The tests hold these to
the plain-Python RK4 and derivative (tests/reference).
"""

from __future__ import annotations

from typing import Any

import numba
from numba.extending import register_jitable

from simlink.plant import derivative_kernel
from sitl_common import frames, jit, plantlink

_derivative = numba.njit(cache=True)(derivative_kernel)


@register_jitable
def rk4_step_into(x, xt, u, d0, dm, d1, damping, gravity, h, half, sixth):
    """One RK4 step of the plant, in place: ``x`` (12) from t to t + h with ``u`` held and the disturbance
    ``d0``, ``dm``, ``d1`` at t, t + h/2 and t + h; ``xt`` is scratch; ``half`` = h/2, ``sixth`` = h/6.
    Plain Python from Python; compiled into every kernel that calls it (this module's and the world's)."""
    s = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])
    k1 = _derivative(s, u, d0, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + half * k1[i]
    k2 = _derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, dm, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + half * k2[i]
    k3 = _derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, dm, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + h * k3[i]
    k4 = _derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, d1, damping, gravity)
    for i in range(12):
        x[i] = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])


for _fn in (frames.wrap_pi, frames.yaw_enu_to_ned, frames.euler_enu_to_ned, frames.quat_from_euler, frames.enu_to_ned,
            frames.ned_to_enu, frames.flu_to_frd, frames.body_rates_flu, frames.rotate_world_to_body,
            plantlink.state_fields):
    register_jitable(_fn)  # plain Python when called from Python; compiled into _measured_fields


@numba.njit(cache=True)
def _measured_fields(meas, x, u, d, damping, gravity, supported):
    if supported:
        accel = (0.0, 0.0, 0.0)
    else:
        k = _derivative(x, u, d, damping, gravity)
        accel = (k[6], k[7], k[8])
    return plantlink.state_fields(meas, accel, gravity)


def measured_fields(
    measured: tuple[float, ...],
    truth: tuple[float, ...],
    u_applied: tuple[float, float, float, float],
    d: tuple[float, ...],
    *,
    damping: tuple[float, ...],
    gravity_mps2: float,
    supported: bool,
) -> tuple[float, ...]:
    """``plantlink.state_fields`` of the ``measured`` 12-state (what the sensors report), with the IMU's
    acceleration from the true state's derivative under ``u_applied`` and the environment ``d`` (zero when
    ``supported``), compiled. The numbers of one state datagram of the world pipeline."""
    return _measured_fields(measured, truth, u_applied, d, damping, gravity_mps2, supported)


def verify() -> None:
    """Make sure the compiled ``_measured_fields`` is today's code (``sitl_common.jit.verify``: numba keys each
    cache on the compiling module only, so after an edit of ``simlink.plant``, ``sitl_common.plantlink`` or
    ``sitl_common.frames`` a cached kernel would still run the old equations). simlink calls this before it
    listens."""
    jit.verify(_measured_fields, _probe, name="simlink.fast")


def _probe(fn: Any) -> tuple[float, ...]:
    x = tuple(0.1 * (i + 1) for i in range(12))
    return fn(tuple(v * 1.01 for v in x), x, (10.0, 0.5, -0.3, 0.2), (0.1, -0.2, 0.3, 0.01, -0.02, 0.03),
              (0.01, 0.01, 0.01, 0.15, 0.15, 0.06), 9.8, False)
