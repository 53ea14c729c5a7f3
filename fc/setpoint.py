"""Offboard setpoints: SET_POSITION_TARGET_LOCAL_NED in, the cascade's ENU ``Setpoint`` out. Pure (time passed in).

A sample is accepted or refused as a whole (the last good one is kept on refusal). ``type_mask`` follows PX4's
POSITION_TARGET_TYPEMASK: a set bit means "ignore this field". Each of the position, velocity and acceleration
groups is used entirely or ignored entirely (an ignored group is zero); position must be used (velocity-only and
acceleration-only setpoints come later); ``FORCE_SET`` is refused; yaw is either used (optionally with a
yaw-rate feed-forward) or ignored together with yaw rate (then the caller's hold yaw is flown). A NaN or
infinity in a used field refuses the sample. Frame: ``MAV_FRAME_LOCAL_NED`` only.

Time (docs/sitl.md): ``time_boot_ms`` stamps the sample in fc time (simulated ms), 0 means "now" (the
receipt time). At time ``t`` the sample is propagated with its feed-forward over
``dt = t - max(stamp, t_arm)``: ``p + v dt + a dt^2 / 2``, ``v + a dt``, ``yaw + yaw_rate dt``.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from fc.control.cascade import Setpoint
from sitl_common import frames

MAV_FRAME_LOCAL_NED = 1

# POSITION_TARGET_TYPEMASK (bit set = ignore)
IGNORE_X = 1
IGNORE_Y = 2
IGNORE_Z = 4
IGNORE_VX = 8
IGNORE_VY = 16
IGNORE_VZ = 32
IGNORE_AX = 64
IGNORE_AY = 128
IGNORE_AZ = 256
FORCE_SET = 512
IGNORE_YAW = 1024
IGNORE_YAW_RATE = 2048
IGNORE_POSITION = IGNORE_X | IGNORE_Y | IGNORE_Z
IGNORE_VELOCITY = IGNORE_VX | IGNORE_VY | IGNORE_VZ
IGNORE_ACCELERATION = IGNORE_AX | IGNORE_AY | IGNORE_AZ

#: A setpoint that arrived within this window (either clock) allows entering OFFBOARD.
FRESH_WINDOW_US = 500_000
FRESH_WINDOW_S = 0.5

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)


class Sample(NamedTuple):
    """One accepted setpoint, already in the paper's frame (ENU, yaw from East, counter-clockwise)."""

    stamp_us: int  # fc (simulated) time the sample refers to
    pos: Vec3
    vel: Vec3
    acc: Vec3
    yaw: float | None  # None: yaw ignored, the caller's hold yaw is flown
    yaw_rate: float
    received_us: int  # simulated time of receipt
    received_wall_s: float  # wall time of receipt (freshness only)


class SetpointError(ValueError):
    """A setpoint that is not accepted; the message says why (for a STATUSTEXT)."""


def _group(mask: int, bits: int, name: str) -> bool:
    """True if the group is used; a group partly ignored is refused."""
    got = mask & bits
    if got == 0:
        return True
    if got == bits:
        return False
    raise SetpointError(f"setpoint: partial {name} mask not supported")


def _finite(values: tuple[float, ...], name: str) -> None:
    for v in values:
        if not math.isfinite(v):
            raise SetpointError(f"setpoint: non-finite {name}")


