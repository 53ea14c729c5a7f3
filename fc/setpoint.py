"""Offboard setpoints in, the cascade's ENU ``Setpoint`` out; the references of the AUTO modes. Pure (time passed in).

SET_POSITION_TARGET_LOCAL_NED, as PX4's ``mavlink_receiver`` takes it (``type_mask`` bit set = ignore):

- frames ``MAV_FRAME_LOCAL_NED`` and ``MAV_FRAME_BODY_NED``. In BODY_NED the position fields are ignored (as PX4
  does), the velocity is rotated by the vehicle's heading and the acceleration by its full attitude; yaw stays
  absolute. Other frames are refused.
- Per axis, each of position, velocity and acceleration is used or ignored; an axis must use at least one of them,
  and x and y must use position alike and velocity alike (PX4's ``PositionControl`` input check). So position,
  velocity, acceleration, position + velocity, position + velocity + acceleration, and per-axis mixes such as
  horizontal position with vertical velocity, all fly. ``FORCE_SET`` with acceleration is refused.
- Yaw used (optionally with a yaw-rate feed-forward), yaw rate alone (the yaw reference integrates it from the
  yaw at the time), or neither (the caller's hold yaw is flown).
- A NaN or infinity in a used field refuses the sample; so does a position outside the geofence
  (``Fence``: horizontal distance and height from home). A refused sample leaves the last good one in force.

How each axis is flown by the paper's position PD (Eq. 19), which needs a position reference:

- position axis: ``p + v dt + a dt^2 / 2``, ``v + a dt``, ``a`` with ``dt = t - max(stamp, t_arm)``
  (docs/sitl.md; a zero stamp means "now");
- velocity axis (no position): a moving reference ``p_ref += v_ref dt`` integrated tick by tick from the
  measured position, kept within ``LEASH_M`` of the measurement (so a saturated or blocked vehicle does not
  build up a distant target) and inside the fence; ``v_ref`` and ``a_ref`` as above;
- acceleration axis (no position, no velocity): the reference follows the measurement (``p_ref`` = measured
  position, ``v_ref`` = measured velocity) so only the acceleration feed-forward acts, as PX4's acceleration
  setpoints do.

Propagation stops ``horizon_us`` after the sample arrived (the offboard loss timeout ``COM_OF_LOSS_T``): beyond
that the reference stands still where the propagation left it, until the failsafe takes over.

SET_ATTITUDE_TARGET: quaternion (body FRD in NED) and normalised thrust, see :func:`attitude_from_target`.
"""

from __future__ import annotations

import math
import struct
from operator import itemgetter
from typing import Any, NamedTuple

import numpy as np

from fc.control.cascade import Setpoint
from fc.state import RING, SLOT_FULL, SLOT_HAS_RATE, SLOT_HAS_YAW, STATE, field, new_state, views
from sitl_common import frames

MAV_FRAME_LOCAL_NED = 1
MAV_FRAME_BODY_NED = 8

#: The SET_POSITION_TARGET_LOCAL_NED fields a sample is made of, in the order :meth:`SetpointStore.submit_values`
#: takes them (:func:`local_ned_values` picks them from a dict by name).
LOCAL_NED_FIELDS = ("coordinate_frame", "type_mask", "time_boot_ms", "x", "y", "z", "vx", "vy", "vz", "afx", "afy",
                    "afz", "yaw", "yaw_rate")
local_ned_values = itemgetter(*LOCAL_NED_FIELDS)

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

# ATTITUDE_TARGET_TYPEMASK (bit set = ignore)
ATT_IGNORE_ROLL_RATE = 1
ATT_IGNORE_PITCH_RATE = 2
ATT_IGNORE_YAW_RATE = 4
ATT_IGNORE_THRUST = 64
ATT_IGNORE_ATTITUDE = 128
ATT_IGNORE_RATES = ATT_IGNORE_ROLL_RATE | ATT_IGNORE_PITCH_RATE | ATT_IGNORE_YAW_RATE

#: A setpoint that arrived within this window (either clock) allows entering OFFBOARD (PX4: a stream > 2 Hz).
FRESH_WINDOW_US = 500_000
FRESH_WINDOW_S = 0.5
#: A velocity axis's moving reference stays within this distance (m) of the measured position.
LEASH_M = 1.0

Vec3 = tuple[float, float, float]
_ZERO: Vec3 = (0.0, 0.0, 0.0)
_NAN = math.nan


MAX_PENDING = RING - 1  # queued future samples kept at most (5 s of a 50 Hz stream)
# A setpoint stamp from 60 s behind to 5 s ahead of fc's clock is on that clock; any other means "now" (MAVSDK
# stamps with the host's uptime, hours away). 5 s leaves room for a script streaming 2 s ahead (gcs_scripts).
STAMP_BEHIND_US = 60_000_000
STAMP_AHEAD_US = 5_000_000


