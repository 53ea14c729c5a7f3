"""fc's per-exchange hot path as one compiled call: simlink's state datagram in, the reply datagram and the
``/fc/tick`` record out (numba).

In the steady states of a flight (disarmed on the ground; armed in a hold: AUTO.LOITER, POSCTL, ... once the hold
was entered; airborne) an exchange is always the same work: check the datagram, decode ODOMETRY, convert NED to
the paper frame, check it is finite, run the cascade's due loops on the hold setpoint, the land detector,
frame HIL_ACTUATOR_CONTROLS and pack the log record. :func:`exchange` does all of it in one call over flat
preallocated arrays; the process shell (``fc.app``) then only sends the reply, hands the record to the log and
runs its general machinery when the returned code says something is due. Everything else (a mode or arming
change, OFFBOARD, the ground, a repeated, stale or restarted time, a damaged, longer or GPS-bearing datagram, a
non-finite state, anything this path does not recognise) returns :data:`DECLINED` with nothing changed, and the
shell takes the general path (``fc.mavlink.fastplant``, ``Vehicle.on_state``, ``plantlink.encode_controls``) as
before.

The equations are not copied: the frame conversion is ``sitl_common.frames.paper_state_from_ned``, the cascade
``fc.control.kernel.tick``, the land detector ``fc.commander.land_step``, the dividers
``fc.scheduler.next_due_us``, all the very functions the general path runs (``register_jitable``: plain Python
from Python, compiled into this kernel). The checks and the framing are fastplant's and ``plantlink``'s
byte for byte; tests/unit/test_exchange.py holds the fast path to the general path (reply bytes, log record
bytes, counters, the vehicle's state) over flights with mode changes and damaged datagrams, and :func:`warm_up`
checks at start-up that the compiled kernel is today's source (numba keys its cache on this file only).

Arrays (layouts below): ``data`` (uint8, the received datagram; ``n`` its length), ``fi`` (int64: mode, times,
dividers, land detector, sequence, counters), ``ff`` (float64: land-detector thresholds, the hold setpoint, the
measurement), ``s`` / ``p`` / ``io`` (the cascade's own state, parameters and measurement+setpoint arrays,
``fc.control.kernel``), ``out`` (uint8: the reply frame), ``rec`` (float64: the 52 values of the ``/fc/tick``
record), ``work`` (uint8 scratch; the accepted datagram is kept at ``WORK_KEEP`` for the shell to decode the
core's ``st`` / ``odo`` from when it needs them).

The return value is ``t_us << 12 | reply_len << 4 | flags`` (``ARMED``, ``LOGGED``: a record is in ``rec``,
``DUE``: t reached ``fi[FI_DUE]``, the shell's periodic work is due; ``LANDED_NOW``: the land detector just said
LANDED), or :data:`DECLINED` (-1).
"""

from __future__ import annotations

import math
from collections.abc import Callable

import numba
import numpy as np
from numba.extending import register_jitable

from fc.commander import AIRBORNE, LANDED, land_step
from fc.control import kernel as ck
from fc.scheduler import next_due_us
from mavlean.codec import MSG_ID_HIL_ACTUATOR_CONTROLS, MSG_ID_HIL_SENSOR, MSG_ID_ODOMETRY
from mavlean.crc import CRC_TABLE
from mavlean.layout import get_layout
from sitl_common import frames

_SENSOR = get_layout(MSG_ID_HIL_SENSOR)
_ODOMETRY = get_layout(MSG_ID_ODOMETRY)
_CONTROLS = get_layout(MSG_ID_HIL_ACTUATOR_CONTROLS)
if (_ODOMETRY.packer.format[:20] != "<Qfff4fffffff21f21fB" or _CONTROLS.packer.format != "<QQ16fB"
        or _SENSOR.frame_key[0][1:] != b"\x00\x00" or _ODOMETRY.frame_key[0][2:] != b"\x00"):
    raise ImportError("fc.exchange: ODOMETRY / HIL_ACTUATOR_CONTROLS wire layout is not the one this module reads")
