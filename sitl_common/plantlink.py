"""The plant link's message contract: what simlink sends, what fc answers, and how each field maps.

One lockstep exchange at simulated time ``t`` (microseconds since simlink started):

- simlink -> fc, one UDP datagram: ``HIL_SENSOR`` then ``ODOMETRY``, both with ``time_usec = t``.
  ODOMETRY carries what the world's sensors measure (the true state in the ideal world; ``quality`` -1 when the
  measurement was dropped and the previous one repeats) in float precision (HIL_STATE_QUATERNION and HIL_GPS
  would quantise position to ~1 cm and velocity to ~1 cm/s): ``frame_id = child_frame_id = MAV_FRAME_LOCAL_NED``, so
  x, y, z is NED position (m) and vx, vy, vz NED velocity (m/s); ``q`` the attitude (w, x, y, z) of body FRD in
  NED; roll/pitch/yawspeed the FRD body rates (rad/s). HIL_SENSOR carries the IMU's specific force (FRD, m/s^2),
  gyro (FRD, rad/s), a magnetometer (gauss), barometric pressure (hPa) and pressure altitude (m).
- fc -> simlink: ``HIL_ACTUATOR_CONTROLS`` with the same ``time_usec``; ``controls[0..3]`` are the paper's
  U1..U4 clipped to +-u_M and normalised by u_M (``U1 / u_M`` in [0, 1], ``U2..4 / u_M`` in [-1, 1]); the rest
  zero. ``mode`` has MAV_MODE_FLAG_SAFETY_ARMED (128) set while armed; ``flags`` = 1 (LOCKSTEP). With rotors
  (fc's ``CA_ROTOR_COUNT`` = 4) ``controls[0..3]`` are the four rotor commands in [0, 1] (``sitl_common.rotors``:
  PX4's quad X order) and ``flags`` = 3 (LOCKSTEP | ROTORS, bit 2 this project's); simlink refuses controls
  whose ROTORS bit disagrees with its world's ``rotors.enabled`` (counted as invalid, stated once).

- simlink -> fc, in a world with a GPS receiver (``world.gps``), every ``1 / gps.rate_hz`` s of simulated time:
  ``HIL_GPS`` appended to that exchange's datagram (``time_usec = t``): fix type, lat / lon (degE7) and alt (mm
  AMSL) of the receiver's measurement placed from simlink's home, eph / epv (cm), vel / vn / ve / vd (cm/s),
  cog (cdeg), satellites. fc's GPS_RAW_INT reports the last one (without it, fc's own from the state).

simlink holds the vehicle at its initial state until the first controls with the armed flag arrive; the
step they answer is case time 0. Both sides import this module; neither imports the other.
"""

from __future__ import annotations

import math
import struct
from typing import NamedTuple

from mavlean import Encoder, Frame
from mavlean.codec import MSG_ID_HIL_ACTUATOR_CONTROLS, MSG_ID_HIL_SENSOR, MSG_ID_ODOMETRY, UNKNOWN_COVARIANCE
from mavlean.crc import frame_crc
from mavlean.layout import get_layout
from sitl_common import frames

MAV_FRAME_LOCAL_NED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128
HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP = 1
#: This project's flag (MAVLink defines only LOCKSTEP): ``controls[0..3]`` are rotor commands (sitl_common.rotors).
HIL_ACTUATOR_CONTROLS_FLAGS_ROTORS = 2
HIL_SENSOR_ALL_FIELDS = 0x1FFF
ZERO_CONTROLS_12 = (0.0,) * 12
# A mid-latitude field (gauss) in NED; the simulated magnetometer rotates it into the body frame.
EARTH_FIELD_NED_GAUSS = (0.21, 0.01, 0.42)

Vec3 = tuple[float, float, float]
ID_STATE = MSG_ID_ODOMETRY
ID_SENSOR = MSG_ID_HIL_SENSOR
ID_CONTROLS = MSG_ID_HIL_ACTUATOR_CONTROLS
_HIL_GPS = get_layout("HIL_GPS")
ID_GPS = _HIL_GPS.msg_id


