"""The plant link's state datagram, compiled: ``HIL_SENSOR + ODOMETRY`` framed into a preallocated buffer.

Per exchange simlink sends one datagram (``sitl_common.plantlink``: the 24 numbers of ``state_fields`` of the
world's measurement, the IMU's specific force from the true state's derivative). In Python that is a numba call
with tuples (~8 us of argument conversion), two ``struct`` packs, MAVLink 2 truncation and two CRCs. Here it is
one compiled call (``write_datagram``) over the world's own arrays that writes the finished datagram, sequence
numbers and CRCs (MCRF4XX with each message's ``crc_extra``) included, into ``out`` and returns its length.

The bytes are those of ``plantlink.encode_state_fields(Encoder(sysid, compid, seq=seq), t_us, fields, dropped)``
of the same numbers (tests/reference/link.py), which the unit tests hold this to byte for byte on random inputs.
A finite value too large for float32 (where ``struct`` raises ``OverflowError``) returns -1: the caller raises
``OverflowError(OVERFLOW)``, as the Python encoding did.

``controls_frame`` is the other direction: fc's reply, one plain HIL_ACTUATOR_CONTROLS frame, checked and decoded
without the general parser's scan (anything else goes to the parser).
"""

from __future__ import annotations

import math
import struct

import numba
import numpy as np
from numba.extending import register_jitable

from mavlean.crc import CRC_TABLE, frame_crc, tail_map
from simlink.fast import derivative
from simlink.world.kernel import S_APPLIED, S_MEAS, S_X
from sitl_common import frames, plantlink
from sitl_common.mcaplog import RecordFormat

_CRC = np.array(CRC_TABLE, dtype=np.uint16)
# ODOMETRY after its 13 floats (byte 60 on): the two covariances and the frame bytes, constant but for quality.
_TAIL = np.frombuffer(plantlink.ODOMETRY_TAIL, dtype=np.uint8).copy()
_TAIL_DROPPED = np.frombuffer(plantlink.ODOMETRY_TAIL_DROPPED, dtype=np.uint8).copy()
# HIL_SENSOR after its 13 floats (byte 60 on): fields_updated (every field) and id 0.
_SENSOR_TAIL = np.frombuffer(struct.pack("<IB", plantlink.HIL_SENSOR_ALL_FIELDS, 0), dtype=np.uint8).copy()
# The CRC over the tail as sent (MAVLink 2 truncation drops its trailing zeros; the frame bytes before them are not
# zero) and ODOMETRY's crc_extra, as one map of the CRC of the frame's bytes before it (``plantlink.frame_into``).
_TAILS_SENT = tuple(t.rstrip(b"\0") for t in (plantlink.ODOMETRY_TAIL, plantlink.ODOMETRY_TAIL_DROPPED))
_TAIL_SENT = np.array([len(t) for t in _TAILS_SENT], dtype=np.int64)
_TAIL_CRC = np.array([tail_map(t, plantlink.ODOMETRY_CRC_EXTRA) for t in _TAILS_SENT], dtype=np.uint16)
_FLT_MAX = float(np.finfo(np.float32).max)
#: What ``struct`` says packing a finite value beyond float32 (the state datagram's -1): the sender raises it.
OVERFLOW = "float too large to pack with f format"
#: Bytes ``out`` must hold: two frames of full (untruncated) payload.
DATAGRAM_BYTES = 2 * 12 + plantlink.SENSOR_SIZE + plantlink.ODOMETRY_SIZE
# Scratch: HIL_SENSOR payload at byte 0 (68 bytes: 17 float32 slots), ODOMETRY payload at byte 68 (236 bytes).
_ODO_OFF = (plantlink.SENSOR_SIZE + 3) // 4 * 4
SCRATCH_F32 = (_ODO_OFF + plantlink.ODOMETRY_SIZE + 3) // 4


for _fn in (frame_crc, plantlink.frame_into, plantlink.state_fields, plantlink.controls_rotors, frames.wrap_pi,
            frames.yaw_enu_to_ned, frames.euler_enu_to_ned, frames.quat_from_euler, frames.enu_to_ned,
            frames.ned_to_enu, frames.flu_to_frd, frames.body_rates_flu, frames.rotate_world_to_body):
    register_jitable(_fn)  # plain Python from Python, one implementation each; compiled into the kernels below


@numba.njit(cache=True)
def _put_u64(pay, off, v):
    for k in range(8):
        pay[off + k] = (v >> (8 * k)) & 0xFF