def sample_from_local_ned(
    *,
    coordinate_frame: int,
    type_mask: int,
    time_boot_ms: int,
    x: float,
    y: float,
    z: float,
    vx: float,
    vy: float,
    vz: float,
    afx: float,
    afy: float,
    afz: float,
    yaw: float,
    yaw_rate: float,
    now_us: int,
    now_wall_s: float = 0.0,
) -> Sample:
    """Validate and convert one SET_POSITION_TARGET_LOCAL_NED; raises :class:`SetpointError`."""
    if coordinate_frame != MAV_FRAME_LOCAL_NED:
        raise SetpointError(f"setpoint: frame {coordinate_frame} not supported (LOCAL_NED only)")
    mask = int(type_mask)
    use_pos = _group(mask, IGNORE_POSITION, "position")
    use_vel = _group(mask, IGNORE_VELOCITY, "velocity")
    use_acc = _group(mask, IGNORE_ACCELERATION, "acceleration")
    use_yaw = not mask & IGNORE_YAW
    use_rate = not mask & IGNORE_YAW_RATE
    if not use_pos:
        raise SetpointError("setpoint: velocity/acceleration-only not supported yet")
    if use_acc and mask & FORCE_SET:
        raise SetpointError("setpoint: force setpoints not supported")
    if use_rate and not use_yaw:
        raise SetpointError("setpoint: yaw rate without yaw not supported yet")
    pos_ned = (x, y, z)
    _finite(pos_ned, "position")
    vel_ned = (vx, vy, vz) if use_vel else _ZERO
    acc_ned = (afx, afy, afz) if use_acc else _ZERO
    _finite(vel_ned, "velocity")
    _finite(acc_ned, "acceleration")
    if use_yaw:
        _finite((yaw,), "yaw")
    rate = yaw_rate if use_rate else 0.0
    _finite((rate,), "yaw rate")
    stamp_us = int(time_boot_ms) * 1000 if time_boot_ms else now_us
    return Sample(
        stamp_us=stamp_us,
        pos=frames.ned_to_enu(pos_ned),
        vel=frames.ned_to_enu(vel_ned),
        acc=frames.ned_to_enu(acc_ned),
        yaw=frames.yaw_ned_to_enu(yaw) if use_yaw else None,
        yaw_rate=frames.yaw_rate_ned_to_enu(rate),
        received_us=now_us,
        received_wall_s=now_wall_s,
    )


def propagate(sample: Sample, t_us: int, t_arm_us: int, hold_yaw: float) -> Setpoint:
    """The sample at ``t_us`` (docs/sitl.md): feed-forward over ``dt = t - max(stamp, t_arm)``."""
    dt = (t_us - max(sample.stamp_us, t_arm_us)) * 1e-6
    p, v, a = sample.pos, sample.vel, sample.acc
    h = 0.5 * dt * dt
    if sample.yaw is None:
        yaw = hold_yaw
    else:
        yaw = frames.wrap_pi(sample.yaw + sample.yaw_rate * dt) if sample.yaw_rate else sample.yaw
    return Setpoint(
        pos=(p[0] + v[0] * dt + a[0] * h, p[1] + v[1] * dt + a[1] * h, p[2] + v[2] * dt + a[2] * h),
        vel=(v[0] + a[0] * dt, v[1] + a[1] * dt, v[2] + a[2] * dt),
        acc=a,
        yaw_rad=yaw,
        yaw_rate_radps=sample.yaw_rate,
    )


class SetpointStore:
    """The latest good offboard sample, with counters. ``setpoint_at`` gives the cascade's setpoint at a time."""

    __slots__ = ("accepted", "latest", "refused")

    def __init__(self) -> None:
        self.latest: Sample | None = None
        self.accepted = 0
        self.refused = 0

    def submit(self, now_us: int, now_wall_s: float = 0.0, **fields: float) -> str | None:
        """Offer one SET_POSITION_TARGET_LOCAL_NED (its fields by name): ``None`` if accepted, else why not."""
        try:
            sample = sample_from_local_ned(now_us=now_us, now_wall_s=now_wall_s, **fields)
        except SetpointError as exc:
            self.refused += 1
            return str(exc)
        self.latest = sample
        self.accepted += 1
        return None

    @property
    def has_setpoint(self) -> bool:
        return self.latest is not None

    def fresh(self, now_us: int, now_wall_s: float) -> bool:
        """A sample arrived within the last 0.5 s of simulated time or of wall time.

        Simulated time is the vehicle's clock (as in PX4 lockstep); wall time is the GCS's, which matters when the
        simulation runs many times faster than real time.
        """
        s = self.latest
        if s is None:
            return False
        return now_us - s.received_us <= FRESH_WINDOW_US or now_wall_s - s.received_wall_s <= FRESH_WINDOW_S

    def setpoint_at(self, t_us: int, t_arm_us: int, hold_yaw: float) -> Setpoint | None:
        """The setpoint at ``t_us`` (armed at ``t_arm_us``); ``None`` if no sample was ever accepted."""
        s = self.latest
        if s is None:
            return None
        return propagate(s, t_us, t_arm_us, hold_yaw)

    def clear(self) -> None:
        """Forget the sample (a new time base)."""
        self.latest = None