class SetpointError(ValueError):
    """A setpoint that is not accepted; the message says why (for a STATUSTEXT)."""


class Fence(NamedTuple):
    """The geofence around home (ENU): a horizontal radius and a height above/below home; 0 disables a limit."""

    home: Vec3
    max_hor_m: float = 0.0
    max_ver_m: float = 0.0

    def violation(self, pos: Vec3) -> str | None:
        """Why ``pos`` (ENU; NaN components are not checked) is outside, or ``None``."""
        h = self.home
        if self.max_hor_m > 0.0 and pos[0] == pos[0] and pos[1] == pos[1]:
            d = math.hypot(pos[0] - h[0], pos[1] - h[1])
            if d > self.max_hor_m:
                return f"outside geofence: {d:.1f} m from home > {self.max_hor_m:g} m"
        if self.max_ver_m > 0.0 and pos[2] == pos[2]:
            dz = abs(pos[2] - h[2])
            if dz > self.max_ver_m:
                return f"outside geofence: {dz:.1f} m vertical > {self.max_ver_m:g} m"
        return None

    def clamp(self, pos: list[float]) -> None:
        """Move ``pos`` (ENU, in place) back inside the fence."""
        h = self.home
        if self.max_hor_m > 0.0:
            dx, dy = pos[0] - h[0], pos[1] - h[1]
            d = math.hypot(dx, dy)
            if d > self.max_hor_m:
                k = self.max_hor_m / d
                pos[0], pos[1] = h[0] + dx * k, h[1] + dy * k
        if self.max_ver_m > 0.0:
            pos[2] = min(h[2] + self.max_ver_m, max(h[2] - self.max_ver_m, pos[2]))


class Sample(NamedTuple):
    """One accepted setpoint, in the paper's frame (ENU, yaw from East, counter-clockwise); NaN = not used."""

    stamp_us: int  # fc (simulated) time the sample refers to
    pos: Vec3
    vel: Vec3
    acc: Vec3
    yaw: float | None  # None: yaw not commanded
    yaw_rate: float | None  # None: yaw rate not commanded
    received_us: int  # simulated time of receipt
    received_wall_s: float  # wall time of receipt (freshness only)
    full: bool = False  # position, velocity and acceleration on every axis (what interpolate needs)


_new_sample = tuple.__new__


def _finite(values: tuple[float, ...], name: str) -> None:
    for v in values:
        if not math.isfinite(v):
            raise SetpointError(f"setpoint: non-finite {name}")


def _pick(mask: int, bits: tuple[int, int, int], values: Vec3, name: str) -> Vec3:
    """``values`` with NaN where the mask ignores an axis; a used non-finite value raises."""
    out = [_NAN, _NAN, _NAN]
    for i in range(3):
        if not mask & bits[i]:
            v = values[i]
            if not math.isfinite(v):
                raise SetpointError(f"setpoint: non-finite {name}")
            out[i] = float(v)
    return (out[0], out[1], out[2])


def _rotate_body(att_enu: Vec3, v_frd: Vec3, *, heading_only: bool) -> Vec3:
    """A body-NED/FRD vector into NED with the vehicle's heading (``heading_only``) or full attitude."""
    roll, pitch, yaw = frames.euler_enu_to_ned(att_enu)
    if heading_only:
        roll = pitch = 0.0
    cr, sr = math.cos(roll), math.sin(roll)
    cp, sp = math.cos(pitch), math.sin(pitch)
    cy, sy = math.cos(yaw), math.sin(yaw)
    x, y, z = v_frd
    return (
        cy * cp * x + (cy * sp * sr - sy * cr) * y + (cy * sp * cr + sy * sr) * z,
        sy * cp * x + (sy * sp * sr + cy * cr) * y + (sy * sp * cr - cy * sr) * z,
        -sp * x + cp * sr * y + cp * cr * z,
    )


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
    att_enu: Vec3 = _ZERO,
    fence: Fence | None = None,
) -> Sample:
    """Validate and convert one SET_POSITION_TARGET_LOCAL_NED; raises :class:`SetpointError`.

    ``att_enu`` is the vehicle's attitude now (for BODY_NED); ``fence`` the geofence positions must be inside.
    """
    return _sample((coordinate_frame, type_mask, time_boot_ms, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate),
                   now_us, now_wall_s, att_enu, fence)


