"""fc's one exchange: every state datagram from simlink in, the reply datagram and the ``/fc/tick`` record out,
in one compiled call (numba) over the vehicle's record (``fc.state.STATE``).

The per-exchange state lives once, in that record: the lockstep's last time, reply length and sequence number,
the due time of the periodic work, the cascade's dividers, the land detector, the setpoint store's ring, the
tick's setpoint, the state taken last, the counters. ``Vehicle``, ``Commander``, ``LandDetector``,
``SetpointStore``, the dividers, ``PlantLink``'s counters and ``fc.plantside.PlantSide`` are typed views of it,
so nothing is loaded or synced around a call: a command, a mode change, a parameter or a setpoint writes
through the views, and :func:`exchange` reads the record's flags.

Every state datagram goes through it: the datagram checked (plantlink's checks: one plain HIL_SENSOR +
ODOMETRY datagram; or, ``lone``, an ODOMETRY frame the parser found in another), its time classified against
the last answered (``fc.mavlink.plant.classify``: a repeat, a stale state, a restart), SIM_OF_WAIT's hold, ODOMETRY
decoded and converted to the paper frame (``frames.paper_state_from_ned``), checked finite, and the state kept
in the record (``meas``, ``odo``). Where the record says the vehicle flies what this function computes (disarmed;
armed and airborne in a hold or on an OFFBOARD position stream) it runs the tick: the setpoint (the hold's, or
the store's samples promoted, interpolated or propagated), the cascade's due loops, the land detector,
HIL_ACTUATOR_CONTROLS and the log record. Otherwise (the first state, the link coming up, arming or disarming, a
task whose reference Python computes, the ground, an attitude target, a velocity or acceleration sample,
commander outcomes waiting) it returns :data:`GENERAL` with the state in the record, and the shell runs the
core's tick (``Vehicle.on_state``) on it: the navigator's reference loaded into the cascade's io, then this
function again with ``n`` = :data:`CORE_TICK`, which answers the record's state as its own tick does (the
cascade's due loops, the land detector, the reply, the record: one implementation).

The equations are not copied: the frame conversion is ``sitl_common.frames.paper_state_from_ned``, the cascade
``fc.control.kernel.tick``, the land detector ``fc.commander.land_step``, the dividers
``fc.scheduler.next_due_us``, the store's promotion ``fc.setpoint.due_promotions`` / ``promote``, its
interpolation and propagation ``interpolate_core`` / ``propagate_core``: the very functions the rest of fc
runs (``register_jitable``: plain Python from Python, compiled in). :func:`warm_up` loads the compiled kernel
at start-up; that numba's cache holds today's source of all of them is ``sitl_common.jit.refresh_cache``'s job.

Arguments: the arena (``new_arena``, one array: one call unboxes one array) and ``n``, the received datagram's
length (or :data:`CORE_TICK`). The arena holds the vehicle's record (``record_of``), the byte buffers
(``buffers_of``: the received datagram at ``U8_DATA``, the reply frame at ``U8_OUT``, scratch, the packed log
record at ``U8_LOG``) and the cascade's arrays (``cascade_of``: ``Cascade.arrays``). The return value is
``t_us << 12 | reply_len << 4 | flags`` (``ARMED``, ``LOGGED``: a record is at ``U8_LOG``, ``DUE``: t reached the
record's ``due_us``, the periodic work is due; ``LANDED_NOW``: the land detector just said LANDED) when it
answered the state, else one of the negative codes (:data:`PARSE` .. :data:`GENERAL`) for the shell.
"""

from __future__ import annotations

import math
import sys
from collections.abc import Callable

import numba
import numpy as np
from numba.extending import register_jitable