class PlantState(NamedTuple):
    """The true state as the flight controller receives it, back in the paper's frame (ENU, ZYX Euler)."""

    time_usec: int
    pos: Vec3
    vel: Vec3
    att: Vec3
    euler_rates: Vec3


def state_fields(state: tuple[float, ...], accel_enu: Vec3, gravity_mps2: float) -> tuple[float, ...]:
    """The 24 numbers of one state datagram, for the paper-frame 12-state ``state``.

    HIL_SENSOR: specific force (FRD, m/s^2; ``accel_enu`` is the true acceleration), gyro (FRD, rad/s), magnetometer
    (gauss), absolute pressure (hPa), pressure altitude (m); ODOMETRY: NED position (m), quaternion (w, x, y, z),
    NED velocity (m/s), FRD body rates (rad/s). Plain float math over ``sitl_common.frames`` (simlink runs it
    compiled: simlink/fast.py).
    """
    pos = (state[0], state[1], state[2])
    att = (state[3], state[4], state[5])
    vel = (state[6], state[7], state[8])
    rates = (state[9], state[10], state[11])
    roll, pitch, yaw = frames.euler_enu_to_ned(att)
    qw, qx, qy, qz = frames.quat_from_euler(roll, pitch, yaw)
    n, e, d = frames.enu_to_ned(pos)
    vn, ve, vd = frames.enu_to_ned(vel)
    p, qr, r = frames.flu_to_frd(frames.body_rates_flu(att, rates))
    specific = (accel_enu[0], accel_enu[1], accel_enu[2] + gravity_mps2)
    ax, ay, az = frames.flu_to_frd(frames.rotate_world_to_body(att, specific))
    mx, my, mz = frames.flu_to_frd(frames.rotate_world_to_body(att, frames.ned_to_enu(EARTH_FIELD_NED_GAUSS)))
    altitude = pos[2]
    pressure_hpa = 1013.25 * (1.0 - 2.25577e-5 * altitude) ** 5.25588
    return (ax, ay, az, p, qr, r, mx, my, mz, pressure_hpa, altitude, n, e, d, qw, qx, qy, qz, vn, ve, vd, p, qr, r)


# ---- the wire layout: the one table both sides' encoders, decoders and compiled kernels are derived from ---------
# Wire order of the three messages, checked against the codec's layouts at import: HIL_SENSOR is time_usec, 13
# floats, fields_updated, id; ODOMETRY is time_usec, x y z, q[4], vx vy vz, body rates, two covariances[21], then
# frame_id, child_frame_id and three extension bytes, all constant here; HIL_ACTUATOR_CONTROLS is time_usec,
# flags, controls[16], mode.
_SENSOR_LAYOUT = get_layout(MSG_ID_HIL_SENSOR)
_ODOMETRY_LAYOUT = get_layout(MSG_ID_ODOMETRY)
_CONTROLS_LAYOUT = get_layout(MSG_ID_HIL_ACTUATOR_CONTROLS)
if (_SENSOR_LAYOUT.packer.format != "<QfffffffffffffIB"
        or _ODOMETRY_LAYOUT.packer.format != "<Qfff4fffffff21f21fBBBBb"
        or _CONTROLS_LAYOUT.packer.format != "<QQ16fB"):
    raise ImportError("plantlink: HIL_SENSOR / ODOMETRY / HIL_ACTUATOR_CONTROLS wire layout is not the one this "
                      "module packs")