def _sample(values: tuple[Any, ...], now_us: int, now_wall_s: float, att_enu: Vec3, fence: Fence | None) -> Sample:
    """:func:`sample_from_local_ned` of the fields in :data:`LOCAL_NED_FIELDS` order (positional: this runs for
    every sample of a 50 Hz stream)."""
    coordinate_frame, type_mask, time_boot_ms, x, y, z, vx, vy, vz, afx, afy, afz, yaw, yaw_rate = values
    mask = int(type_mask)
    frame = int(coordinate_frame)
    if frame not in (MAV_FRAME_LOCAL_NED, MAV_FRAME_BODY_NED):
        raise SetpointError(f"setpoint: frame {frame} not supported (LOCAL_NED, BODY_NED)")
    if frame == MAV_FRAME_BODY_NED:
        mask |= IGNORE_POSITION  # PX4 ignores body-frame positions
    pos = _pick(mask, (IGNORE_X, IGNORE_Y, IGNORE_Z), (x, y, z), "position")
    vel = _pick(mask, (IGNORE_VX, IGNORE_VY, IGNORE_VZ), (vx, vy, vz), "velocity")
    acc = _pick(mask, (IGNORE_AX, IGNORE_AY, IGNORE_AZ), (afx, afy, afz), "acceleration")
    if frame == MAV_FRAME_BODY_NED:
        # As PX4: a partly ignored body vector has its ignored components zero, and is rotated whole.
        if mask & IGNORE_VELOCITY != IGNORE_VELOCITY:
            vel = _rotate_body(att_enu, _zero_nan(vel), heading_only=True)
        if mask & IGNORE_ACCELERATION != IGNORE_ACCELERATION:
            acc = _rotate_body(att_enu, _zero_nan(acc), heading_only=False)
    # (plain comparisons, no generators: this runs for every sample of a 50 Hz stream)
    used_acc = acc[0] == acc[0] or acc[1] == acc[1] or acc[2] == acc[2]
    if used_acc and mask & FORCE_SET:
        raise SetpointError("setpoint: force setpoints not supported")
    used = (pos[0] == pos[0] or vel[0] == vel[0] or acc[0] == acc[0],
            pos[1] == pos[1] or vel[1] == vel[1] or acc[1] == acc[1],
            pos[2] == pos[2] or vel[2] == vel[2] or acc[2] == acc[2])
    if not (used[0] or used[1] or used[2]):
        raise SetpointError("setpoint: no position, velocity or acceleration")
    for i in range(3):
        if not used[i]:
            raise SetpointError(f"setpoint: axis {'xyz'[i]} has no position, velocity or acceleration")
    if (pos[0] == pos[0]) != (pos[1] == pos[1]) or (vel[0] == vel[0]) != (vel[1] == vel[1]):
        raise SetpointError("setpoint: x and y must use position and velocity alike")
    use_yaw = not mask & IGNORE_YAW
    use_rate = not mask & IGNORE_YAW_RATE
    if use_yaw:
        _finite((yaw,), "yaw")
    if use_rate:
        _finite((yaw_rate,), "yaw rate")
    pos_enu = frames.ned_to_enu(pos)
    if fence is not None:
        why = fence.violation(pos_enu)
        if why is not None:
            raise SetpointError(why)
    # Only a stamp on the vehicle's own clock means anything: MAVSDK, for one, stamps with the host's uptime
    # (PX4 ignores the field). A stamp more than STAMP_AHEAD_US ahead of fc's time or STAMP_BEHIND_US behind it
    # is not on that clock and is taken as "now".
    stamp_us = int(time_boot_ms) * 1000 if time_boot_ms else now_us
    if not now_us - STAMP_BEHIND_US <= stamp_us <= now_us + STAMP_AHEAD_US:
        stamp_us = now_us
    return _new_sample(Sample, (  # Sample's fields in order (its keyword __new__ costs several times more)
        stamp_us,
        pos_enu,
        frames.ned_to_enu(vel),
        frames.ned_to_enu(acc),
        frames.yaw_ned_to_enu(yaw) if use_yaw else None,
        frames.yaw_rate_ned_to_enu(yaw_rate) if use_rate else None,
        now_us,
        now_wall_s,
        (pos[0] == pos[0] and pos[1] == pos[1] and pos[2] == pos[2] and vel[0] == vel[0] and vel[1] == vel[1]
         and vel[2] == vel[2] and acc[0] == acc[0] and acc[1] == acc[1] and acc[2] == acc[2]),
    ))


def _zero_nan(v: Vec3) -> Vec3:
    return (v[0] if v[0] == v[0] else 0.0, v[1] if v[1] == v[1] else 0.0, v[2] if v[2] == v[2] else 0.0)


