"""A straight leg flown on a time-optimal trapezoidal speed profile: pure math (numpy only).

The leg from ``start`` to ``end`` (ENU, m) is flown at up to ``v_max`` (m/s) with up to ``a_max`` (m/s^2);
a short leg is a triangle. ``sample(tau)`` (s since the leg began) gives the reference position, velocity and
acceleration, all three fed forward to the cascade, so the reference is feasible for the controller (bounded
acceleration, continuous velocity). The acceleration steps at the profile's corners (jerk is not bounded here:
``MPC_JERK_AUTO`` is not used yet).
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]


class Leg:
    """One straight leg; ``duration_s`` is when it arrives (at rest)."""

    __slots__ = ("_a", "_dir", "_t_acc", "_t_cruise", "_v", "duration_s", "end", "length_m", "start")

    def __init__(self, start: Vec3, end: Vec3, *, v_max: float, a_max: float) -> None:
        if not (v_max > 0.0 and a_max > 0.0):
            raise ValueError(f"leg limits must be positive (v_max {v_max!r}, a_max {a_max!r})")
        self.start = start
        self.end = end
        d = (end[0] - start[0], end[1] - start[1], end[2] - start[2])
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        self.length_m = length
        self._dir = (0.0, 0.0, 0.0) if length == 0.0 else (d[0] / length, d[1] / length, d[2] / length)
        v = min(v_max, math.sqrt(length * a_max))  # a triangle if the leg is too short to reach v_max
        self._v = v
        self._a = a_max
        self._t_acc = 0.0 if v == 0.0 else v / a_max
        self._t_cruise = 0.0 if v == 0.0 else (length - v * self._t_acc) / v
        self.duration_s = 2.0 * self._t_acc + self._t_cruise

    def sample(self, tau_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) ``tau_s`` after the start (clamped to the leg)."""
        ta, tc, v, a = self._t_acc, self._t_cruise, self._v, self._a
        if tau_s <= 0.0:
            s, sd, sdd = 0.0, 0.0, 0.0
        elif tau_s < ta:
            s, sd, sdd = 0.5 * a * tau_s * tau_s, a * tau_s, a
        elif tau_s < ta + tc:
            s, sd, sdd = 0.5 * a * ta * ta + v * (tau_s - ta), v, 0.0
        elif tau_s < self.duration_s:
            r = self.duration_s - tau_s
            s, sd, sdd = self.length_m - 0.5 * a * r * r, a * r, -a
        else:
            s, sd, sdd = self.length_m, 0.0, 0.0
        u = self._dir
        p0 = self.start
        return ((p0[0] + u[0] * s, p0[1] + u[1] * s, p0[2] + u[2] * s), (u[0] * sd, u[1] * sd, u[2] * sd),
                (u[0] * sdd, u[1] * sdd, u[2] * sdd))


def leg_limits(start: Vec3, end: Vec3, *, v_xy: float, v_up: float, v_down: float,
               a_xy: float, a_z: float) -> tuple[float, float]:
    """The leg's (v_max, a_max) so that neither its horizontal nor its vertical part exceeds its limits."""
    dx, dy, dz = end[0] - start[0], end[1] - start[1], end[2] - start[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length == 0.0:
        return v_xy, a_xy
    h, vz = math.hypot(dx, dy) / length, abs(dz) / length
    v_z = v_up if dz > 0.0 else v_down
    v = min(v_xy / h if h > 1e-9 else math.inf, v_z / vz if vz > 1e-9 else math.inf)
    a = min(a_xy / h if h > 1e-9 else math.inf, a_z / vz if vz > 1e-9 else math.inf)
    return v, a