@numba.njit(cache=True)
def _f32(f32, idx, v):
    """float32 slot ``idx`` = v as struct's 'f' packs it; False if struct would raise (finite, too large)."""
    if abs(v) > _FLT_MAX and not math.isinf(v):
        r = np.float32(v)
        if math.isinf(r):
            return False
    f32[idx] = v
    return True


@numba.njit(cache=True)
def write_datagram(out, f32, pay, s, dist, wind, damping, gravity, supported, dropped, t_us, seq, sysid, compid):
    """The datagram of the world's float state ``s`` (``simlink.world.kernel``'s ``S_*`` layout: the measurement,
    the true state and the inputs applied over the last step) in the environment ``dist`` (6, the injected
    disturbance) + ``damping`` (6) * ``wind`` (3, ENU) at ``t_us`` into ``out`` (uint8, >= ``DATAGRAM_BYTES``;
    ``f32``: float32 scratch of ``SCRATCH_F32``, ``pay`` the same memory as bytes), frames numbered ``seq`` and
    ``seq + 1``; ``supported``: no acceleration (held, or on the ground); ``dropped``: ODOMETRY quality -1.
    Returns its length (-1: a value out of float32 range, see the module docstring)."""
    meas = s[S_MEAS:S_MEAS + 12]
    x = s[S_X:S_X + 12]
    u = s[S_APPLIED:S_APPLIED + 4]
    if supported:
        accel = (0.0, 0.0, 0.0)
    else:
        # The environment as World.environment() has it: the disturbance plus the wind's drag, per channel.
        d = (dist[0] + damping[0] * wind[0], dist[1] + damping[1] * wind[1], dist[2] + damping[2] * wind[2],
             dist[3], dist[4], dist[5])
        k = derivative((x[0], x[1], x[2], x[3], x[4], x[5], x[6], x[7], x[8], x[9], x[10], x[11]),
                        (u[0], u[1], u[2], u[3]), d,
                        (damping[0], damping[1], damping[2], damping[3], damping[4], damping[5]), gravity)
        accel = (k[6], k[7], k[8])
    f = plantlink.state_fields((meas[0], meas[1], meas[2], meas[3], meas[4], meas[5], meas[6], meas[7], meas[8],
                                meas[9], meas[10], meas[11]), accel, gravity)
    ok = True
    # HIL_SENSOR: time_usec, xacc..zmag (9), abs_pressure, diff_pressure 0, pressure_alt, temperature 15,
    # fields_updated, id 0.
    _put_u64(pay, 0, t_us)
    for i in range(10):
        ok &= _f32(f32, 2 + i, f[i])
    f32[12] = 0.0
    ok &= _f32(f32, 13, f[10])
    f32[14] = 15.0
    for k in range(5):  # (byte loops: a slice assignment checks the operands' overlap, several times the cost)
        pay[60 + k] = _SENSOR_TAIL[k]
    # ODOMETRY: time_usec, 13 floats (x y z, q, vx vy vz, body rates), then the constant tail.
    _put_u64(pay, _ODO_OFF, t_us)
    for i in range(13):
        ok &= _f32(f32, 19 + i, f[11 + i])
    tail = _TAIL_DROPPED if dropped else _TAIL
    for k in range(tail.shape[0]):
        pay[_ODO_OFF + 60 + k] = tail[k]
    if not ok:
        return -1
    n = plantlink.frame_into(out, 0, pay, 0, plantlink.SENSOR_SIZE, seq, sysid, compid, plantlink.ID_SENSOR,
                             plantlink.SENSOR_CRC_EXTRA, _CRC)
    return plantlink.frame_into(out, n, pay, _ODO_OFF, plantlink.ODOMETRY_SIZE, (seq + 1) & 0xFF, sysid, compid,
                                plantlink.ID_STATE, plantlink.ODOMETRY_CRC_EXTRA, _CRC, _TAIL_SENT[1 if dropped else 0],
                                _TAIL_CRC[1 if dropped else 0])