def propagate(sample: Sample, t_us: int, t_arm_us: int, hold_yaw: float, *,
              horizon_us: int | None = None) -> Setpoint:
    """A position-axis sample at ``t_us`` (docs/sitl.md): feed-forward over ``dt = t - max(stamp, t_arm)``.

    Axes without a position come out as NaN positions (:class:`SetpointStore` fills them in). Beyond
    ``horizon_us`` after the sample's receipt the reference stops where the propagation left it.
    (:func:`propagate_core` on the sample's fields: the one implementation, which fc's compiled exchange kernel
    calls too.)
    """
    p, v, a = sample.pos, sample.vel, sample.acc
    yaw = sample.yaw
    r = propagate_core(t_us, t_arm_us, sample.stamp_us, sample.received_us, -1 if horizon_us is None else horizon_us,
                       p[0], p[1], p[2], v[0], v[1], v[2], a[0], a[1], a[2], 0.0 if yaw is None else yaw,
                       yaw is not None, sample.yaw_rate or 0.0, hold_yaw)
    return Setpoint(pos=(r[0], r[1], r[2]), vel=(r[3], r[4], r[5]), acc=(r[6], r[7], r[8]), yaw_rad=r[9],
                    yaw_rate_radps=r[10])


def propagate_core(t_us: int, t_arm_us: int, stamp_us: int, received_us: int, horizon_us: int, px: float,
                   py: float, pz: float, vx: float, vy: float, vz: float, ax: float, ay: float, az: float,
                   yaw: float, has_yaw: bool, rate: float, hold_yaw: float) -> tuple[float, ...]:
    """:func:`propagate` on plain values (``horizon_us`` -1: none; ``rate`` 0 when not commanded): pos, vel, acc
    (3 each), yaw, yaw rate."""
    base = max(stamp_us, t_arm_us)
    moving = 1.0
    if horizon_us >= 0:
        limit = max(received_us, base) + horizon_us
        if t_us > limit:
            t_us = limit
            moving = 0.0
    dt_us = t_us - base
    dt = dt_us * 1e-6
    h = 0.5 * dt * dt
    vx = vx if vx == vx else 0.0
    vy = vy if vy == vy else 0.0
    vz = vz if vz == vz else 0.0
    ax = ax if ax == ax else 0.0
    ay = ay if ay == ay else 0.0
    az = az if az == az else 0.0
    out_yaw = yaw if has_yaw else hold_yaw
    if rate != 0.0 and has_yaw:
        out_yaw = frames.wrap_pi(out_yaw + rate * dt)
    return (px + vx * dt + ax * h, py + vy * dt + ay * h, pz + vz * dt + az * h,  # NaN stays NaN
            (vx + ax * dt) * moving, (vy + ay * dt) * moving, (vz + az * dt) * moving,
            ax * moving, ay * moving, az * moving, out_yaw, rate * moving)


def interpolate(s0: Sample, s1: Sample, t_us: int, hold_yaw: float = 0.0) -> Setpoint | None:
    """Between two samples of a full position/velocity/acceleration stream (``s0.stamp <= t < s1.stamp``):
    each level a cubic Hermite of its own samples and their derivatives - position from (p, v), velocity from
    (v, a), acceleration the derivative of the velocity's cubic - and yaw linear. ``None`` if either sample lacks
    position, velocity or acceleration on some axis (then propagation applies).

    On the paper's helix (r = 1 m, w = 3 rad/s) streamed at 50 Hz in float32 (as SET_POSITION_TARGET_LOCAL_NED
    carries it) this is within 4.5e-7 m, 2.2e-7 m/s and 2.8e-5 m/s^2 of the trajectory (the position error is
    the samples' float32 rounding). Linear acceleration errs by r w^4 h^2 / 8 = 4e-3 m/s^2 at mid-interval, which
    the attitude feed-forward (the difference of two tilt references over one position period) amplifies into
    tenths of rad/s^2 of command; the quintic Hermite on position, exact to 1e-12 m in real numbers, takes its
    acceleration as the second derivative of float32 positions (7e-3 m/s^2). Propagating the nearer sample with
    constant acceleration errs by up to r w^3 (10 ms) = 0.27 m/s^2. (:func:`interpolate_core`: the one
    implementation, which fc's compiled exchange kernel calls too.)
    """
    h_us = s1.stamp_us - s0.stamp_us
    if h_us <= 0 or not (s0.full and s1.full):
        return None
    (px0, py0, pz0), (px1, py1, pz1) = s0.pos, s1.pos
    (vx0, vy0, vz0), (vx1, vy1, vz1) = s0.vel, s1.vel
    (ax0, ay0, az0), (ax1, ay1, az1) = s0.acc, s1.acc
    y0, y1 = s0.yaw, s1.yaw
    r = interpolate_core(t_us, s0.stamp_us, s1.stamp_us, px0, py0, pz0, vx0, vy0, vz0, ax0, ay0, az0,
                         px1, py1, pz1, vx1, vy1, vz1, ax1, ay1, az1, 0.0 if y0 is None else y0, y0 is not None,
                         0.0 if y1 is None else y1, y1 is not None, s0.yaw_rate or 0.0, hold_yaw)
    return Setpoint(pos=(r[0], r[1], r[2]), vel=(r[3], r[4], r[5]), acc=(r[6], r[7], r[8]), yaw_rad=r[9],
                    yaw_rate_radps=r[10])