#: Full (untruncated) payload bytes, the frames' three message-id header bytes and ``crc_extra`` of each message.
SENSOR_SIZE = _SENSOR_LAYOUT.size
ODOMETRY_SIZE = _ODOMETRY_LAYOUT.size
CONTROLS_SIZE = _CONTROLS_LAYOUT.size
SENSOR_ID0, SENSOR_ID1, SENSOR_ID2 = _SENSOR_LAYOUT.frame_key[0]
ODOMETRY_ID0, ODOMETRY_ID1, ODOMETRY_ID2 = _ODOMETRY_LAYOUT.frame_key[0]
CONTROLS_ID0, CONTROLS_ID1, CONTROLS_ID2 = _CONTROLS_LAYOUT.frame_key[0]
SENSOR_CRC_EXTRA = _SENSOR_LAYOUT.crc_extra
ODOMETRY_CRC_EXTRA = _ODOMETRY_LAYOUT.crc_extra
CONTROLS_CRC_EXTRA = _CONTROLS_LAYOUT.crc_extra
#: Byte offsets in HIL_ACTUATOR_CONTROLS' payload: controls[0] (float32), mode (u8).
CONTROLS_AT = 16
CONTROLS_MODE_AT = CONTROLS_SIZE - 1


def frame_into(out, pos, pay, start, size, seq, sysid, compid, msg_id, crc_extra, crc_table, tail=0, tail_crc=None):
    """One unsigned MAVLink 2 frame of the payload ``pay[start:start + size]`` (trailing zeros dropped, >= 1
    byte kept: MAVLink 2 truncation) at ``out[pos]``; returns the position after it. ``pay`` may be ``out``
    itself with ``start = pos + 10`` (the payload already in place). ``tail_crc``: the payload as sent (truncated)
    always ends in the same ``tail`` bytes, and this is their ``mavlean.crc.tail_map`` with ``crc_extra``, which
    stands for running the CRC over them. Plain Python over numpy uint8 arrays; the compiled
    plant-link kernels (``fc.exchange``, ``simlink.link.fastlink``) compile it in (``register_jitable``)."""
    src = pay[start:start + size]  # views indexed from 0: compiled, no per-byte check of a negative index
    plen = size
    while plen > 1 and src[plen - 1] == 0:
        plen -= 1
    out[pos] = 0xFD
    out[pos + 1] = plen
    out[pos + 2] = 0
    out[pos + 3] = 0
    out[pos + 4] = seq
    out[pos + 5] = sysid
    out[pos + 6] = compid
    out[pos + 7] = msg_id & 0xFF
    out[pos + 8] = (msg_id >> 8) & 0xFF
    out[pos + 9] = (msg_id >> 16) & 0xFF
    end = pos + 10 + plen
    dst = out[pos + 10:end]
    for k in range(plen):
        dst[k] = src[k]
    if tail_crc is None:  # (numba types the rest only when tail_crc is given)
        crc = frame_crc(out, pos + 1, end, crc_extra, crc_table)
        out[end] = crc & 0xFF
        out[end + 1] = (crc >> 8) & 0xFF
        return end + 2
    g = frame_crc(out, pos + 1, end - tail, 0, crc_table)
    crc = tail_crc[g & 0xFF] ^ tail_crc[256 + (g >> 8)] ^ tail_crc[512]
    out[end] = crc & 0xFF
    out[end + 1] = (crc >> 8) & 0xFF
    return end + 2


def state_frames(data, n):
    """Where the frames of a plain state datagram ``data[:n]`` are: ``e1``, the offset of its ODOMETRY frame (its
    HIL_SENSOR frame is at 0), or -1 if it is not exactly an unsigned MAVLink 2 HIL_SENSOR frame then an unsigned
    ODOMETRY frame (magic, lengths within the definitions, incompat flags 0, ids; the CRCs are the caller's to
    check: :func:`state_crcs_ok`). Plain Python over bytes or a byte array; fc's exchange kernel compiles it in."""
    if n < 24 or data[0] != 0xFD or data[2] != 0 or data[7] != SENSOR_ID0 or data[8] != SENSOR_ID1 \
            or data[9] != SENSOR_ID2:
        return -1
    l1 = int(data[1])
    e1 = 12 + l1
    if l1 > SENSOR_SIZE or n < e1 + 12:
        return -1
    if data[e1] != 0xFD or data[e1 + 2] != 0 or data[e1 + 7] != ODOMETRY_ID0 or data[e1 + 8] != ODOMETRY_ID1 \
            or data[e1 + 9] != ODOMETRY_ID2:
        return -1
    l2 = int(data[e1 + 1])
    if l2 > ODOMETRY_SIZE or e1 + 12 + l2 != n:
        return -1
    return e1