from fc.commander import AIRBORNE, LANDED, MainMode, land_step
from fc.control import kernel as ck
from fc.control.cascade import ARRAYS_SIZE
from fc.log import TICK_FORMAT
from fc.mavlink.plant import REPEAT, RESTART, STALE, classify
from fc.scheduler import next_due_us
from fc.setpoint import due_promotions, interpolate_core, promote, propagate_core
from fc.state import (
    RING,
    SLOT_FULL,
    SLOT_HAS_RATE,
    SLOT_HAS_YAW,
    STATE,
    TASK_GENERAL,
    TASK_OFFBOARD,
    new_state,
)
from mavlean.crc import CRC_TABLE, frame_crc
from sitl_common import frames, plantlink
from sitl_common.logwriter import RECORD_HEAD_BYTES, put_record_head

if sys.byteorder != "little":  # the reply's float32 and the log record's float64 are written in native order
    raise ImportError("fc.exchange writes the little-endian wire and log formats natively")

CONTROLS_SIZE = plantlink.CONTROLS_SIZE
_CRC = np.array(CRC_TABLE, dtype=np.int64)
#: Values of one ``/fc/tick`` record (``fc.log.TICK_FIELDS``): t, case t, armed, the cascade's 23 inputs
#: (measurement, setpoint), then its recorded state.
TICK_WIDTH = TICK_FORMAT.width
if TICK_WIDTH != 26 + ck.S_RECORD:
    raise ImportError(f"fc.exchange: /fc/tick has {TICK_WIDTH} values, the kernel writes {26 + ck.S_RECORD}")

# ---- u8: the arena's buffers (the state they serve is the record, fc.state.STATE) ---------------------------
U8_DATA = 0  # the received datagram (the shell receives into u8[:U8_DATA_BYTES])
U8_DATA_BYTES = 8192
U8_OUT = U8_DATA_BYTES  # the reply frame (the record's reply_len bytes): the lockstep's cached reply
OUT_SIZE = 12 + CONTROLS_SIZE
U8_SCRATCH = U8_OUT + 96  # 64 bytes: the ODOMETRY payload's first fields, zero-padded (MAVLink 2 truncation)
U8_F32 = U8_SCRATCH + 64  # 16 bytes: the controls as float32, being packed
U8_LOG = U8_F32 + 64  # the /fc/tick record as the log writer's pipe carries it (sitl_common.logwriter)
LOG_RECORD_BYTES = RECORD_HEAD_BYTES + 8 * TICK_WIDTH  # the log writer's R header, then the values as float64
U8_REC = (U8_LOG + LOG_RECORD_BYTES + 7) // 8 * 8  # the /fc/tick record's TICK_WIDTH values (float64)
U8_SIZE = U8_REC + 8 * TICK_WIDTH

# ---- c (float64): the cascade's arrays, end to end (fc.control.cascade.Cascade.arrays) ---------------------
C_S = 0
C_P = ck.S_SIZE
C_IO = ck.S_SIZE + ck.P_SIZE
C_SIZE = ARRAYS_SIZE  # C_IO + 23: the measurement and the setpoint

# ---- the arena: the one array the exchange takes: the record, the byte buffers (u8), the cascade's arrays (c) --
STATE_BYTES = STATE.itemsize
U8_AT = (STATE_BYTES + 7) // 8 * 8
C_AT = U8_AT + (U8_SIZE + 7) // 8 * 8
ARENA_BYTES = C_AT + 8 * C_SIZE

ARMED = 1
LOGGED = 2
DUE = 4
LANDED_NOW = 8
#: What the exchange returns when it did not answer with its own tick (negative: the shell's part).
PARSE = -1  # not one plain state datagram (nor, ``lone``, an ODOMETRY frame): the parser's (damaged, GPS, ...)
AGAIN = -2  # a repeated state: resend the cached reply (counted)
OLD = -3  # a stale state: ignored (counted)
RESTARTED = -4  # simlink restarted (its time went far back): a new time base, then the state again
HOLD = -5  # SIM_OF_WAIT: the stream's samples do not reach the state's time yet
BAD = -6  # not a finite state, or a time at or beyond T_MAX_US (counted)
GENERAL = -7  # the state decoded into the record (``meas``, ``odo``), for Python's tick (fc.plantside)
#: The datagram length that asks for the answer of the core's tick (``Vehicle.on_state``: its reference loaded)
CORE_TICK = -1
#: Times at or beyond this (us, ~35 years) are bad states: the return value packs t_us << 12 in an int64.
T_MAX_US = 1 << 50
#: ODOMETRY's ``quality`` (int8) in its payload.
ODOMETRY_QUALITY_AT = plantlink.ODOMETRY_SIZE - 1
OFFBOARD_MAIN = int(MainMode.OFFBOARD)

