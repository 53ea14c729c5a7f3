"""A straight leg flown on a time-optimal, jerk-limited profile along the line (Ruckig): pure math, no I/O.

The leg from ``start`` to ``end`` (ENU, m) is one degree of freedom, the distance ``s`` along the line, flown
from rest to rest on the time-optimal profile under a speed limit ``v_max`` (m/s), an acceleration limit
``a_max`` along the leg and ``d_max`` against it (m/s^2, may differ: up and down are PX4's two limits) and a jerk
limit ``j_max`` (m/s^3). Ruckig (the field's standard online trajectory generator) computes that profile
exactly: up to seven phases of constant jerk (jerk up, constant acceleration, jerk down, cruise, and the same
braking), shorter legs skip the phases they cannot reach. ``sample(tau)`` (s since the leg began) gives the
reference position, velocity and acceleration, all three fed forward to the cascade: the acceleration is
continuous and its rate bounded, so the reference is feasible for the controller.

:func:`leg_limits` turns PX4's per-axis limits (horizontal: ``MPC_XY_CRUISE``, ``MPC_ACC_HOR``; vertical:
``MPC_Z_V_AUTO_UP/DN``, ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX``; ``MPC_JERK_AUTO`` on each) into the leg's
limits along ``s``, so that neither the horizontal nor the vertical part of the reference exceeds its own.
A long leg (cruise reached) takes ``L / v + v / (2 a) + a / (2 j) + v / (2 d) + d / (2 j)``.

:class:`Descent` is the landing's profile: from rest at ``z0`` to a steady vertical speed on Ruckig's velocity
interface (jerk-limited, ``MPC_ACC_DOWN_MAX`` / ``MPC_JERK_AUTO``), optionally slowing to a second speed from a
given height (``MPC_Z_V_AUTO_DN`` to ``MPC_LAND_SPEED``: ``fc.navigator.tasks.landing_descent``), then on at
that speed for ever: a landing ends when the land detector fires, not when the reference reaches the ground
(PX4's landing descends at MPC_LAND_SPEED until then).
"""

from __future__ import annotations

import math
from typing import NamedTuple

from ruckig import ControlInterface, InputParameter, Result, Ruckig, RuckigError, Trajectory

Vec3 = tuple[float, float, float]


class LegLimits(NamedTuple):
    """Limits along a leg: speed m/s, acceleration along the leg and against it m/s^2, jerk m/s^3."""

    v_max: float
    a_max: float
    d_max: float
    j_max: float