def interpolate_core(t_us: int, stamp0_us: int, stamp1_us: int, px0: float, py0: float, pz0: float, vx0: float,
                     vy0: float, vz0: float, ax0: float, ay0: float, az0: float, px1: float, py1: float,
                     pz1: float, vx1: float, vy1: float, vz1: float, ax1: float, ay1: float, az1: float,
                     yaw0: float, has_yaw0: bool, yaw1: float, has_yaw1: bool, rate0: float,
                     hold_yaw: float) -> tuple[float, ...]:
    """:func:`interpolate` on plain values (``stamp0 < stamp1``, both samples full; ``rate0`` 0 when not
    commanded): pos, vel, acc (3 each), yaw, yaw rate."""
    h_us = stamp1_us - stamp0_us
    h = h_us * 1e-6
    u = (t_us - stamp0_us) / h_us
    u2, u3 = u * u, u * u * u
    h00, h10, h01, h11 = 2 * u3 - 3 * u2 + 1, u3 - 2 * u2 + u, -2 * u3 + 3 * u2, u3 - u2
    d00, d10, d01, d11 = (6 * u2 - 6 * u) / h, 3 * u2 - 4 * u + 1, (-6 * u2 + 6 * u) / h, 3 * u2 - 2 * u
    yaw = hold_yaw
    if has_yaw0:
        yaw = yaw0
        if has_yaw1:
            yaw = frames.wrap_pi(yaw0 + u * frames.wrap_pi(yaw1 - yaw0))
    return (h00 * px0 + h10 * h * vx0 + h01 * px1 + h11 * h * vx1,
            h00 * py0 + h10 * h * vy0 + h01 * py1 + h11 * h * vy1,
            h00 * pz0 + h10 * h * vz0 + h01 * pz1 + h11 * h * vz1,
            h00 * vx0 + h10 * h * ax0 + h01 * vx1 + h11 * h * ax1,
            h00 * vy0 + h10 * h * ay0 + h01 * vy1 + h11 * h * ay1,
            h00 * vz0 + h10 * h * az0 + h01 * vz1 + h11 * h * az1,
            d00 * vx0 + d10 * ax0 + d01 * vx1 + d11 * ax1,
            d00 * vy0 + d10 * ay0 + d01 * vy1 + d11 * ay1,
            d00 * vz0 + d10 * az0 + d01 * vz1 + d11 * az1,
            yaw, rate0)


def due_promotions(r: Any, t_us: int) -> int:
    """How many queued samples of the store's ring (record ``r``, ``fc.state``) are due at ``t_us`` (stamped at or
    before it): the store's promotion, which fc's compiled exchange runs too (the one implementation)."""
    head = r["sp_head"]
    count = r["sp_count"]
    k = 0
    while k + 1 < count and r["ring_stamp"][(head + k + 1) % RING] <= t_us:
        k += 1
    return k


def promote(r: Any, k: int) -> None:
    """The ``k`` first queued samples were due: the last of them is the latest now."""
    if k:
        r["sp_head"] = (r["sp_head"] + k) % RING
        r["sp_count"] -= k


# A ring slot's fields packed straight into the record's bytes, at the offsets of STATE (fc.state).
_OFFSET = {name: STATE.fields[name][1] for name in ("ring_stamp", "ring_received", "ring_wall", "ring_flags", "ring")}
_PACK_I64 = struct.Struct("<q").pack_into
_PACK_F64 = struct.Struct("<d").pack_into
_PACK_VALUES = struct.Struct("<11d").pack_into
_SLOT_VALUES_BYTES = 11 * 8
assert STATE.fields["ring"][0].shape == (RING, 11) and STATE.fields["ring_wall"][0].base == np.float64


def _write_slot(raw: memoryview, i: int, s: Sample) -> None:
    """Sample ``s`` into ring slot ``i`` (``raw``: the record's bytes, :func:`record_bytes`)."""
    _PACK_I64(raw, _OFFSET["ring_stamp"] + 8 * i, s.stamp_us)
    _PACK_I64(raw, _OFFSET["ring_received"] + 8 * i, s.received_us)
    _PACK_F64(raw, _OFFSET["ring_wall"] + 8 * i, s.received_wall_s)
    _PACK_I64(raw, _OFFSET["ring_flags"] + 8 * i, (SLOT_HAS_YAW if s.yaw is not None else 0)
              | (SLOT_HAS_RATE if s.yaw_rate is not None else 0) | (SLOT_FULL if s.full else 0))
    pos, vel, acc = s.pos, s.vel, s.acc
    _PACK_VALUES(raw, _OFFSET["ring"] + _SLOT_VALUES_BYTES * i, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2],
                 acc[0], acc[1], acc[2], 0.0 if s.yaw is None else s.yaw, 0.0 if s.yaw_rate is None else s.yaw_rate)