for _fn in (frames.paper_state_from_ned, land_step, next_due_us, propagate_core, interpolate_core, due_promotions,
            promote, classify, frame_crc, plantlink.frame_into, plantlink.state_frames, plantlink.state_crcs_ok,
            put_record_head):
    register_jitable(_fn)  # the one implementation (fc's, the wire's: mavlean, plantlink, the log writer), compiled in


@register_jitable
def _offboard_setpoint(r, t, i):
    """The store's setpoint at ``t`` with ring slot ``i`` its latest (``SetpointStore.setpoint_at``'s common case: a
    position stream): interpolated towards the next queued sample, or propagated."""
    v = r["ring"][i]
    stamp = r["ring_stamp"][i]
    flags = r["ring_flags"][i]
    hold_yaw = r["hold_yaw"]
    if r["sp_count"] > 1 and stamp >= r["t_arm"]:
        j = (i + 1) % RING
        stamp1 = r["ring_stamp"][j]
        flags1 = r["ring_flags"][j]
        if stamp1 - stamp > 0 and flags & SLOT_FULL and flags1 & SLOT_FULL:
            v1 = r["ring"][j]
            return interpolate_core(t, stamp, stamp1, v[0], v[1], v[2], v[3], v[4], v[5], v[6], v[7], v[8], v1[0],
                                    v1[1], v1[2], v1[3], v1[4], v1[5], v1[6], v1[7], v1[8], v[9],
                                    flags & SLOT_HAS_YAW != 0, v1[9], flags1 & SLOT_HAS_YAW != 0, v[10], hold_yaw)
    return propagate_core(t, r["t_arm"], stamp, r["ring_received"][i], r["horizon_us"], v[0], v[1], v[2], v[3],
                          v[4], v[5], v[6], v[7], v[8], v[9], flags & SLOT_HAS_YAW != 0, v[10], hold_yaw)


@register_jitable
def _tick_record(u8, r, c, t, armed):
    """The ``/fc/tick`` record of the state ``t`` (``fc.log.TICK_FIELDS``) as the log writer's pipe carries it
    (``AsyncMcapLog``'s ``R`` record: ``put_record_head``, then the values as float64) at ``U8_LOG``: armed, the
    cascade's inputs and recorded state of the tick that ran; disarmed, the record's measurement and setpoint,
    zero controls and the observers."""
    rec = u8[U8_REC:U8_SIZE].view(np.float64)
    s = c[C_S:C_P]
    rec[0] = t
    if armed:
        rec[1] = t - r["t_arm"]
        rec[2] = 1.0
        for k in range(23):
            rec[3 + k] = c[C_IO + k]
        for k in range(ck.S_RECORD):
            rec[26 + k] = s[k]
    else:
        rec[1] = -1.0
        rec[2] = 0.0
        m = r["meas"]
        sp = r["sp"]
        for k in range(12):
            rec[3 + k] = m[k]
        for k in range(11):
            rec[15 + k] = sp[k]
        for k in range(8):
            rec[26 + k] = 0.0
        for k in range(18):
            rec[34 + k] = s[ck.S_Z1 + k]
    put_record_head(u8, U8_LOG, r["log_channel"], t * 1000, TICK_WIDTH)
    raw = rec.view(np.uint8)
    for k in range(8 * TICK_WIDTH):
        u8[U8_LOG + RECORD_HEAD_BYTES + k] = raw[k]