SENSOR_MAX = _SENSOR.size
ODOMETRY_MAX = _ODOMETRY.size
SENSOR_ID0 = _SENSOR.frame_key[0][0]
ODOMETRY_ID0 = _ODOMETRY.frame_key[0][0]
ODOMETRY_ID1 = _ODOMETRY.frame_key[0][1]
SENSOR_EXTRA = _SENSOR.crc_extra
ODOMETRY_EXTRA = _ODOMETRY.crc_extra
CONTROLS_EXTRA = _CONTROLS.crc_extra
CONTROLS_ID = MSG_ID_HIL_ACTUATOR_CONTROLS
CONTROLS_SIZE = _CONTROLS.size
_CRC = np.array(CRC_TABLE, dtype=np.int64)
MAV_MODE_FLAG_SAFETY_ARMED = 128

# ---- fi (int64) -------------------------------------------------------------------------------------------
FI_MODE = 0  # OFF / DISARMED / HOLD: which exchanges this path takes (the shell sets it)
FI_LAST_T = 1  # the last state answered (us)
FI_DUE = 2  # the shell's next periodic work (us): at or after it, DUE
FI_SEQ = 3  # the plant link's MAVLink sequence (its Encoder's)
FI_SYSID = 4
FI_COMPID = 5
FI_T_ARM = 6
FI_POS_NEXT = 7  # the cascade's dividers: next due (case time, us) and period
FI_ATT_NEXT = 8
FI_OBS_NEXT = 9
FI_POS_PERIOD = 10
FI_ATT_PERIOD = 11
FI_OBS_PERIOD = 12
FI_LAND_STATE = 13
FI_LAND_SINCE = 14  # -1: None
FI_DESCENDING = 15  # 0/1: the land detector's hint (AUTO.LAND, a descending task)
FI_TICKED = 16  # the cascade ran at the last exchange (Vehicle.ticked)
FI_COUNT = 17  # exchanges taken since the shell last read it (states; the parser's frames, two per state)
FI_KEEP_LEN = 18  # length of the datagram kept at work[WORK_KEEP:]
FI_REPLY_LEN = 19
FI_SIZE = 20

MODE_OFF = 0
MODE_DISARMED = 1
MODE_HOLD = 2

# ---- ff (float64) -----------------------------------------------------------------------------------------
FF_HOVER = 0  # gravity (hover thrust, m/s^2)
FF_LOW_THRUST = 1  # the land detector's thresholds (fc.commander.LandDetector)
FF_MAX_VZ = 2
FF_MAX_VXY = 3
FF_CONTACT_S = 4
FF_LANDED_S = 5
FF_SP = 6  # 11: the setpoint (pos, vel, acc, yaw, yaw rate): the hold's, or the last one flown (disarmed)
FF_MEAS = 17  # 12: this exchange's measurement (pos, vel, att, euler rates)
FF_SIZE = 29

WORK_SCRATCH = 0  # 64 bytes: the ODOMETRY payload's first fields, zero-padded (MAVLink 2 truncation)
WORK_F32 = 64  # 4 bytes: one float32 being packed
WORK_KEEP = 128
WORK_SIZE = 128 + 512
OUT_SIZE = 12 + CONTROLS_SIZE
REC_SIZE = 52

ARMED = 1
LOGGED = 2
DUE = 4
LANDED_NOW = 8
DECLINED = -1
#: Times at or beyond this (us, ~35 years) are declined: the return value packs t_us << 12 in an int64.
T_MAX_US = 1 << 50

register_jitable(frames.paper_state_from_ned)
register_jitable(land_step)
register_jitable(next_due_us)


@register_jitable
def _crc(buf, start, end, extra, crc_table):
    crc = 0xFFFF
    for k in range(start, end):
        crc = (crc >> 8) ^ crc_table[(crc ^ int(buf[k])) & 0xFF]
    return (crc >> 8) ^ crc_table[(crc ^ extra) & 0xFF]


@register_jitable
def _f32_bytes(out, pos, x, work):
    """``x`` as little-endian float32 at ``out[pos]`` (``struct.pack('<f')``'s rounding)."""
    work[WORK_F32:WORK_F32 + 4].view(np.float32)[0] = x
    for k in range(4):
        out[pos + k] = work[WORK_F32 + k]