def state_crcs_ok(data, e1, n, crc_table):
    """Both CRCs of the state datagram ``data[:n]`` whose frames :func:`state_frames` found (ODOMETRY at ``e1``),
    with each message's ``crc_extra`` (compiled into fc's exchange kernel)."""
    l1 = e1 - 12
    if frame_crc(data, 1, 10 + l1, SENSOR_CRC_EXTRA, crc_table) != int(data[10 + l1]) | (int(data[11 + l1]) << 8):
        return False
    return frame_crc(data, e1 + 1, n - 2, ODOMETRY_CRC_EXTRA, crc_table) == int(data[n - 2]) | (int(data[n - 1]) << 8)


_CONTROLS_PACK = _CONTROLS_LAYOUT.packer.pack
_SENSOR_PACK = _SENSOR_LAYOUT.packer.pack
_ODOMETRY_HEAD = struct.Struct("<Q13f")
#: ODOMETRY's payload after its 13 leading floats: the two covariances and the frame bytes, constant but for quality.
ODOMETRY_TAIL = struct.pack("<21f21fBBBBb", *UNKNOWN_COVARIANCE, *UNKNOWN_COVARIANCE, MAV_FRAME_LOCAL_NED,
                            MAV_FRAME_LOCAL_NED, 0, 0, 0)
# A dropped measurement (the world's sensors delivered nothing new: the previous one is repeated) is flagged with
# ODOMETRY quality -1 ("odometry has failed"); the lockstep datagram itself always goes, it is the clock.
ODOMETRY_TAIL_DROPPED = ODOMETRY_TAIL[:-1] + struct.pack("<b", -1)


def encode_state_fields(enc: Encoder, time_usec: int, f: tuple[float, ...], dropped: bool = False) -> bytes:
    """One datagram, HIL_SENSOR + ODOMETRY at ``time_usec``, from :func:`state_fields`' numbers (the bytes of
    ``Encoder.hil_sensor`` + ``Encoder.odometry``, without their keyword handling); ``dropped``: ODOMETRY
    quality -1 (the numbers repeat the previous measurement)."""
    sensor = _SENSOR_PACK(time_usec, *f[:10], 0.0, f[10], 15.0, HIL_SENSOR_ALL_FIELDS, 0)
    odometry = _ODOMETRY_HEAD.pack(time_usec, *f[11:24]) + (ODOMETRY_TAIL_DROPPED if dropped else ODOMETRY_TAIL)
    return enc.encode_payload(MSG_ID_HIL_SENSOR, sensor) + enc.encode_payload(MSG_ID_ODOMETRY, odometry)


def encode_state(
    enc: Encoder,
    *,
    time_usec: int,
    state: tuple[float, ...],
    accel_enu: Vec3,
    gravity_mps2: float,
) -> bytes:
    """One datagram: HIL_SENSOR + ODOMETRY for the paper-frame 12-state ``state`` at ``time_usec``.

    ``accel_enu`` is the true acceleration (m/s^2, ENU) for the IMU's specific force.
    """
    return encode_state_fields(enc, time_usec, state_fields(state, accel_enu, gravity_mps2))


def decode_state(frame: Frame) -> PlantState:
    """An ODOMETRY frame (decoded by ``mavlean.Parser``) -> the paper-frame state (raises as
    ``frames.paper_state_from_ned`` does on a degenerate quaternion or values beyond float range)."""
    f = frame.fields
    pos, vel, att, euler_rates = frames.paper_state_from_ned(f.x, f.y, f.z, f.q, f.vx, f.vy, f.vz, f.rollspeed,
                                                             f.pitchspeed, f.yawspeed)
    return tuple.__new__(PlantState, (f.time_usec, pos, vel, att, euler_rates))