def record_bytes(record: np.ndarray) -> memoryview:
    """The bytes of the one-element STATE array ``record``, writable (:func:`_write_slot`)."""
    return memoryview(record.view(np.uint8))


def _copy_slot(v: dict[str, np.ndarray], src: int, dst: int) -> None:
    for name in ("ring_stamp", "ring_received", "ring_wall", "ring_flags", "ring"):
        a = v[name][0]
        a[dst] = a[src]


def _read_slot(v: dict[str, np.ndarray], i: int) -> Sample:
    x = v["ring"][0, i].tolist()
    flags = v["ring_flags"].item(0, i)
    return Sample(v["ring_stamp"].item(0, i), (x[0], x[1], x[2]), (x[3], x[4], x[5]), (x[6], x[7], x[8]),
                  x[9] if flags & SLOT_HAS_YAW else None, x[10] if flags & SLOT_HAS_RATE else None,
                  v["ring_received"].item(0, i), v["ring_wall"].item(0, i), bool(flags & SLOT_FULL))


class SetpointStore:
    """The latest good offboard sample and the queued ones, with counters; ``setpoint_at`` gives the cascade's
    setpoint at a time. The samples live in the exchange record's ring (``fc.state``: ``ring*``, ``sp_head``,
    ``sp_count``), which fc's compiled exchange reads and advances too; ``latest`` and ``pending`` read it."""

    __slots__ = ("_newest", "_raw", "_ref_pos", "_ref_yaw", "accepted", "attitude", "record", "refused", "views")

    attitude_active = field("attitude_active")  # a SET_ATTITUDE_TARGET (not a position sample) came last
    _last_t = field("sp_last_t", optional=True)
    _head = field("sp_head")
    _count = field("sp_count")

    def __init__(self, *, record: np.ndarray | None = None) -> None:
        """``record``: the exchange record (``fc.state``) holding the samples (a fresh one if None)."""
        self.record = record if record is not None else new_state()
        self.views = views(self.record)
        self._raw = record_bytes(self.record)
        # Samples stamped ahead of the vehicle's clock wait in the ring until they are the nearest to a tick: a GCS
        # that streams ahead of time then gives the same references whatever its latency (docs/sitl.md).
        self._count = 0
        self.newest = None  # the last sample to arrive (for freshness), pending or not
        self.accepted = 0
        self.refused = 0
        self._ref_pos: list[float | None] = [None, None, None]  # moving references of velocity axes
        self._ref_yaw: float | None = None  # integrated yaw of a yaw-rate-only setpoint
        self._last_t = None
        # SET_ATTITUDE_TARGET: the latest accepted one, and whether it (not a position sample) came last.
        self.attitude: AttitudeTarget | None = None
        self.attitude_active = False

    # ---- the ring ----------------------------------------------------------------------------------------
    @property
    def newest(self) -> Sample | None:
        return self._newest

    @newest.setter
    def newest(self, sample: Sample | None) -> None:
        self._newest = sample
        self.views["newest_stamp"][0] = 0 if sample is None else sample.stamp_us

    @property
    def latest(self) -> Sample | None:
        """The sample in force (None: none accepted yet)."""
        return _read_slot(self.views, self._head) if self._count > 0 else None

    @property
    def pending(self) -> list[Sample]:
        """The queued samples, in stamp order."""
        head = self._head
        return [_read_slot(self.views, (head + 1 + i) % RING) for i in range(self._count - 1)]

    def _queue(self, sample: Sample) -> None:
        """``sample`` (stamped ahead, a latest in force) into the queue where a stable sort by stamp puts it."""
        v = self.views
        head = self._head
        count = self._count
        stamps = v["ring_stamp"][0]
        if count - 1 >= MAX_PENDING:  # full: the first queued sample goes (the latest moves into its slot)
            nxt = (head + 1) % RING
            _copy_slot(v, head, nxt)
            head = nxt
            count -= 1
            self._head = head
        k = count  # the sample's place, from the latest: after every queued one not stamped after it
        while k > 1 and stamps[(head + k - 1) % RING] > sample.stamp_us:
            k -= 1
        for j in range(count, k, -1):  # (out of order only: a stream in time order moves nothing)
            _copy_slot(v, (head + j - 1) % RING, (head + j) % RING)
        _write_slot(self._raw, (head + k) % RING, sample)
        self._count = count + 1

    def submit(self, now_us: int, now_wall_s: float = 0.0, *, att_enu: Vec3 = _ZERO, fence: Fence | None = None,
               **fields: float) -> str | None:
        """Offer one SET_POSITION_TARGET_LOCAL_NED (its fields by name): ``None`` if accepted, else why not."""
        return self.submit_values(now_us, now_wall_s, local_ned_values(fields), att_enu, fence)

    def submit_values(self, now_us: int, now_wall_s: float, values: tuple[Any, ...], att_enu: Vec3 = _ZERO,
                      fence: Fence | None = None) -> str | None:
        """:meth:`submit` of the fields in :data:`LOCAL_NED_FIELDS` order."""
        try:
            sample = _sample(values, now_us, now_wall_s, att_enu, fence)
        except SetpointError as exc:
            self.refused += 1
            return str(exc)
        for i in range(3):
            if sample.pos[i] == sample.pos[i] or sample.vel[i] != sample.vel[i]:
                self._ref_pos[i] = None  # position (or acceleration-only) axis: no moving reference
        if not (sample.yaw is None and sample.yaw_rate is not None):
            self._ref_yaw = None  # yaw commanded, or not at all: no integrated yaw
        self.accepted += 1
        self.newest = sample
        self.attitude_active = False
        if sample.stamp_us > now_us and self._count > 0:
            self._queue(sample)
        else:  # a sample for now supersedes any queued ones
            _write_slot(self._raw, self._head, sample)
            self._count = 1
        return None

    def _select(self, t_us: int) -> tuple[Sample | None, Sample | None]:
        """Promote queued samples that are due; return the current sample and the next queued one (if any)."""
        if self._count == 0:
            return None, None
        r = self.record[0]
        promote(r, due_promotions(r, t_us))
        head = self._head
        return _read_slot(self.views, head), (_read_slot(self.views, (head + 1) % RING) if self._count > 1 else None)

    @property
    def has_setpoint(self) -> bool:
        return self._count > 0

    def fresh(self, now_us: int, now_wall_s: float) -> bool:
        """A sample arrived within the last 0.5 s of simulated time or of wall time.

        Simulated time is the vehicle's clock (as in PX4 lockstep); wall time is the GCS's, which matters when the
        simulation runs many times faster than real time.
        """
        s = self.newest
        if s is None:
            return False
        return now_us - s.received_us <= FRESH_WINDOW_US or now_wall_s - s.received_wall_s <= FRESH_WINDOW_S

    def age(self, now_us: int, now_wall_s: float) -> tuple[float, float]:
        """Seconds since the latest sample arrived, (simulated, wall); infinite without one."""
        s = self.newest
        if s is None:
            return math.inf, math.inf
        return (now_us - s.received_us) * 1e-6, now_wall_s - s.received_wall_s

    def setpoint_at(self, t_us: int, t_arm_us: int, hold_yaw: float, *, meas_pos: Vec3 = _ZERO,
                    meas_vel: Vec3 = _ZERO, meas_yaw: float = 0.0, horizon_us: int | None = None,
                    fence: Fence | None = None) -> Setpoint | None:
        """The setpoint at ``t_us`` (armed at ``t_arm_us``); ``None`` if no sample was ever accepted.

        Call it once per position-loop tick: velocity axes and a yaw-rate-only yaw integrate from the last call.
        """
        s, nxt = self._select(t_us)
        if s is None:
            return None
        sp = None
        if nxt is not None and s.stamp_us >= t_arm_us:
            sp = interpolate(s, nxt, t_us, hold_yaw)
        if sp is None:
            sp = propagate(s, t_us, t_arm_us, hold_yaw, horizon_us=horizon_us)
        last = self._last_t
        self._last_t = t_us
        dt = 0.0 if last is None or t_us < last else (t_us - last) * 1e-6
        pos = sp.pos
        yaw_integrates = s.yaw is None and s.yaw_rate is not None
        if pos[0] == pos[0] and pos[1] == pos[1] and pos[2] == pos[2] and not yaw_integrates:
            return sp  # the common case: a position setpoint
        p = list(pos)
        v = list(sp.vel)
        ref = self._ref_pos
        for i in range(3):
            if p[i] == p[i]:
                continue
            if s.vel[i] == s.vel[i]:
                r = ref[i]
                r = meas_pos[i] if r is None else r + v[i] * dt
                r = min(meas_pos[i] + LEASH_M, max(meas_pos[i] - LEASH_M, r))
                ref[i] = r
                p[i] = r
            else:  # acceleration only: the reference follows the vehicle, only the feed-forward acts
                p[i] = meas_pos[i]
                v[i] = meas_vel[i]
        if fence is not None:
            fence.clamp(p)
            for i in range(3):
                if ref[i] is not None:
                    ref[i] = p[i]
        yaw = sp.yaw_rad
        if yaw_integrates:
            ry = self._ref_yaw
            ry = meas_yaw if ry is None else frames.wrap_pi(ry + sp.yaw_rate_radps * dt)
            self._ref_yaw = ry
            yaw = ry
        return Setpoint(pos=(p[0], p[1], p[2]), vel=(v[0], v[1], v[2]), acc=sp.acc, yaw_rad=yaw,
                        yaw_rate_radps=sp.yaw_rate_radps)

    def submit_attitude(self, target: AttitudeTarget) -> None:
        """An accepted SET_ATTITUDE_TARGET (:func:`attitude_from_target`): OFFBOARD flies it until a position
        sample arrives."""
        self.attitude = target
        self.attitude_active = True

    @property
    def has_any(self) -> bool:
        """A position sample or an attitude target was ever accepted (OFFBOARD may be entered)."""
        return self._count > 0 or self.attitude is not None

    def fresh_any(self, now_us: int, now_wall_s: float) -> bool:
        """:meth:`fresh`, or an attitude target within the same window."""
        a = self.attitude
        return self.fresh(now_us, now_wall_s) or (a is not None and (now_us - a.received_us <= FRESH_WINDOW_US
                                                                     or now_wall_s - a.received_wall_s
                                                                     <= FRESH_WINDOW_S))

    def offboard_age(self, now_us: int, now_wall_s: float) -> tuple[float, float]:
        """Simulated (us) and wall (s) time since the latest accepted offboard setpoint of either kind (inf: none)."""
        s = self.newest
        age_us, age_wall = (math.inf, math.inf) if s is None else (now_us - s.received_us,
                                                                    now_wall_s - s.received_wall_s)
        a = self.attitude
        if a is not None:
            age_us = min(age_us, now_us - a.received_us)
            age_wall = min(age_wall, now_wall_s - a.received_wall_s)
        return age_us, age_wall

    def restart_references(self) -> None:
        """Start moving references afresh from the measurement at the next call (entering OFFBOARD)."""
        self._ref_pos = [None, None, None]
        self._ref_yaw = None
        self._last_t = None

    def clear(self) -> None:
        """Forget the samples and the attitude target (a new time base)."""
        self._count = 0
        self.newest = None
        self.attitude = None
        self.restart_references()