def exchange_py(data: np.ndarray, n: int, fi: np.ndarray, ff: np.ndarray, s: np.ndarray, p: np.ndarray,
                io: np.ndarray, out: np.ndarray, rec: np.ndarray, work: np.ndarray) -> int:
    """The kernel's source (module docstring); :data:`exchange` is it compiled. Plain Python runs it too
    (:func:`warm_up` compares the two)."""
    return _exchange(data, n, fi, ff, s, p, io, out, rec, work)


def _exchange(data, n, fi, ff, s, p, io, out, rec, work):
    crc_table = _CRC
    mode = fi[FI_MODE]
    if mode == MODE_OFF:
        return DECLINED
    # ---- the datagram: fastplant's checks, in its order -------------------------------------------------
    if n < 24 or data[0] != 0xFD or data[2] != 0 or data[7] != SENSOR_ID0 or data[8] != 0 or data[9] != 0:
        return DECLINED
    l1 = int(data[1])
    e1 = 12 + l1
    if l1 > SENSOR_MAX or n < e1 + 12:
        return DECLINED
    if data[e1] != 0xFD or data[e1 + 2] != 0 or data[e1 + 7] != ODOMETRY_ID0 or data[e1 + 8] != ODOMETRY_ID1 \
            or data[e1 + 9] != 0:
        return DECLINED
    l2 = int(data[e1 + 1])
    if l2 > ODOMETRY_MAX or e1 + 12 + l2 != n:
        return DECLINED
    if _crc(data, 1, 10 + l1, SENSOR_EXTRA, crc_table) != int(data[10 + l1]) | (int(data[11 + l1]) << 8):
        return DECLINED
    if _crc(data, e1 + 1, e1 + 10 + l2, ODOMETRY_EXTRA, crc_table) != \
            int(data[e1 + 10 + l2]) | (int(data[e1 + 11 + l2]) << 8):
        return DECLINED
    # ---- ODOMETRY's fields (a truncated payload reads as zeros) -----------------------------------------
    p0 = e1 + 10
    for k in range(64):
        work[WORK_SCRATCH + k] = data[p0 + k] if k < l2 else 0
    raw = work[WORK_SCRATCH:WORK_SCRATCH + 64]
    t_u = raw[0:8].view(np.uint64)[0]
    if t_u >= T_MAX_US:
        return DECLINED
    t = int(t_u)
    if t <= fi[FI_LAST_T]:
        return DECLINED  # a repeat, stale or restart: the shell's lockstep logic
    f = raw[8:64].view(np.float32)
    for k in range(13):
        if not math.isfinite(f[k]):
            return DECLINED
    d = np.float64  # (numba's float() of a float32 stays float32)
    pos, vel, att, rates = frames.paper_state_from_ned(
        d(f[0]), d(f[1]), d(f[2]), (d(f[3]), d(f[4]), d(f[5]), d(f[6])), d(f[7]), d(f[8]), d(f[9]), d(f[10]),
        d(f[11]), d(f[12]))
    total = (0.0 + pos[0] + pos[1] + pos[2]) + (0.0 + vel[0] + vel[1] + vel[2]) \
        + (0.0 + att[0] + att[1] + att[2]) + (0.0 + rates[0] + rates[1] + rates[2])
    if not math.isfinite(total):
        return DECLINED  # bad_state: the general path counts it
    armed = mode == MODE_HOLD
    if armed and fi[FI_LAND_STATE] != AIRBORNE:
        return DECLINED  # on the ground the observers are reset at each tick: the general path
    # ---- accepted: from here on the exchange is this path's ---------------------------------------------
    m = ff[FF_MEAS:FF_MEAS + 12]
    for i in range(3):
        m[i] = pos[i]
        m[3 + i] = vel[i]
        m[6 + i] = att[i]
        m[9 + i] = rates[i]
    for k in range(n):
        work[WORK_KEEP + k] = data[k]
    fi[FI_KEEP_LEN] = n
    fi[FI_LAST_T] = t
    fi[FI_COUNT] += 1
    flags = 0
    if armed:
        flags |= ARMED
        case_t = t - fi[FI_T_ARM]
        nxt = min(fi[FI_POS_NEXT], fi[FI_ATT_NEXT], fi[FI_OBS_NEXT])
        if case_t >= nxt:
            due = 0
            if case_t >= fi[FI_POS_NEXT]:
                fi[FI_POS_NEXT] = next_due_us(case_t, fi[FI_POS_PERIOD])
                due |= ck.POS_DUE
            if case_t >= fi[FI_ATT_NEXT]:
                fi[FI_ATT_NEXT] = next_due_us(case_t, fi[FI_ATT_PERIOD])
                due |= ck.ATT_DUE
            if case_t >= fi[FI_OBS_NEXT]:
                fi[FI_OBS_NEXT] = next_due_us(case_t, fi[FI_OBS_PERIOD])
                due |= ck.OBS_DUE
            for k in range(12):
                io[k] = m[k]
            for k in range(11):
                io[12 + k] = ff[FF_SP + k]
            ck.tick(s, p, due, 0.0, 0.0, 0.0, io[:12], io[12:])
            before = fi[FI_LAND_STATE]
            since = fi[FI_LAND_SINCE]
            state, since = land_step(before, since, t, s[ck.S_U_CLIP], ff[FF_HOVER],
                                     m[3], m[4], m[5], fi[FI_DESCENDING] != 0, ff[FF_LOW_THRUST], ff[FF_MAX_VZ],
                                     ff[FF_MAX_VXY], ff[FF_CONTACT_S], ff[FF_LANDED_S])
            fi[FI_LAND_STATE] = state
            fi[FI_LAND_SINCE] = since
            if state == LANDED and before != LANDED:
                flags |= LANDED_NOW
            fi[FI_TICKED] = 1
            flags |= LOGGED
            rec[0] = t
            rec[1] = case_t
            rec[2] = 1.0
            for k in range(23):
                rec[3 + k] = io[k]
            for k in range(ck.S_RECORD):
                rec[26 + k] = s[k]
        else:
            fi[FI_TICKED] = 0
        c0, c1, c2, c3 = s[ck.S_CTRL], s[ck.S_CTRL + 1], s[ck.S_CTRL + 2], s[ck.S_CTRL + 3]
    else:
        flags |= LOGGED
        rec[0] = t
        rec[1] = -1.0
        rec[2] = 0.0
        for k in range(12):
            rec[3 + k] = m[k]
        for k in range(11):
            rec[15 + k] = ff[FF_SP + k]
        for k in range(8):
            rec[26 + k] = 0.0
        for k in range(18):
            rec[34 + k] = s[ck.S_Z1 + k]
        c0 = c1 = c2 = c3 = 0.0
    # ---- HIL_ACTUATOR_CONTROLS (plantlink.encode_controls) ----------------------------------------------
    pay = 10
    tt = t
    for k in range(8):
        out[pay + k] = tt & 0xFF
        tt >>= 8
    out[pay + 8] = 1  # flags: LOCKSTEP
    for k in range(9, 16):
        out[pay + k] = 0
    _f32_bytes(out, pay + 16, c0, work)
    _f32_bytes(out, pay + 20, c1, work)
    _f32_bytes(out, pay + 24, c2, work)
    _f32_bytes(out, pay + 28, c3, work)
    for k in range(32, 80):
        out[pay + k] = 0
    out[pay + 80] = MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    plen = CONTROLS_SIZE
    while plen > 1 and out[pay + plen - 1] == 0:
        plen -= 1
    seq = fi[FI_SEQ]
    fi[FI_SEQ] = (seq + 1) & 0xFF
    out[0] = 0xFD
    out[1] = plen
    out[2] = 0
    out[3] = 0
    out[4] = seq
    out[5] = fi[FI_SYSID]
    out[6] = fi[FI_COMPID]
    out[7] = CONTROLS_ID
    out[8] = 0
    out[9] = 0
    crc = _crc(out, 1, 10 + plen, CONTROLS_EXTRA, crc_table)
    out[10 + plen] = crc & 0xFF
    out[11 + plen] = crc >> 8
    length = 12 + plen
    fi[FI_REPLY_LEN] = length
    if t >= fi[FI_DUE]:
        flags |= DUE
    return (t << 12) | (length << 4) | flags