@register_jitable
def control_step(r, c, t, case_t):
    """The armed tick at ``t`` (case time ``case_t``) on the measurement and setpoint in the cascade's io: the due
    loops (the dividers' ``next_due_us``; a phase of -1 is due), ``fc.control.kernel.tick`` (the record's
    ``override``: the attitude target's thrust and tilt ``override_u`` instead of the position loop's), the land
    detector (``land_step``). Returns True if the detector just said LANDED."""
    due = ck.OVERRIDE if r["override"] else 0
    nxt = r["pos_next"]
    if nxt < 0 or case_t >= nxt:
        r["pos_next"] = next_due_us(case_t, r["pos_period"])
        due |= ck.POS_DUE
    nxt = r["att_next"]
    if nxt < 0 or case_t >= nxt:
        r["att_next"] = next_due_us(case_t, r["att_period"])
        due |= ck.ATT_DUE
    nxt = r["obs_next"]
    if nxt < 0 or case_t >= nxt:
        r["obs_next"] = next_due_us(case_t, r["obs_period"])
        due |= ck.OBS_DUE
    s = c[C_S:C_P]
    io = c[C_IO:C_SIZE]
    if due & (ck.POS_DUE | ck.ATT_DUE | ck.OBS_DUE):
        u = r["override_u"]
        ck.tick(s, c[C_P:C_IO], due, u[0], u[1], u[2], io[:12], io[12:])
    before = r["land_state"]
    state, since = land_step(before, r["land_since"], t, s[ck.S_U_CLIP], r["hover_mps2"], io[3], io[4], io[5],
                             r["descending"], r["low_thrust"], r["max_vz"], r["max_vxy"], r["contact_s"],
                             r["landed_s"])
    r["land_state"] = state
    r["land_since"] = since
    return state == LANDED and before != LANDED


@register_jitable
def _frame_reply(u8, r, c, t, armed):
    """HIL_ACTUATOR_CONTROLS(t) into the arena's out region (``plantlink.encode_controls``'s bytes): the
    cascade's controls armed, zero disarmed, the record's sequence number, the ROTORS flag if the cascade's
    arrays ``c`` say its controls are rotor commands; returns its length (the record's ``reply_len``)."""
    pay = U8_OUT + 10
    tt = t
    for k in range(8):
        u8[pay + k] = tt & 0xFF
        tt >>= 8
    rotors = plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_ROTORS if c[C_P + ck.P_ROTORS] != 0.0 else 0
    u8[pay + 8] = plantlink.HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP | rotors  # flags (u64)
    for k in range(9, plantlink.CONTROLS_MODE_AT):
        u8[pay + k] = 0
    f32 = u8[U8_F32:U8_F32 + 16].view(np.float32)  # (aligned scratch: the payload's floats are not)
    for k in range(4):
        f32[k] = c[C_S + ck.S_CTRL + k] if armed else 0.0  # struct.pack('<f')'s rounding
    for k in range(16):
        u8[pay + plantlink.CONTROLS_AT + k] = u8[U8_F32 + k]
    u8[pay + plantlink.CONTROLS_MODE_AT] = plantlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    seq = r["seq"]
    r["seq"] = (seq + 1) & 0xFF
    length = plantlink.frame_into(u8, U8_OUT, u8, pay, CONTROLS_SIZE, seq, r["system_id"], r["component_id"],
                                  plantlink.ID_CONTROLS, plantlink.CONTROLS_CRC_EXTRA, _CRC) - U8_OUT
    r["reply_len"] = length
    return length


@register_jitable
def _answer(u8, r, c, t, armed, ticking):
    """The answer to the state ``t``: armed, the cascade's tick if ``ticking`` (:func:`control_step` on the
    io loaded); HIL_ACTUATOR_CONTROLS(t) framed; the ``/fc/tick`` record if the cascade ran (or disarmed) and the
    log is on. Returns ``t_us << 12 | reply_len << 4 | flags``."""
    r["last_t"] = t
    r["ticked"] = ticking or not armed
    flags = LOGGED if r["ticked"] else 0
    if armed:
        flags |= ARMED
        if ticking and control_step(r, c, t, t - r["t_arm"]):
            flags |= LANDED_NOW
    length = _frame_reply(u8, r, c, t, armed)
    if flags & LOGGED and r["log_channel"] >= 0:
        _tick_record(u8, r, c, t, armed)
    if t >= r["due_us"]:
        flags |= DUE
    return (t << 12) | (length << 4) | flags


