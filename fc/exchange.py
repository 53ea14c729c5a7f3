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

Arrays (layouts below; the call passes ``u8`` and the cascade's arrays, ``fi`` and ``ff`` are regions of ``u8``):
``data`` (uint8, the received datagram; ``n`` its length), ``fi`` (int64: mode, times,
dividers, land detector, sequence, counters), ``ff`` (float64: land-detector thresholds, the hold setpoint, the
measurement), ``s`` / ``p`` / ``io`` (the cascade's own state, parameters and measurement+setpoint arrays,
``fc.control.kernel``), ``out`` (uint8: the reply frame), ``rec`` (float64: the TICK_WIDTH values of the ``/fc/tick``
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
from fc.log import TICK_FORMAT
from fc.scheduler import next_due_us
from fc.setpoint import interpolate_core, propagate_core
from mavlean.crc import CRC_TABLE, frame_crc
from sitl_common import frames, jit, plantlink
from sitl_common.logwriter import RECORD_HEAD_BYTES, put_record_head

CONTROLS_SIZE = plantlink.CONTROLS_SIZE
_CRC = np.array(CRC_TABLE, dtype=np.int64)
#: Values of one ``/fc/tick`` record (``fc.log.TICK_FIELDS``): t, case t, armed, the cascade's 23 inputs
#: (measurement, setpoint), then its recorded state.
TICK_WIDTH = TICK_FORMAT.width
if TICK_WIDTH != 26 + ck.S_RECORD:
    raise ImportError(f"fc.exchange: /fc/tick has {TICK_WIDTH} values, the kernel writes {26 + ck.S_RECORD}")

# ---- fi (int64) -------------------------------------------------------------------------------------------
FI_MODE = 0  # OFF / DISARMED / HOLD / OFFBOARD: which exchanges this path takes (the shell sets it)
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
FI_KEEP_LEN = 18  # length of the datagram kept at U8_KEEP
FI_REPLY_LEN = 19
# OFFBOARD: the setpoint store's samples (fc.setpoint.SetpointStore): slot 0 its latest, 1.. its queue's first
FI_OF_WAIT = 20  # SIM_OF_WAIT in force: a state the newest sample is not stamped after is the shell's
FI_NEWEST = 21  # the newest sample's stamp (us)
FI_HORIZON = 22  # COM_OF_LOSS_T (us): propagation stops this long after a sample's receipt
FI_SP_LAST_T = 23  # the store's last setpoint time (-1: None)
FI_SP_SET = 24  # 1: a setpoint was computed since the shell last read ff[FF_SP]
FI_NSLOT = 25  # slots loaded (1 + queued samples loaded)
FI_PENDING = 26  # samples queued in the store (loaded or not)
FI_BASE = 27  # the slot that is the store's latest now (queued samples promoted since the load)
FI_LOG_CHANNEL = 28  # the log's /fc/tick channel id
FI_SLOT = 29  # NSLOT x (stamp, received, flags)
FI_SIZE = FI_SLOT + 3 * 4
NSLOT = 4
SLOT_HAS_YAW = 1
SLOT_FULL = 2

MODE_OFF = 0
MODE_DISARMED = 1
MODE_HOLD = 2
MODE_OFFBOARD = 3

# ---- f64 (float64) ----------------------------------------------------------------------------------------
FF_HOVER = 0  # gravity (hover thrust, m/s^2)
FF_LOW_THRUST = 1  # the land detector's thresholds (fc.commander.LandDetector)
FF_MAX_VZ = 2
FF_MAX_VXY = 3
FF_CONTACT_S = 4
FF_LANDED_S = 5
FF_SP = 6  # 11: the setpoint (pos, vel, acc, yaw, yaw rate): the hold's, the last one flown (disarmed), or the
#           one the OFFBOARD stream gave at the last tick
FF_MEAS = 17  # 12: this exchange's measurement (pos, vel, att, euler rates)
FF_HOLD_YAW = 29  # OFFBOARD: the yaw held where no sample commands one
FF_SLOT = 30  # NSLOT x 11: each slot's pos, vel, acc (NaN: not used), yaw, yaw rate (0: none)
FF_REC = FF_SLOT + 11 * NSLOT  # TICK_WIDTH: the /fc/tick record's values
F64_SIZE = FF_REC + TICK_WIDTH

# ---- u8 ---------------------------------------------------------------------------------------------------
U8_DATA = 0  # the received datagram (the shell receives into u8[:U8_DATA_BYTES])
U8_DATA_BYTES = 8192
U8_OUT = U8_DATA_BYTES  # the reply frame
OUT_SIZE = 12 + CONTROLS_SIZE
U8_SCRATCH = U8_OUT + 96  # 64 bytes: the ODOMETRY payload's first fields, zero-padded (MAVLink 2 truncation)
U8_F32 = U8_SCRATCH + 64  # 8 bytes: one float32 being packed
U8_KEEP = U8_F32 + 64  # the accepted datagram (FI_KEEP_LEN bytes)
U8_LOG = U8_KEEP + 512  # the /fc/tick record as the log writer's pipe carries it (sitl_common.logwriter)
LOG_RECORD_BYTES = RECORD_HEAD_BYTES + 8 * TICK_WIDTH  # the log writer's R header, then the values as float64
# fi and f64 live in u8 too (8-byte aligned), so a call passes two arrays (u8, the cascade's) instead of four:
# numba's dispatch costs ~0.1 us per array argument, at every exchange.
U8_FI = (U8_LOG + LOG_RECORD_BYTES + 7) // 8 * 8
U8_F64 = U8_FI + 8 * FI_SIZE
U8_SIZE = U8_F64 + 8 * F64_SIZE

# ---- c (float64): the cascade's arrays, end to end (fc.control.cascade.Cascade.arrays) ---------------------
C_S = 0
C_P = ck.S_SIZE
C_IO = ck.S_SIZE + ck.P_SIZE
C_SIZE = C_IO + 23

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
register_jitable(propagate_core)
register_jitable(interpolate_core)


for _fn in (frame_crc, plantlink.frame_into, plantlink.state_frames, plantlink.state_crcs_ok, put_record_head):
    register_jitable(_fn)  # the wire's one implementation (mavlean, plantlink, the log writer), compiled in


@register_jitable
def _f32_bytes(u8, pos, x):
    """``x`` as little-endian float32 at ``u8[pos]`` (``struct.pack('<f')``'s rounding)."""
    u8[U8_F32:U8_F32 + 4].view(np.float32)[0] = x
    for k in range(4):
        u8[pos + k] = u8[U8_F32 + k]


@register_jitable
def _offboard_setpoint(fi, f64, t, k, t_arm):
    """The store's setpoint at ``t`` with slot ``k`` its latest (``SetpointStore.setpoint_at``'s common case: a
    position stream): interpolated towards the next slot, or propagated."""
    o = FF_SLOT + 11 * k
    stamp = fi[FI_SLOT + 3 * k]
    flags = fi[FI_SLOT + 3 * k + 2]
    if k + 1 < fi[FI_NSLOT] and stamp >= t_arm:
        stamp1 = fi[FI_SLOT + 3 * (k + 1)]
        flags1 = fi[FI_SLOT + 3 * (k + 1) + 2]
        if stamp1 - stamp > 0 and flags & SLOT_FULL and flags1 & SLOT_FULL:
            o1 = o + 11
            return interpolate_core(t, stamp, stamp1, f64[o], f64[o + 1], f64[o + 2], f64[o + 3], f64[o + 4],
                                    f64[o + 5], f64[o + 6], f64[o + 7], f64[o + 8], f64[o1], f64[o1 + 1],
                                    f64[o1 + 2], f64[o1 + 3], f64[o1 + 4], f64[o1 + 5], f64[o1 + 6], f64[o1 + 7],
                                    f64[o1 + 8], f64[o + 9], flags & SLOT_HAS_YAW != 0, f64[o1 + 9],
                                    flags1 & SLOT_HAS_YAW != 0, f64[o + 10], f64[FF_HOLD_YAW])
    return propagate_core(t, t_arm, stamp, fi[FI_SLOT + 3 * k + 1], fi[FI_HORIZON], f64[o], f64[o + 1], f64[o + 2],
                          f64[o + 3], f64[o + 4], f64[o + 5], f64[o + 6], f64[o + 7], f64[o + 8], f64[o + 9],
                          flags & SLOT_HAS_YAW != 0, f64[o + 10], f64[FF_HOLD_YAW])


@register_jitable
def _pack_record(u8, rec, channel, t):
    """The log writer's ``R`` record of ``rec`` (TICK_WIDTH values) for ``channel`` at ``t`` us
    (``AsyncMcapLog.write_record``'s bytes)."""
    put_record_head(u8, U8_LOG, channel, t * 1000, TICK_WIDTH)
    raw = rec.view(np.uint8)
    for k in range(8 * TICK_WIDTH):
        u8[U8_LOG + RECORD_HEAD_BYTES + k] = raw[k]


def _exchange(u8, n, c):
    fi = u8[U8_FI:U8_FI + 8 * FI_SIZE].view(np.int64)
    f64 = u8[U8_F64:U8_F64 + 8 * F64_SIZE].view(np.float64)
    crc_table = _CRC
    mode = fi[FI_MODE]
    if mode == MODE_OFF:
        return DECLINED
    data = u8
    # ---- the datagram: plantlink's checks (fastplant's, in its order) ----------------------------------
    e1 = plantlink.state_frames(data, n)
    if e1 < 0 or not plantlink.state_crcs_ok(data, e1, n, crc_table):
        return DECLINED
    l2 = int(data[e1 + 1])
    # ---- ODOMETRY's fields (a truncated payload reads as zeros) -----------------------------------------
    p0 = e1 + 10
    for k in range(64):
        u8[U8_SCRATCH + k] = data[p0 + k] if k < l2 else 0
    raw = u8[U8_SCRATCH:U8_SCRATCH + 64]
    t_u = raw[0:8].view(np.uint64)[0]
    if t_u >= T_MAX_US:
        return DECLINED
    t = int(t_u)
    if t <= fi[FI_LAST_T]:
        return DECLINED  # a repeat, stale or restart: the shell's lockstep logic
    if mode == MODE_OFFBOARD and fi[FI_OF_WAIT] != 0 and fi[FI_NEWEST] <= t:
        return DECLINED  # SIM_OF_WAIT: the shell holds this state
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
    armed = mode >= MODE_HOLD
    ticking = False
    case_t = 0
    k_sp = 0
    if armed:
        if fi[FI_LAND_STATE] != AIRBORNE:
            return DECLINED  # on the ground the observers are reset at each tick: the general path
        case_t = t - fi[FI_T_ARM]
        ticking = case_t >= min(fi[FI_POS_NEXT], fi[FI_ATT_NEXT], fi[FI_OBS_NEXT])
        if ticking and mode == MODE_OFFBOARD:
            # SetpointStore._select: queued samples due at t become the latest
            k_sp = fi[FI_BASE]
            nslot = fi[FI_NSLOT]
            while k_sp + 1 < nslot and fi[FI_SLOT + 3 * (k_sp + 1)] <= t:
                k_sp += 1
            if k_sp + 1 == nslot and fi[FI_PENDING] > nslot - 1:
                return DECLINED  # the next queued sample is not loaded: the general path
    # ---- accepted: from here on the exchange is this path's ---------------------------------------------
    m = f64[FF_MEAS:FF_MEAS + 12]
    for i in range(3):
        m[i] = pos[i]
        m[3 + i] = vel[i]
        m[6 + i] = att[i]
        m[9 + i] = rates[i]
    for k in range(n):
        u8[U8_KEEP + k] = data[k]
    fi[FI_KEEP_LEN] = n
    fi[FI_LAST_T] = t
    fi[FI_COUNT] += 1
    s = c[C_S:C_P]
    io = c[C_IO:C_SIZE]
    rec = f64[FF_REC:FF_REC + TICK_WIDTH]
    flags = 0
    if armed:
        flags |= ARMED
        if ticking:
            if mode == MODE_OFFBOARD:
                fi[FI_BASE] = k_sp
                sp = _offboard_setpoint(fi, f64, t, k_sp, fi[FI_T_ARM])
                for k in range(11):
                    f64[FF_SP + k] = sp[k]
                fi[FI_SP_LAST_T] = t
                fi[FI_SP_SET] = 1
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
                io[12 + k] = f64[FF_SP + k]
            ck.tick(s, c[C_P:C_IO], due, 0.0, 0.0, 0.0, io[:12], io[12:])
            before = fi[FI_LAND_STATE]
            state, since = land_step(before, fi[FI_LAND_SINCE], t, s[ck.S_U_CLIP], f64[FF_HOVER], m[3], m[4], m[5],
                                     fi[FI_DESCENDING] != 0, f64[FF_LOW_THRUST], f64[FF_MAX_VZ], f64[FF_MAX_VXY],
                                     f64[FF_CONTACT_S], f64[FF_LANDED_S])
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
            rec[15 + k] = f64[FF_SP + k]
        for k in range(8):
            rec[26 + k] = 0.0
        for k in range(18):
            rec[34 + k] = s[ck.S_Z1 + k]
        c0 = c1 = c2 = c3 = 0.0
    # ---- HIL_ACTUATOR_CONTROLS (plantlink.encode_controls) ----------------------------------------------
    pay = U8_OUT + 10
    tt = t
    for k in range(8):
        u8[pay + k] = tt & 0xFF
        tt >>= 8
    rotors = plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_ROTORS if c[C_P + ck.P_ROTORS] != 0.0 else 0
    u8[pay + 8] = plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP | rotors  # flags (u64)
    for k in range(9, plantlink.CONTROLS_AT):
        u8[pay + k] = 0
    _f32_bytes(u8, pay + plantlink.CONTROLS_AT, c0)
    _f32_bytes(u8, pay + plantlink.CONTROLS_AT + 4, c1)
    _f32_bytes(u8, pay + plantlink.CONTROLS_AT + 8, c2)
    _f32_bytes(u8, pay + plantlink.CONTROLS_AT + 12, c3)
    for k in range(plantlink.CONTROLS_AT + 16, plantlink.CONTROLS_MODE_AT):
        u8[pay + k] = 0
    u8[pay + plantlink.CONTROLS_MODE_AT] = plantlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    seq = fi[FI_SEQ]
    fi[FI_SEQ] = (seq + 1) & 0xFF
    length = plantlink.frame_into(u8, U8_OUT, u8, pay, CONTROLS_SIZE, seq, fi[FI_SYSID], fi[FI_COMPID],
                                  plantlink.ID_CONTROLS, plantlink.CONTROLS_CRC_EXTRA, crc_table) - U8_OUT
    fi[FI_REPLY_LEN] = length
    if flags & LOGGED:
        _pack_record(u8, rec, fi[FI_LOG_CHANNEL], t)
    if t >= fi[FI_DUE]:
        flags |= DUE
    return (t << 12) | (length << 4) | flags


_exchange_compiled = numba.njit(cache=True)(_exchange)

#: The kernel, compiled (the first call compiles, or loads numba's on-disk cache); :func:`warm_up` first.
exchange: Callable[..., int] = _exchange_compiled


class Buffers:
    """The kernel's preallocated arrays (but the cascade's, ``Cascade.arrays``): ``u8``, and ``fi`` / ``f64``,
    views of its ``U8_FI`` / ``U8_F64`` regions."""

    __slots__ = ("f64", "fi", "u8")

    def __init__(self) -> None:
        self.u8 = np.zeros(U8_SIZE, dtype=np.uint8)
        self.fi = self.u8[U8_FI:U8_FI + 8 * FI_SIZE].view(np.int64)
        self.f64 = self.u8[U8_F64:U8_F64 + 8 * F64_SIZE].view(np.float64)


def warm_up() -> None:
    """Compile (or load numba's cache) now and check the compiled kernel is today's source
    (``sitl_common.jit.verify``: numba keys the cache on this file only, not on the functions it calls: frames,
    the land detector, the dividers, the cascade). Once per process."""
    jit.verify(_exchange_compiled, _probe, name="fc.exchange")


def _probe(fn: Callable[..., int]) -> list[np.ndarray]:
    """Exchanges in each mode on fixed datagram-shaped inputs: a hold whose loops fall due at different
    exchanges, an OFFBOARD stream interpolated, promoted and propagated, the land detector's candidate branch,
    a disarmed exchange, a declined one."""
    from mavlean import Encoder
    from sitl_common import plantlink

    ck.warm_up()
    enc = Encoder(1, 200)
    b = Buffers()
    c = np.zeros(C_SIZE)
    c[C_S:C_P] = np.linspace(-0.2, 0.3, ck.S_SIZE)
    p = c[C_P:C_IO]
    p[:] = np.linspace(0.5, 2.0, ck.P_SIZE)
    p[ck.P_FEEDFORWARD] = p[ck.P_ESO_ON] = 1.0
    p[ck.P_FILTERED] = 0.0
    p[ck.P_DELTA:ck.P_DELTA + 6] = 0.01
    fi, f64 = b.fi, b.f64
    fi[FI_MODE] = MODE_OFFBOARD
    fi[FI_LAST_T] = 1000
    fi[FI_DUE] = 9000
    fi[FI_SEQ] = 250
    fi[FI_SYSID], fi[FI_COMPID] = 1, 1
    fi[FI_T_ARM] = 1000
    fi[FI_POS_PERIOD], fi[FI_ATT_PERIOD], fi[FI_OBS_PERIOD] = 10000, 4000, 2000
    fi[FI_POS_NEXT], fi[FI_ATT_NEXT], fi[FI_OBS_NEXT] = 0, 0, 0
    fi[FI_LAND_SINCE] = -1
    fi[FI_HORIZON] = 5000
    fi[FI_NSLOT], fi[FI_PENDING] = 3, 2
    for k in range(3):
        fi[FI_SLOT + 3 * k:FI_SLOT + 3 * k + 3] = (1000 + 3000 * k, 900 + 3000 * k, (SLOT_FULL | SLOT_HAS_YAW) if k < 2
                                                    else SLOT_HAS_YAW)
        f64[FF_SLOT + 11 * k:FF_SLOT + 11 * k + 11] = np.linspace(0.1 * k, -0.4, 11)
    f64[FF_HOVER] = 9.81
    f64[FF_LOW_THRUST], f64[FF_MAX_VZ], f64[FF_MAX_VXY] = 5.0, 0.25, 0.5
    f64[FF_CONTACT_S], f64[FF_LANDED_S] = 0.014, 1.0
    f64[FF_SP:FF_SP + 11] = np.linspace(0.1, -0.4, 11)
    codes = []
    for k in range(9):
        t = 2000 * (k + 1)
        if k == 5:
            fi[FI_MODE] = MODE_HOLD
        if k == 7:
            fi[FI_MODE] = MODE_DISARMED
        state = (0.1 * k, -0.2, 1.0 + 0.01 * k, 0.05, -0.03, 0.4, 0.01, 0.002 * k, -0.01, 0.02, 0.0, -0.1)
        gram = plantlink.encode_state(enc, time_usec=t if k != 8 else 3000, state=state, accel_enu=(0.1, 0.0, 0.2),
                                      gravity_mps2=9.81)
        b.u8[:len(gram)] = np.frombuffer(gram, dtype=np.uint8)
        codes.append(fn(b.u8, len(gram), c))
    return [np.array(codes), fi, f64, c, b.u8]