_exchange_compiled = numba.njit(cache=True)(_exchange)

#: The kernel, compiled (the first call compiles, or loads numba's on-disk cache); :func:`warm_up` first.
exchange: Callable[..., int] = _exchange_compiled


class Buffers:
    """The kernel's preallocated arrays (but the cascade's, which the shell passes from ``Cascade``)."""

    __slots__ = ("data", "ff", "fi", "out", "rec", "work")

    def __init__(self) -> None:
        self.data = np.zeros(2048, dtype=np.uint8)  # >= fc.mavlink.link.RECV_BYTES is the shell's concern
        self.fi = np.zeros(FI_SIZE, dtype=np.int64)
        self.ff = np.zeros(FF_SIZE)
        self.out = np.zeros(OUT_SIZE, dtype=np.uint8)
        self.rec = np.zeros(REC_SIZE)
        self.work = np.zeros(WORK_SIZE, dtype=np.uint8)


def warm_up() -> None:
    """Compile (or load numba's cache) now and make sure the compiled kernel is today's source: numba keys its
    cache on this file only, so after an edit of a function it calls (frames, the land detector, the dividers)
    the cached kernel would be yesterday's. A few exchanges compiled and in plain Python must agree bit for bit;
    if they do not, the kernel is compiled afresh. Once per process."""
    global _verified
    if _verified:
        return
    for attempt in range(2):
        a = _probe(_exchange_compiled)
        b = _probe(exchange_py)
        if len(a) == len(b) and all(np.array_equal(x, y) for x, y in zip(a, b)):
            _verified = True
            return
        if attempt == 0:
            _exchange_compiled.recompile()
    raise RuntimeError("fc.exchange: the compiled exchange kernel disagrees with its Python source")