def _exchange(a, n):
    state = a[:STATE_BYTES].view(STATE)
    r = state[0]
    u8 = a[U8_AT:U8_AT + U8_SIZE]
    c = a[C_AT:ARENA_BYTES].view(np.float64)
    if n == CORE_TICK:
        return _answer(u8, r, c, r["t_now"], r["armed"], r["ticked"])
    data = u8
    # ---- the datagram: one plain state datagram (plantlink's checks), or an ODOMETRY frame the parser found ----
    if r["lone"]:
        e1 = 0
        if n < 12 or data[7] != plantlink.ODOMETRY_ID0 or data[8] != plantlink.ODOMETRY_ID1 \
                or data[9] != plantlink.ODOMETRY_ID2:
            return PARSE
    else:
        e1 = plantlink.state_frames(data, n)
        if e1 < 0 or not plantlink.state_crcs_ok(data, e1, n, _CRC):
            return PARSE
    l2 = int(data[e1 + 1])
    # ---- ODOMETRY's fields (a truncated payload reads as zeros) -----------------------------------------
    p0 = e1 + 10
    for k in range(64):
        u8[U8_SCRATCH + k] = data[p0 + k] if k < l2 else 0
    raw = u8[U8_SCRATCH:U8_SCRATCH + 64]
    t_u = raw[0:8].view(np.uint64)[0]
    if t_u >= T_MAX_US:
        r["bad_state"] += 1
        return BAD
    t = int(t_u)
    r["t_in"] = t
    # ---- the lockstep: a repeat is answered from the cache, a stale state ignored, a restart the shell's ------
    kind = classify(t, r["last_t"])
    if kind == REPEAT:
        r["repeats"] += 1
        return AGAIN
    if kind == STALE:
        r["stale"] += 1
        return OLD
    if kind == RESTART:
        return RESTARTED
    armed = r["cmd_armed"]
    if r["of_wait"] and armed and r["t_arm"] >= 0 and not r["wait_suspended"] and r["main_mode"] == OFFBOARD_MAIN \
            and not r["attitude_active"] and r["newest_stamp"] <= t:
        return HOLD  # SIM_OF_WAIT: the stream's samples do not reach t yet (Vehicle.stream_behind)
    # ---- the state: NED to the paper frame, finite ----------------------------------------------------------
    f = raw[8:64].view(np.float32)
    for k in range(13):
        if not math.isfinite(f[k]):
            r["bad_state"] += 1
            return BAD
    d = np.float64  # (numba's float() of a float32 stays float32)
    pos, vel, att, rates = frames.paper_state_from_ned(
        d(f[0]), d(f[1]), d(f[2]), (d(f[3]), d(f[4]), d(f[5]), d(f[6])), d(f[7]), d(f[8]), d(f[9]), d(f[10]),
        d(f[11]), d(f[12]))
    total = (0.0 + pos[0] + pos[1] + pos[2]) + (0.0 + vel[0] + vel[1] + vel[2]) \
        + (0.0 + att[0] + att[1] + att[2]) + (0.0 + rates[0] + rates[1] + rates[2])
    if not math.isfinite(total):
        r["bad_state"] += 1
        return BAD
    m = r["meas"]
    for i in range(3):
        m[i] = pos[i]
        m[3 + i] = vel[i]
        m[6 + i] = att[i]
        m[9 + i] = rates[i]
    odo = r["odo"]
    for k in range(13):  # (a loop: numba's slice assignment checks the operands' overlap, several times the cost)
        odo[k] = f[k]
    r["odo_quality"] = np.int8(data[p0 + ODOMETRY_QUALITY_AT]) if l2 > ODOMETRY_QUALITY_AT else 0
    r["kept_t"] = t
    r["kept"] = True
    r["states"] += 1
    # ---- what the core's state leaves to Python's tick (the state is the record's: ``meas``, ``odo``) -------
    if not r["plant_up"] or r["last_t"] < 0 or r["pending"]:
        return GENERAL  # the link coming up, the first state (or a new time base), commander outcomes due
    if armed != r["armed"]:
        return GENERAL  # arming or disarming
    task = r["task"]
    k_sp = 0
    i_sp = 0
    ticking = False
    if armed:
        if r["t_arm"] < 0 or task == TASK_GENERAL or r["override"] or r["land_state"] != AIRBORNE:
            return GENERAL  # a reference only Python computes; on the ground the observers are reset each tick
        if min(r["pos_next"], r["att_next"], r["obs_next"]) < 0:
            return GENERAL  # a loop's phase is not set (the first tick after arming or a reconfiguration)
        if task == TASK_OFFBOARD and (r["attitude_active"] or r["sp_count"] == 0):
            return GENERAL
        ticking = t - r["t_arm"] >= min(r["pos_next"], r["att_next"], r["obs_next"])  # (case time)
        if ticking and task == TASK_OFFBOARD:
            k_sp = due_promotions(r, t)  # SetpointStore._select: queued samples due at t become the latest
            i_sp = (r["sp_head"] + k_sp) % RING
            v = r["ring"][i_sp]
            if v[0] != v[0] or v[1] != v[1] or v[2] != v[2] or (
                    r["ring_flags"][i_sp] & (SLOT_HAS_YAW | SLOT_HAS_RATE) == SLOT_HAS_RATE):
                return GENERAL  # a velocity or acceleration axis, an integrated yaw: the store's Python
    # ---- the tick: from here on the exchange is this function's ---------------------------------------------
    r["t_now"] = t
    r["fast"] += 1
    if ticking:
        sp = r["sp"]
        if task == TASK_OFFBOARD:
            promote(r, k_sp)
            o = _offboard_setpoint(r, t, i_sp)
            for k in range(11):
                sp[k] = o[k]
            r["sp_last_t"] = t
        for k in range(12):
            c[C_IO + k] = m[k]
        for k in range(11):
            c[C_IO + 12 + k] = sp[k]
    return _answer(u8, r, c, t, armed, ticking)


