"""JIT-compiled plant stepping: the same derivative source as ``simlink.plant``, compiled with numba.

The in-process runner and the plant process spend most of their time here: many RK4 steps of a 12-state
model with the inputs held between controller ticks. Plain CPython costs about 7 us per RK4 step (numpy is
slower still on a problem this small); compiled, a call that advances several steps costs a few microseconds,
most of it argument conversion. ``simlink.integrate.rk4_step`` over ``simlink.plant.derivative`` remains the
reference the tests hold this against.
"""

from __future__ import annotations

import numba
import numpy as np
from numba.extending import register_jitable

from simlink.plant import derivative_kernel
from sitl_common import frames, plantlink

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


@numba.njit(cache=True)
def _rk4_steps(x0, u, damping, gravity, h, dist, out):
    # dist has 2 n + 1 rows: the disturbance at t_k, t_k + h/2, ... t_n. out[k] receives the state at t_k.
    n = out.shape[0]
    x = np.empty(12)
    for i in range(12):
        x[i] = x0[i]
    xt = np.empty(12)
    half = 0.5 * h
    sixth = h / 6.0
    for k in range(n):
        for i in range(12):
            out[k, i] = x[i]
        d0 = (dist[2 * k, 0], dist[2 * k, 1], dist[2 * k, 2], dist[2 * k, 3], dist[2 * k, 4], dist[2 * k, 5])
        j = 2 * k + 1
        dm = (dist[j, 0], dist[j, 1], dist[j, 2], dist[j, 3], dist[j, 4], dist[j, 5])
        j = 2 * k + 2
        d1 = (dist[j, 0], dist[j, 1], dist[j, 2], dist[j, 3], dist[j, 4], dist[j, 5])
        rk4_step_into(x, xt, u, d0, dm, d1, damping, gravity, h, half, sixth)
    return (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])


def rk4_steps(
    x0: tuple[float, ...],
    u_applied: tuple[float, float, float, float],
    *,
    damping: tuple[float, ...],
    gravity_mps2: float,
    h_s: float,
    dist: np.ndarray,
    out: np.ndarray,
) -> tuple[float, ...]:
    """Advance ``out.shape[0]`` RK4 steps of ``h_s`` with inputs held; ``out[k]`` gets the state at step k.

    ``dist`` (2 n + 1, 6) holds the disturbance at every RK4 stage time ``t_0, t_0 + h/2, ..., t_0 + n h``.
    Returns the state after the last step.
    """
    return _rk4_steps(x0, u_applied, damping, gravity_mps2, h_s, dist, out)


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
    """Make sure the compiled kernels are today's code: numba keys each cache on the compiling module only, so
    after an edit of ``simlink.plant``, ``sitl_common.plantlink`` or ``sitl_common.frames`` a cached kernel would
    still run the old equations. Each kernel, compiled and in plain Python, must agree bit for bit on a probe;
    if not, it is compiled afresh (and its cache rewritten). simlink calls this before it listens."""
    x = tuple(0.1 * (i + 1) for i in range(12))
    u = (10.0, 0.5, -0.3, 0.2)
    d = (0.1, -0.2, 0.3, 0.01, -0.02, 0.03)
    damping = (0.01, 0.01, 0.01, 0.15, 0.15, 0.06)
    dist = np.tile(np.array(d), (5, 1))
    probes = (
        (_measured_fields, lambda f: f(tuple(v * 1.01 for v in x), x, u, d, damping, 9.8, False)),
        (_rk4_steps, lambda f: (f(x, u, damping, 9.8, 1e-3, dist, out := np.empty((2, 12))), out.tolist())),
    )
    for kernel, probe in probes:
        if probe(kernel) != probe(kernel.py_func):
            kernel.recompile()
            if probe(kernel) != probe(kernel.py_func):
                raise RuntimeError(f"simlink.fast: compiled {kernel.py_func.__name__} disagrees with its source")