_verified = False


def _probe(fn: Callable[..., int]) -> list[np.ndarray]:
    """Exchanges in both modes on a fixed datagram-shaped input: a hold whose loops fall due at different
    exchanges, the land detector's candidate branch, a disarmed exchange, a declined one."""
    from mavlean import Encoder
    from sitl_common import plantlink

    ck.warm_up()
    enc = Encoder(1, 200)
    b = Buffers()
    s = np.linspace(-0.2, 0.3, ck.S_SIZE)
    p = np.linspace(0.5, 2.0, ck.P_SIZE)
    p[ck.P_FEEDFORWARD] = p[ck.P_ESO_ON] = 1.0
    p[ck.P_FILTERED] = 0.0
    p[ck.P_DELTA:ck.P_DELTA + 6] = 0.01
    io = np.zeros(23)
    fi, ff = b.fi, b.ff
    fi[FI_MODE] = MODE_HOLD
    fi[FI_LAST_T] = 1000
    fi[FI_DUE] = 9000
    fi[FI_SEQ] = 250
    fi[FI_SYSID], fi[FI_COMPID] = 1, 1
    fi[FI_T_ARM] = 1000
    fi[FI_POS_PERIOD], fi[FI_ATT_PERIOD], fi[FI_OBS_PERIOD] = 10000, 4000, 2000
    fi[FI_POS_NEXT], fi[FI_ATT_NEXT], fi[FI_OBS_NEXT] = 0, 0, 0
    fi[FI_LAND_SINCE] = -1
    ff[FF_HOVER] = 9.81
    ff[FF_LOW_THRUST], ff[FF_MAX_VZ], ff[FF_MAX_VXY], ff[FF_CONTACT_S], ff[FF_LANDED_S] = 5.0, 0.25, 0.5, 0.002, 1.0
    ff[FF_SP:FF_SP + 11] = np.linspace(0.1, -0.4, 11)
    codes = []
    for k in range(6):
        t = 2000 * (k + 1)
        if k == 4:
            fi[FI_MODE] = MODE_DISARMED
        state = (0.1 * k, -0.2, 1.0 + 0.01 * k, 0.05, -0.03, 0.4, 0.01, 0.002 * k, -0.01, 0.02, 0.0, -0.1)
        gram = plantlink.encode_state(enc, time_usec=t if k != 5 else 3000, state=state, accel_enu=(0.1, 0.0, 0.2),
                                      gravity_mps2=9.81)
        b.data[:len(gram)] = np.frombuffer(gram, dtype=np.uint8)
        codes.append(fn(b.data, len(gram), fi, ff, s, p, io, b.out, b.rec, b.work))
    return [np.array(codes), fi, ff, s, io, b.out, b.rec, b.work]
