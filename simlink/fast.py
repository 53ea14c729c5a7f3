"""The plant's derivative and RK4 step compiled with numba, from the same source as ``simlink.plant``.

``rk4_step_into`` is the one RK4 step the world's exchange (``simlink.world.kernel``) compiles in, ``derivative``
the derivative it and the state datagram (``simlink.link.fastlink``, the IMU's specific force) call; plain CPython
costs about 7 us per RK4 step (numpy is slower still on a problem this small). The tests hold these to the
plain-Python RK4 and derivative (tests/reference).
"""

from __future__ import annotations

import numba
from numba.extending import register_jitable

from simlink.plant import derivative_kernel

derivative = numba.njit(cache=True)(derivative_kernel)


@register_jitable
def rk4_step_into(x, xt, u, d0, dm, d1, damping, gravity, h, half, sixth):
    """One RK4 step of the plant, in place: ``x`` (12) from t to t + h with ``u`` held and the disturbance
    ``d0``, ``dm``, ``d1`` at t, t + h/2 and t + h; ``xt`` is scratch; ``half`` = h/2, ``sixth`` = h/6.
    Plain Python from Python; compiled into every kernel that calls it (this module's and the world's)."""
    s = (x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11])
    k1 = derivative(s, u, d0, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + half * k1[i]
    k2 = derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, dm, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + half * k2[i]
    k3 = derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, dm, damping, gravity)
    for i in range(12):
        xt[i] = x[i] + h * k3[i]
    k4 = derivative((xt[0], xt[1], xt[2], xt[3], xt[4], xt[5], xt[6], xt[7], xt[8], xt[9], xt[10], xt[11]),
                     u, d1, damping, gravity)
    for i in range(12):
        x[i] = x[i] + sixth * (k1[i] + 2.0 * (k2[i] + k3[i]) + k4[i])