#: The kernel, compiled (the first call compiles, or loads numba's on-disk cache); :func:`warm_up` first.
exchange: Callable[..., int] = numba.njit(cache=True)(_exchange)


def new_arena() -> np.ndarray:
    """The exchange's one array (``ARENA_BYTES``): the vehicle's record (:func:`record_of`, its "none" values set),
    the byte buffers (:func:`buffers_of`: the received datagram, the reply, scratch, the log record) and the
    cascade's arrays (:func:`cascade_of`)."""
    a = np.zeros(ARENA_BYTES, dtype=np.uint8)
    new_state(a)
    return a


def record_of(arena: np.ndarray) -> np.ndarray:
    """The arena's record (``fc.state.STATE``, one element): a view."""
    return arena[:STATE_BYTES].view(STATE)


def buffers_of(arena: np.ndarray) -> np.ndarray:
    """The arena's byte buffers (``U8_*``): a view."""
    return arena[U8_AT:U8_AT + U8_SIZE]


def cascade_of(arena: np.ndarray) -> np.ndarray:
    """The arena's cascade arrays (``C_*``, float64; ``Cascade.arrays``): a view."""
    return arena[C_AT:ARENA_BYTES].view(np.float64)


def warm_up() -> None:
    """Load the compiled exchange now (numba's cache; a cold one compiles) so the first state is on time: one
    call with the process's argument types, which returns PARSE at once. That the cache holds today's source is
    ``sitl_common.jit.refresh_cache``'s job."""
    exchange(new_arena(), 0)