class Leg:
    """One straight leg; ``duration_s`` is when it arrives (at rest)."""

    __slots__ = ("_dir", "_traj", "duration_s", "end", "length_m", "limits", "start")

    def __init__(self, start: Vec3, end: Vec3, *, v_max: float, a_max: float, j_max: float,
                 d_max: float | None = None) -> None:
        d_max = a_max if d_max is None else d_max
        if not all(math.isfinite(x) and x > 0.0 for x in (v_max, a_max, d_max, j_max)):
            raise ValueError(f"leg limits must be positive and finite (v_max {v_max!r}, a_max {a_max!r}, "
                             f"d_max {d_max!r}, j_max {j_max!r})")
        self.start = start
        self.end = end
        self.limits = LegLimits(v_max, a_max, d_max, j_max)
        d = (end[0] - start[0], end[1] - start[1], end[2] - start[2])
        length = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        self.length_m = length
        self._dir = (0.0, 0.0, 0.0) if length == 0.0 else (d[0] / length, d[1] / length, d[2] / length)
        self._traj: Trajectory | None = None
        self.duration_s = 0.0
        if length > 0.0:
            inp = InputParameter(1)
            inp.current_position, inp.current_velocity, inp.current_acceleration = [0.0], [0.0], [0.0]
            inp.target_position, inp.target_velocity, inp.target_acceleration = [length], [0.0], [0.0]
            inp.max_velocity, inp.max_acceleration, inp.max_jerk = [v_max], [a_max], [j_max]
            inp.min_acceleration = [-d_max]
            traj = Trajectory(1)
            try:
                result = Ruckig(1).calculate(inp, traj)
            except RuckigError as exc:  # e.g. a leg of 1e15 m: the documented error, not Ruckig's own
                raise ValueError(f"no trajectory for a {length:.3g} m leg under {self.limits}: {exc}") from exc
            if result not in (Result.Working, Result.Finished):
                raise ValueError(f"no trajectory for a {length:.3f} m leg under {self.limits}: {result}")
            self._traj = traj
            self.duration_s = float(traj.duration)

    def sample(self, tau_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(position, velocity, acceleration) ``tau_s`` after the start (clamped to the leg)."""
        traj = self._traj
        if traj is None or tau_s <= 0.0:
            return self.start, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        if tau_s >= self.duration_s:
            return self.end, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)
        ps, vs, as_ = traj.at_time(tau_s)
        s, sd, sdd = ps[0], vs[0], as_[0]
        u = self._dir
        p0 = self.start
        return ((p0[0] + u[0] * s, p0[1] + u[1] * s, p0[2] + u[2] * s), (u[0] * sd, u[1] * sd, u[2] * sd),
                (u[0] * sdd, u[1] * sdd, u[2] * sdd))


def leg_limits(start: Vec3, end: Vec3, *, v_xy: float, v_up: float, v_down: float, a_xy: float, a_up: float,
               a_down: float, j: float) -> LegLimits:
    """The leg's limits along its line so that neither its horizontal nor its vertical part exceeds its own.

    Climbing, speeding up accelerates upward (``a_up``) and braking downward (``a_down``); descending, the
    other way round. The jerk limit ``j`` holds for the horizontal and the vertical part each (PX4 applies
    ``MPC_JERK_AUTO`` per axis)."""
    dx, dy, dz = end[0] - start[0], end[1] - start[1], end[2] - start[2]
    length = math.sqrt(dx * dx + dy * dy + dz * dz)
    if length == 0.0:
        return LegLimits(v_xy, a_xy, a_xy, j)
    h, vz = math.hypot(dx, dy) / length, abs(dz) / length

    def along(xy: float, z: float) -> float:
        return min(xy / h if h > 1e-9 else math.inf, z / vz if vz > 1e-9 else math.inf)

    climbing = dz > 0.0
    return LegLimits(v_max=along(v_xy, v_up if climbing else v_down),
                     a_max=along(a_xy, a_up if climbing else a_down),
                     d_max=along(a_xy, a_down if climbing else a_up),
                     j_max=along(j, j))


class Descent:
    """Vertical: from rest at ``z0`` (m) to the steady speed ``v_mps`` (signed: negative descends), the change
    of speed jerk-limited (``a_max`` m/s^2, ``j_max`` m/s^3, time-optimal, Ruckig's velocity interface), then
    on at ``v_mps`` without end. ``ramp_s``: when the steady speed is reached. ``then`` = ``(z, v, a)``: once the
    steady descent is down to ``z`` (at once after the ramp if it is already below), change to the speed ``v``
    the same way under the acceleration limit ``a`` (same jerk), and go on at ``v`` without end."""

    __slots__ = ("_slow", "_traj", "limits", "ramp_s", "slow_s", "t_slow", "v_end", "v_mps", "z0", "z_end",
                 "z_ramp", "z_slow")

    def __init__(self, z0: float, v_mps: float, *, a_max: float, j_max: float,
                 then: tuple[float, float, float] | None = None) -> None:
        if not all(math.isfinite(x) and x > 0.0 for x in (a_max, j_max)) or not math.isfinite(v_mps):
            raise ValueError(f"descent limits must be positive and finite (v {v_mps!r}, a_max {a_max!r}, "
                             f"j_max {j_max!r})")
        self.z0 = z0
        self.v_mps = v_mps
        self.limits = LegLimits(abs(v_mps), a_max, a_max, j_max)
        self._traj: Trajectory | None = None
        self.ramp_s = 0.0
        self.z_ramp = z0
        if v_mps != 0.0:
            self._traj = speed_change(z0, 0.0, v_mps, a_max, j_max)
            self.ramp_s = float(self._traj.duration)
            self.z_ramp = float(self._traj.at_time(self.ramp_s)[0][0])
        self._slow: Trajectory | None = None
        self.t_slow = math.inf
        self.z_slow = self.z_end = self.z_ramp
        self.slow_s = 0.0
        self.v_end = v_mps
        if then is not None and v_mps != 0.0:
            z_at, v_then, a_then = then
            if not (math.isfinite(z_at) and math.isfinite(v_then) and math.isfinite(a_then) and a_then > 0.0):
                raise ValueError(f"descent's second speed must be finite, its acceleration positive ({then!r})")
            self.t_slow = self.ramp_s + max(0.0, (z_at - self.z_ramp) / v_mps)
            self.z_slow = self.z_ramp + v_mps * (self.t_slow - self.ramp_s)
            self.v_end = v_then
            if v_then != v_mps:
                self._slow = speed_change(self.z_slow, v_mps, v_then, a_then, j_max)
                self.slow_s = float(self._slow.duration)
                self.z_end = float(self._slow.at_time(self.slow_s)[0][0])
            else:
                self.z_end = self.z_slow

    def sample(self, tau_s: float) -> tuple[float, float, float]:
        """(z, vz, az) ``tau_s`` after the start (at rest at ``z0`` before it)."""
        traj = self._traj
        if traj is None or tau_s <= 0.0:
            return self.z0, 0.0, 0.0
        if tau_s >= self.t_slow:
            tau2 = tau_s - self.t_slow
            slow = self._slow
            if slow is None or tau2 >= self.slow_s:
                return self.z_end + self.v_end * (tau2 - self.slow_s), self.v_end, 0.0
            ps, vs, as_ = slow.at_time(tau2)
            return ps[0], vs[0], as_[0]
        if tau_s >= self.ramp_s:
            return self.z_ramp + self.v_mps * (tau_s - self.ramp_s), self.v_mps, 0.0
        ps, vs, as_ = traj.at_time(tau_s)
        return ps[0], vs[0], as_[0]


def speed_change(z: float, v_from: float, v_to: float, a_max: float, j_max: float) -> Trajectory:
    """Ruckig's velocity interface, one axis: from (``z``, ``v_from``, no acceleration) to ``v_to``, time-optimal
    under ``a_max`` and ``j_max``; ``at_time(t)`` gives (position, velocity, acceleration) lists."""
    inp = InputParameter(1)
    inp.control_interface = ControlInterface.Velocity
    inp.current_position, inp.current_velocity, inp.current_acceleration = [z], [v_from], [0.0]
    inp.target_velocity, inp.target_acceleration = [v_to], [0.0]
    inp.max_velocity, inp.max_acceleration, inp.max_jerk = [max(abs(v_from), abs(v_to))], [a_max], [j_max]
    inp.min_acceleration = [-a_max]
    traj = Trajectory(1)
    result = Ruckig(1).calculate(inp, traj)
    if result not in (Result.Working, Result.Finished):
        raise ValueError(f"no profile from {v_from} to {v_to} m/s under a_max {a_max}, j_max {j_max}: {result}")
    return traj