def encode_controls(enc: Encoder, *, time_usec: int, controls: tuple[float, ...], armed: bool,
                    rotors: bool = False) -> bytes:
    """HIL_ACTUATOR_CONTROLS answering the state stamped ``time_usec`` (the bytes of
    ``Encoder.hil_actuator_controls``, packed in wire order here: it is on the lockstep's hot path); ``rotors``:
    the controls are rotor commands (the ROTORS flag)."""
    c0, c1, c2, c3 = controls
    flags = HIL_ACTUATOR_CONTROLS_FLAGS_LOCKSTEP | (HIL_ACTUATOR_CONTROLS_FLAGS_ROTORS if rotors else 0)
    return enc.encode_payload(MSG_ID_HIL_ACTUATOR_CONTROLS, _CONTROLS_PACK(
        time_usec, flags, c0, c1, c2, c3, *ZERO_CONTROLS_12,
        MAV_MODE_FLAG_SAFETY_ARMED if armed else 0,
    ))


def decode_controls(frame: Frame) -> tuple[int, tuple[float, float, float, float], bool]:
    """A HIL_ACTUATOR_CONTROLS frame -> (time_usec, normalised U1..U4, armed)."""
    f = frame.fields
    return f.time_usec, f.controls[:4], bool(f.mode & MAV_MODE_FLAG_SAFETY_ARMED)


def controls_rotors(frame_bytes: bytes) -> bool:
    """Whether a HIL_ACTUATOR_CONTROLS frame (its raw MAVLink 2 bytes) carries the ROTORS flag."""
    return len(frame_bytes) > 18 and frame_bytes[1] > 8 and bool(frame_bytes[18] & HIL_ACTUATOR_CONTROLS_FLAGS_ROTORS)


def rotors_mismatch(world_rotors: bool) -> str:
    """The refusal's text when fc's controls disagree with the world about rotors."""
    if world_rotors:
        return ("plant link: this world flies rotors (world.rotors.enabled) but fc sends virtual inputs: set "
                "CA_ROTOR_COUNT = 4 (allocation.rotor_count); controls refused")
    return ("plant link: fc sends rotor commands (CA_ROTOR_COUNT = 4) but this world takes virtual inputs: set "
            "world.rotors.enabled or CA_ROTOR_COUNT = 0; controls refused")


class GpsReport(NamedTuple):
    """A HIL_GPS as fc reads it (MAVLink units: degE7, mm, cm, cm/s, cdeg)."""

    time_usec: int
    fix_type: int
    lat: int
    lon: int
    alt: int
    eph: int
    epv: int
    vel: int
    vn: int
    ve: int
    vd: int
    cog: int
    satellites_visible: int


def _clamped(x: float, limit: int) -> int:
    return max(-limit, min(limit, round(x)))


def encode_gps(enc: Encoder, *, time_usec: int, fix_type: int, lat_deg: float, lon_deg: float, alt_m: float,
               vel_ned_mps: Vec3, eph_cm: int, epv_cm: int, cog_cdeg: int, satellites: int) -> bytes:
    """One HIL_GPS frame (appended by simlink to the exchange's datagram when a fix is due)."""
    vn, ve, vd = (x * 100.0 for x in vel_ned_mps)
    vel = min(0xFFFE, round(math.hypot(vn, ve)))
    return enc.encode_payload(ID_GPS, _HIL_GPS.pack_fields(
        time_usec=time_usec, fix_type=fix_type, lat=round(lat_deg * 1e7), lon=round(lon_deg * 1e7),
        alt=_clamped(alt_m * 1000.0, 2147483647), eph=eph_cm, epv=epv_cm, vel=vel, vn=_clamped(vn, 32767),
        ve=_clamped(ve, 32767), vd=_clamped(vd, 32767), cog=cog_cdeg, satellites_visible=satellites, id=0, yaw=0))


def decode_gps(frame: Frame) -> GpsReport:
    """A HIL_GPS frame (not among the parser's hot ids: decoded here from its bytes) -> its fields."""
    raw = frame.raw
    payload = raw[10:10 + raw[1]] if raw[0] == 0xFD else raw[6:6 + raw[1]]  # MAVLink 2 / 1 header
    f = _HIL_GPS.unpack_payload(bytes(payload))
    return GpsReport(*(getattr(f, name) for name in GpsReport._fields))