#: ``/sim/state``: one record per exchange, its body written by ``record_before`` and ``record_after``, its four
#: leading integers by ``simlink.link.hotpath``, at the offsets below.
STATE_FORMAT = RecordFormat(
    "SimState",
    [
        ("t_us", "int"),  # simulated time (HIL time_usec) of the state
        ("case_t_us", "int"),  # the world's case time (0 until release)
        ("released", "int"),
        ("landed", "int"),  # ground plane: sitting on the ground (always 0 without ground)
        ("state", 12),  # the true state, paper frame (ENU, ZYX Euler): x y z phi theta psi vx vy vz phi' theta' psi'
        ("d", 6),  # injected disturbance at case_t_us (zeros while held; the wind is logged apart)
        ("controls", 4),  # normalised controls received for t_us
        ("applied", 4),  # inputs applied over the last physics step of [t_us, t_us + period) (zeros while held)
        ("meas", 12),  # what fc was sent for t_us (the world's sensors; = state in the ideal world)
        ("wind", 3),  # the wind velocity at t_us, ENU m/s
        ("dropped", "int"),  # 1: this measurement was dropped (the previous one repeated)
    ],
    exact=True,
    encoding="cdr",  # binary records (sitl_common.mcaplog: ros2msg schema, CDR messages, the exact doubles)
)
#: The record's values after its four leading integers: the body (``state .. dropped``, 42 float64).
RECORD_BODY = STATE_FORMAT.width - STATE_FORMAT.offset("state")
_R_T, _R_CASE_T, _R_RELEASED, _R_LANDED, _R_STATE, _R_D, _R_CONTROLS, _R_APPLIED, _R_MEAS, _R_WIND, _R_DROPPED = (
    STATE_FORMAT.offset(name) for name in ("t_us", "case_t_us", "released", "landed", "state", "d", "controls",
                                           "applied", "meas", "wind", "dropped"))


@numba.njit(cache=True)
def record_before(rec, t_us, case_t_us, released, landed, s, wind, dropped):
    """The record's head (state ``t_us``, the world's case time, released over this exchange, landed) and its
    true state, measurement, wind and dropped flag: the instant the exchange starts from."""
    rec[_R_T] = t_us
    rec[_R_CASE_T] = case_t_us
    rec[_R_RELEASED] = 1.0 if released else 0.0
    rec[_R_LANDED] = 1.0 if landed else 0.0
    for i in range(12):
        rec[_R_STATE + i] = s[S_X + i]
        rec[_R_MEAS + i] = s[S_MEAS + i]
    for i in range(3):
        rec[_R_WIND + i] = wind[i]
    rec[_R_DROPPED] = 1.0 if dropped else 0.0


@numba.njit(cache=True)
def record_after(rec, s, d, c0, c1, c2, c3, released):
    """The record's injected disturbance, controls received and inputs applied (zeros unless released)."""
    for i in range(6):
        rec[_R_D + i] = d[i]
    c = (c0, c1, c2, c3)
    for i in range(4):
        rec[_R_CONTROLS + i] = c[i]
        rec[_R_APPLIED + i] = s[S_APPLIED + i] if released else 0.0


_MODE_AT = 10 + plantlink.CONTROLS_MODE_AT  # the mode byte in the frame
_ARMED = plantlink.MAV_MODE_FLAG_SAFETY_ARMED


@numba.njit(cache=True)
def controls_frame(data, n, scratch, head):
    """fc's plain reply in ``data[:n]`` (bytes or a uint8 array): exactly one unsigned MAVLink 2
    HIL_ACTUATOR_CONTROLS frame (magic, length within the definition, incompat flags 0, id and CRC checked as
    ``mavlean.Parser`` checks them), decoded as ``plantlink.decode_controls`` decodes it (payload truncation:
    zeros). Returns ``(ok, time_usec, c0, c1, c2, c3, armed)``; ``ok`` False: anything else (the rest is then
    zeros). ``scratch``: a float32 array of at least 8 (the payload's head is copied there to read its floats),
    ``head`` the same memory as bytes."""
    if (n < 12 or data[0] != 0xFD or data[2] != 0 or data[7] != plantlink.CONTROLS_ID0
            or data[8] != plantlink.CONTROLS_ID1 or data[9] != plantlink.CONTROLS_ID2):
        return False, np.uint64(0), 0.0, 0.0, 0.0, 0.0, False
    plen = np.int64(data[1])
    if plen > plantlink.CONTROLS_SIZE or n != 12 + plen:
        return False, np.uint64(0), 0.0, 0.0, 0.0, 0.0, False
    crc = frame_crc(data, 1, 10 + plen, plantlink.CONTROLS_CRC_EXTRA, _CRC)
    if crc != np.int64(data[10 + plen]) | (np.int64(data[11 + plen]) << 8):
        return False, np.uint64(0), 0.0, 0.0, 0.0, 0.0, False
    t_us = np.uint64(0)  # time_usec, flags, controls[0..3] (the first 32 payload bytes, zero padded) to head
    for k in range(32):
        head[k] = data[10 + k] if k < plen else 0
    for k in range(8):
        t_us |= np.uint64(head[k]) << np.uint64(8 * k)
    mode = data[_MODE_AT] if plen == plantlink.CONTROLS_SIZE else 0
    return (True, t_us, np.float64(scratch[4]), np.float64(scratch[5]), np.float64(scratch[6]),
            np.float64(scratch[7]), (mode & _ARMED) != 0)