# ---- SET_ATTITUDE_TARGET -------------------------------------------------------------------------------------
class AttitudeTarget(NamedTuple):
    """An accepted SET_ATTITUDE_TARGET in the paper's frame: ZYX Euler reference (rad) and U1 (m/s^2)."""

    att: Vec3
    thrust_mps2: float
    received_us: int
    received_wall_s: float


def attitude_from_target(*, type_mask: int, q: tuple[float, float, float, float], thrust: float,
                         thrust_max_mps2: float, tilt_max_rad: float, now_us: int,
                         now_wall_s: float = 0.0) -> AttitudeTarget:
    """Validate and convert one SET_ATTITUDE_TARGET; raises :class:`SetpointError`.

    The quaternion (w, x, y, z; body FRD in NED) is flown as the attitude loop's reference; the body rates are
    ignored (the attitude PD has no rate reference without ``attitude.feedforward``). ``thrust`` is PX4's
    normalised collective thrust 0..1, mapped linearly onto 0..u_M: ``U1 = thrust * thrust_max_mps2`` (with the
    paper's u_M = 4 g, hover is thrust = g / u_M = 0.25). Roll and pitch beyond the tilt limit are refused.
    """
    mask = int(type_mask)
    if mask & ATT_IGNORE_ATTITUDE:
        raise SetpointError("attitude target: body-rate-only setpoints not supported")
    if mask & ATT_IGNORE_THRUST:
        raise SetpointError("attitude target: thrust must be given")
    _finite(tuple(q), "quaternion")
    _finite((thrust,), "thrust")
    n = math.sqrt(sum(c * c for c in q))
    if not 0.9 < n < 1.1:
        raise SetpointError("attitude target: quaternion not normalised")
    if not 0.0 <= thrust <= 1.0:
        raise SetpointError("attitude target: thrust outside 0..1")
    w, x, y, z = (c / n for c in q)
    att = frames.euler_ned_to_enu(frames.euler_from_quat((w, x, y, z)))
    if abs(att[0]) > tilt_max_rad or abs(att[1]) > tilt_max_rad:
        raise SetpointError("attitude target: tilt beyond the limit")
    return AttitudeTarget(att, thrust * thrust_max_mps2, now_us, now_wall_s)
