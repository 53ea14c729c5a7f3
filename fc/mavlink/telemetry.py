"""Outgoing MAVLink frames of the GCS links (and the plant-link HEARTBEAT), one :class:`Outbox` per link, and the
per-link stream schedule (:class:`Streams`).

Encoded with ``mavlean.Encoder`` (byte-identical to pymavlink's ``common`` dialect, a few microseconds instead of
tens), one sequence counter per link as PX4 does. The streams due at one tick go out as one datagram.

Default rates (Hz; simulated time), PX4's "normal" profile on the GCS link and "onboard" on the API link, except
ATTITUDE and LOCAL_POSITION_NED, which stay at 50/100 Hz because GCS scripts take their time base (and the pace
of their setpoint stream) from them, and ATTITUDE_QUATERNION and the ESO DEBUG_VECTs at 10 Hz on the API link (a
Python client parsing every message must keep up at --speed max). Each can be changed per link with
MAV_CMD_SET_MESSAGE_INTERVAL.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable
from typing import TYPE_CHECKING

from fc.mavlink.standard_modes import CURRENT_MODE_LAYOUT
from mavlean import Encoder, MessageLayout, get_layout
from mavlean.crc import crc16
from mavlean.layout import LAYOUTS

if TYPE_CHECKING:
    from fc.health import Sensors
    from sitl_common.plantlink import GpsReport

MAV_TYPE_QUADROTOR = 2
MAV_AUTOPILOT_PX4 = 12
MAV_TYPE_GCS = 6
MAV_AUTOPILOT_INVALID = 8
MAVLINK_VERSION = 3
MAV_COMP_ID_AUTOPILOT1 = 1

_HEARTBEAT = get_layout("HEARTBEAT")
_ATTITUDE = get_layout("ATTITUDE")
_LOCAL_POSITION_NED = get_layout("LOCAL_POSITION_NED")
_STATUSTEXT = get_layout("STATUSTEXT")
_NAMED_VALUE_INT = get_layout("NAMED_VALUE_INT")
_COMMAND_ACK = get_layout("COMMAND_ACK")
_SYS_STATUS = get_layout("SYS_STATUS")
_EXTENDED_SYS_STATE = get_layout("EXTENDED_SYS_STATE")
_ATTITUDE_QUATERNION = get_layout("ATTITUDE_QUATERNION")
_POSITION_TARGET_LOCAL_NED = get_layout("POSITION_TARGET_LOCAL_NED")
_ATTITUDE_TARGET = get_layout("ATTITUDE_TARGET")
_HOME_POSITION = get_layout("HOME_POSITION")
_ESTIMATOR_STATUS = get_layout("ESTIMATOR_STATUS")
_SYSTEM_TIME = get_layout("SYSTEM_TIME")
_DEBUG_VECT = get_layout("DEBUG_VECT")
_TIMESYNC = get_layout("TIMESYNC")
_PING = get_layout("PING")
_AUTOPILOT_VERSION = get_layout("AUTOPILOT_VERSION")
_GLOBAL_POSITION_INT = get_layout("GLOBAL_POSITION_INT")
_GPS_RAW_INT = get_layout("GPS_RAW_INT")
_GPS_GLOBAL_ORIGIN = get_layout("GPS_GLOBAL_ORIGIN")
_VFR_HUD = get_layout("VFR_HUD")
_BATTERY_STATUS = get_layout("BATTERY_STATUS")
_MISSION_CURRENT = get_layout("MISSION_CURRENT")
_ALTITUDE = get_layout("ALTITUDE")
_U32 = 0xFFFFFFFF
_CRC_LE = struct.Struct("<H").pack
#: crc_extra (as one byte) by the header's 3 message-id bytes.
_CRC_EXTRA = {layout.frame_key[0]: layout.frame_key[1] for layout in LAYOUTS.values()}
_CRC_EXTRA[CURRENT_MODE_LAYOUT.frame_key[0]] = CURRENT_MODE_LAYOUT.frame_key[1]  # a stream outside common
STATUSTEXT_MAX = 50


def _wire_packer(layout: MessageLayout, *wire_fieldnames: str) -> Callable[..., bytes]:
    """The layout's precompiled ``struct`` pack: the payload from the flat wire-order values (numeric arrays
    element by element), without ``pack_fields``' reordering; the order the callers use is checked here against
    the layout (pymavlink's)."""
    if wire_fieldnames != layout.wire_fieldnames:
        raise AssertionError(f"{layout.name}: wire order is {layout.wire_fieldnames}")
    return layout.packer.pack


# The streamed messages' packers (the others go through pack_fields): the same bytes as pack_fields
# (tests/unit/test_telemetry_encoding.py), a few function calls fewer per message.
_PACK_HEARTBEAT = _wire_packer(_HEARTBEAT, "custom_mode", "type", "autopilot", "base_mode", "system_status",
                               "mavlink_version")
_PACK_ATTITUDE = _wire_packer(_ATTITUDE, "time_boot_ms", "roll", "pitch", "yaw", "rollspeed", "pitchspeed",
                              "yawspeed")
_PACK_LOCAL_POSITION_NED = _wire_packer(_LOCAL_POSITION_NED, "time_boot_ms", "x", "y", "z", "vx", "vy", "vz")
_PACK_GLOBAL_POSITION_INT = _wire_packer(_GLOBAL_POSITION_INT, "time_boot_ms", "lat", "lon", "alt", "relative_alt",
                                         "vx", "vy", "vz", "hdg")
_PACK_ATTITUDE_QUATERNION = _wire_packer(_ATTITUDE_QUATERNION, "time_boot_ms", "q1", "q2", "q3", "q4", "rollspeed",
                                         "pitchspeed", "yawspeed", "repr_offset_q")
_PACK_POSITION_TARGET_LOCAL_NED = _wire_packer(_POSITION_TARGET_LOCAL_NED, "time_boot_ms", "x", "y", "z", "vx", "vy",
                                               "vz", "afx", "afy", "afz", "yaw", "yaw_rate", "type_mask",
                                               "coordinate_frame")
_PACK_ATTITUDE_TARGET = _wire_packer(_ATTITUDE_TARGET, "time_boot_ms", "q", "body_roll_rate", "body_pitch_rate",
                                     "body_yaw_rate", "thrust", "type_mask")
_PACK_SYS_STATUS = _wire_packer(
    _SYS_STATUS, "onboard_control_sensors_present", "onboard_control_sensors_enabled",
    "onboard_control_sensors_health", "load", "voltage_battery", "current_battery", "drop_rate_comm", "errors_comm",
    "errors_count1", "errors_count2", "errors_count3", "errors_count4", "battery_remaining",
    "onboard_control_sensors_present_extended", "onboard_control_sensors_enabled_extended",
    "onboard_control_sensors_health_extended")
_PACK_EXTENDED_SYS_STATE = _wire_packer(_EXTENDED_SYS_STATE, "vtol_state", "landed_state")
_PACK_VFR_HUD = _wire_packer(_VFR_HUD, "airspeed", "groundspeed", "alt", "climb", "heading", "throttle")
_PACK_DEBUG_VECT = _wire_packer(_DEBUG_VECT, "time_usec", "x", "y", "z", "name")
_PACK_ESTIMATOR_STATUS = _wire_packer(_ESTIMATOR_STATUS, "time_usec", "vel_ratio", "pos_horiz_ratio",
                                      "pos_vert_ratio", "mag_ratio", "hagl_ratio", "tas_ratio", "pos_horiz_accuracy",
                                      "pos_vert_accuracy", "flags")
_PACK_SYSTEM_TIME = _wire_packer(_SYSTEM_TIME, "time_unix_usec", "time_boot_ms")
_PACK_GPS_RAW_INT = _wire_packer(_GPS_RAW_INT, "time_usec", "lat", "lon", "alt", "eph", "epv", "vel", "cog",
                                 "fix_type", "satellites_visible", "alt_ellipsoid", "h_acc", "v_acc", "vel_acc",
                                 "hdg_acc", "yaw")

# Message ids of the streams.
HEARTBEAT = _HEARTBEAT.msg_id
SYS_STATUS = _SYS_STATUS.msg_id
SYSTEM_TIME = _SYSTEM_TIME.msg_id
ATTITUDE = _ATTITUDE.msg_id
ATTITUDE_QUATERNION = _ATTITUDE_QUATERNION.msg_id
LOCAL_POSITION_NED = _LOCAL_POSITION_NED.msg_id
ATTITUDE_TARGET = _ATTITUDE_TARGET.msg_id
POSITION_TARGET_LOCAL_NED = _POSITION_TARGET_LOCAL_NED.msg_id
ESTIMATOR_STATUS = _ESTIMATOR_STATUS.msg_id
HOME_POSITION = _HOME_POSITION.msg_id
EXTENDED_SYS_STATE = _EXTENDED_SYS_STATE.msg_id
DEBUG_VECT = _DEBUG_VECT.msg_id
AUTOPILOT_VERSION = _AUTOPILOT_VERSION.msg_id
GLOBAL_POSITION_INT = _GLOBAL_POSITION_INT.msg_id
GPS_RAW_INT = _GPS_RAW_INT.msg_id
GPS_GLOBAL_ORIGIN = _GPS_GLOBAL_ORIGIN.msg_id
VFR_HUD = _VFR_HUD.msg_id
BATTERY_STATUS = _BATTERY_STATUS.msg_id
MISSION_CURRENT = _MISSION_CURRENT.msg_id
ALTITUDE = _ALTITUDE.msg_id
#: CURRENT_MODE (development.xml: fc.mavlink.standard_modes, which frames it).
CURRENT_MODE = CURRENT_MODE_LAYOUT.msg_id

#: Default stream rates (Hz) of the GCS link and of the API link. DEBUG_VECT carries the ESO estimates.
GCS_RATES_HZ: dict[int, float] = {
    HEARTBEAT: 1.0, SYS_STATUS: 1.0, EXTENDED_SYS_STATE: 1.0, ATTITUDE: 50.0, ATTITUDE_QUATERNION: 10.0,
    LOCAL_POSITION_NED: 50.0, POSITION_TARGET_LOCAL_NED: 1.5, ATTITUDE_TARGET: 2.0, HOME_POSITION: 0.5,
    ESTIMATOR_STATUS: 0.5, SYSTEM_TIME: 1.0, DEBUG_VECT: 10.0,
    GLOBAL_POSITION_INT: 5.0, GPS_RAW_INT: 1.0, GPS_GLOBAL_ORIGIN: 0.2, VFR_HUD: 4.0, BATTERY_STATUS: 0.5,
    MISSION_CURRENT: 1.0, ALTITUDE: 1.0, CURRENT_MODE: 0.5,
}
API_RATES_HZ: dict[int, float] = {
    HEARTBEAT: 1.0, SYS_STATUS: 5.0, EXTENDED_SYS_STATE: 5.0, ATTITUDE: 100.0, ATTITUDE_QUATERNION: 10.0,
    LOCAL_POSITION_NED: 100.0, POSITION_TARGET_LOCAL_NED: 10.0, ATTITUDE_TARGET: 10.0, HOME_POSITION: 0.5,
    ESTIMATOR_STATUS: 1.0, SYSTEM_TIME: 1.0, DEBUG_VECT: 10.0,
    GLOBAL_POSITION_INT: 50.0, GPS_RAW_INT: 5.0, GPS_GLOBAL_ORIGIN: 0.2, VFR_HUD: 10.0, BATTERY_STATUS: 0.5,
    MISSION_CURRENT: 1.0, ALTITUDE: 10.0, CURRENT_MODE: 0.5,
}
#: GPS_RAW_INT of the simulated receiver: 3D fix, satellites, HDOP/VDOP (x100), accuracies (mm).
GPS_FIX_3D = 3
GPS_SATELLITES = 10
GPS_EPH = 80
GPS_EPV = 120
GPS_H_ACC_MM = 500
GPS_V_ACC_MM = 800
#: Names of the ESO disturbance estimates (DEBUG_VECT.name): translational (NED, m/s^2), rotational (rad/s^2).
ESO_DXYZ = "ESO_DXYZ"
ESO_DRPY = "ESO_DRPY"

# MAV_PROTOCOL_CAPABILITY bits of what this controller does.
CAP_MISSION_INT = 4
CAP_COMMAND_INT = 8
CAP_PARAM_ENCODE_BYTEWISE = 16
CAP_FTP = 32
CAP_SET_ATTITUDE_TARGET = 64
CAP_SET_POSITION_TARGET_LOCAL_NED = 128
CAP_MAVLINK2 = 8192
CAP_MISSION_FENCE = 16384
CAP_MISSION_RALLY = 32768
CAPABILITIES = (CAP_MAVLINK2 | CAP_MISSION_INT | CAP_COMMAND_INT
                | CAP_SET_POSITION_TARGET_LOCAL_NED | CAP_SET_ATTITUDE_TARGET
                | CAP_PARAM_ENCODE_BYTEWISE | CAP_FTP)
CAPABILITIES |= CAP_MISSION_FENCE | CAP_MISSION_RALLY  # mission types 1 and 2 (fc.mission, fc.fence)
#: AUTOPILOT_VERSION.flight_sw_version: 0.1.0, release (PX4's major << 24 | minor << 16 | patch << 8 | type).
FLIGHT_SW_VERSION = (0 << 24) | (1 << 16) | (0 << 8) | 255

# ESTIMATOR_STATUS flags: attitude, horizontal/vertical velocity, relative horizontal position, vertical
# position, predicted relative horizontal position.
ESTIMATOR_FLAGS_GOOD = 1 | 2 | 4 | 8 | 32 | 256

Vec3 = tuple[float, float, float]


def _i16(x: float) -> int:
    r = round(x)
    return r if -32768 <= r <= 32767 else (32767 if r > 0 else -32768)


def time_boot_ms(t_us: int) -> int:
    """Simulated microseconds -> MAVLink ``time_boot_ms`` (uint32, wraps after 49.7 days)."""
    return (t_us // 1000) & _U32


class Streams:
    """One link's telemetry schedule in simulated time: an interval per message id, and when each is next due.

    ``set_interval(msg_id, us)``: ``-1`` disables, ``0`` restores the default, anything else is the interval.
    ``due(t)`` lists the ids due at ``t``; a stream is due at the first tick of a (re)start, then at the first
    tick at or after each multiple of its interval (a grid in simulated time, the same for every stream, so
    the 50 Hz streams and the 10 Hz ones share their ticks and their datagrams; a stream late by a whole
    interval skips to the next grid point). ``next_us`` is the earliest time anything is due (callers skip the
    check before it).
    """

    __slots__ = ("_active", "_defaults", "_interval", "next_us")

    def __init__(self, rates_hz: dict[int, float]) -> None:
        self._defaults = {m: round(1e6 / hz) for m, hz in rates_hz.items()}
        self._interval: dict[int, int] = dict(self._defaults)
        # The enabled streams in the schedule's order: [msg_id, interval_us, next due us or None (at the next
        # tick)]; a flat list walked at every due time (the disabled ones left out).
        self._active: list[list] = []
        self._rebuild({})
        self.next_us = 0

    def _rebuild(self, nxt: dict[int, int | None]) -> None:
        self._active = [[m, interval, nxt.get(m)] for m, interval in self._interval.items() if interval >= 0]

    def _next_times(self) -> dict[int, int | None]:
        return {e[0]: e[2] for e in self._active}

    def streamable(self, msg_id: int) -> bool:
        return msg_id in self._defaults

    def interval_us(self, msg_id: int) -> int:
        """The current interval (us), -1 if disabled; ``KeyError`` if there is no such stream."""
        return self._interval[msg_id]

    def set_interval(self, msg_id: int, interval_us: int) -> bool:
        """False if ``msg_id`` is not a stream of this link."""
        if msg_id not in self._defaults:
            return False
        self._interval[msg_id] = self._defaults[msg_id] if interval_us == 0 else (-1 if interval_us < 0
                                                                                 else interval_us)
        nxt = self._next_times()
        nxt.pop(msg_id, None)  # due at the next tick, then on the new interval
        self._rebuild(nxt)
        self.next_us = 0
        return True

    def reset(self) -> None:
        """Forget the phases (a new time base): everything is due at the next tick."""
        self._rebuild({})
        self.next_us = 0

    def due(self, t_us: int) -> list[int]:
        if t_us < self.next_us:
            return []
        out = []
        earliest = 1 << 62
        for e in self._active:
            n = e[2]
            if n is None or t_us >= n:
                out.append(e[0])
                # Next on the stream's grid (multiples of its interval in simulated time): the streams of
                # one rate, and of rates that divide each other, fall due at the same ticks whenever they
                # were (re)started, so they go out as one datagram.
                interval = e[1]
                n = e[2] = n + interval if n is not None and t_us - n < interval else (t_us // interval + 1) * interval
            if n < earliest:
                earliest = n
        self.next_us = earliest
        return out

    def push(self, msg_id: int, t_us: int) -> None:
        """``msg_id`` was just sent at ``t_us`` outside the schedule: its next one is at the first grid point
        at least an interval later."""
        interval = self._interval.get(msg_id, -1)
        if interval > 0:
            n = -(-(t_us + interval) // interval) * interval
            for e in self._active:
                if e[0] == msg_id:
                    e[2] = n
            self.next_us = min(self.next_us, n)


class Outbox:
    """Frames from (system_id, component 1) with this link's sequence counter."""

    __slots__ = ("_att_id", "_enc", "_frame", "_ids", "_lpos_id", "_pack_att", "_pack_lpos")

    def __init__(self, system_id: int, component_id: int = MAV_COMP_ID_AUTOPILOT1) -> None:
        self._enc = Encoder(system_id, component_id)
        self._ids = bytes((self._enc.system_id, self._enc.component_id))
        self._frame = self._enc.encode_payload
        self._pack_att = _PACK_ATTITUDE
        self._pack_lpos = _PACK_LOCAL_POSITION_NED
        self._att_id = _ATTITUDE.msg_id
        self._lpos_id = _LOCAL_POSITION_NED.msg_id

    @property
    def encoder(self) -> Encoder:
        return self._enc

    def resequence(self, data: bytes) -> bytes:
        """Unsigned MAVLink 2 frames (none, one or more back to back) that another link's Outbox encoded, as
        this one encodes the same payloads: its sequence numbers (advanced), system and component ids, CRCs
        (``fc.mavlink.assembly.stream_frames``: a due time's telemetry differs between links in these only)."""
        enc = self._enc
        ids = self._ids
        out = []
        pos = 0
        n = len(data)
        while pos < n:
            end = pos + 10 + data[pos + 1]
            seq = enc.seq
            enc.seq = seq + 1
            body = bytes((data[pos + 1], 0, 0, seq)) + ids + data[pos + 7:end]
            out.append(b"\xfd" + body + _CRC_LE(crc16(body + _CRC_EXTRA[data[pos + 7:pos + 10]])))
            pos = end + 2
        return out[0] if len(out) == 1 else b"".join(out)

    def heartbeat(self, *, base_mode: int, custom_mode: int, system_status: int,
                  mav_type: int = MAV_TYPE_QUADROTOR, autopilot: int = MAV_AUTOPILOT_PX4) -> bytes:
        payload = _PACK_HEARTBEAT(custom_mode, mav_type, autopilot, base_mode, system_status, MAVLINK_VERSION)
        return self._frame(_HEARTBEAT.msg_id, payload)

    def attitude_position(self, ms: int, att_ned: Vec3, rates_frd: Vec3, pos_ned: Vec3, vel_ned: Vec3) -> bytes:
        """ATTITUDE (NED roll/pitch/yaw, FRD body rates) + LOCAL_POSITION_NED, one datagram."""
        frame = self._frame
        att = frame(self._att_id, self._pack_att(ms, att_ned[0], att_ned[1], att_ned[2],
                                                 rates_frd[0], rates_frd[1], rates_frd[2]))
        lpos = frame(self._lpos_id, self._pack_lpos(ms, pos_ned[0], pos_ned[1], pos_ned[2],
                                                    vel_ned[0], vel_ned[1], vel_ned[2]))
        return att + lpos

    def statustext(self, severity: int, text: str) -> bytes:
        data = text.encode("ascii", "replace")[:STATUSTEXT_MAX]
        return self._frame(_STATUSTEXT.msg_id, _STATUSTEXT.pack_fields(severity, data, 0, 0))

    def named_value_int(self, ms: int, name: str, value: int) -> bytes:
        return self._frame(_NAMED_VALUE_INT.msg_id, _NAMED_VALUE_INT.pack_fields(ms, name.encode()[:10], value))

    def command_ack(self, command: int, result: int, target_system: int, target_component: int) -> bytes:
        payload = _COMMAND_ACK.pack_fields(command, result, 0, 0, target_system, target_component)
        return self._frame(_COMMAND_ACK.msg_id, payload)

    def attitude(self, ms: int, att_ned: Vec3, rates_frd: Vec3) -> bytes:
        return self._frame(self._att_id, self._pack_att(ms, att_ned[0], att_ned[1], att_ned[2],
                                                        rates_frd[0], rates_frd[1], rates_frd[2]))

    def local_position_ned(self, ms: int, pos_ned: Vec3, vel_ned: Vec3) -> bytes:
        return self._frame(self._lpos_id, self._pack_lpos(ms, pos_ned[0], pos_ned[1], pos_ned[2],
                                                          vel_ned[0], vel_ned[1], vel_ned[2]))

    def attitude_quaternion(self, ms: int, q: tuple[float, float, float, float], rates_frd: Vec3) -> bytes:
        payload = _PACK_ATTITUDE_QUATERNION(ms, q[0], q[1], q[2], q[3], rates_frd[0], rates_frd[1], rates_frd[2],
                                            0.0, 0.0, 0.0, 0.0)
        return self._frame(_ATTITUDE_QUATERNION.msg_id, payload)

    def sys_status(self, sensors: Sensors, *, errors_comm: int,
                   battery: tuple[float, float, float] | None = None) -> bytes:
        """``sensors``: the sensor masks (fc.health); ``battery``: (voltage V, current A, remaining 0..1), None: not
        reported."""
        mv, ca, rem = (0xFFFF, -1, -1) if battery is None else (
            min(0xFFFE, round(battery[0] * 1000.0)), min(32767, round(battery[1] * 100.0)), round(battery[2] * 100))
        payload = _PACK_SYS_STATUS(sensors.present, sensors.enabled, sensors.health, 0, mv, ca, 0,
                                   min(errors_comm, 0xFFFF), 0, 0, 0, 0, rem, sensors.present_extended,
                                   sensors.enabled_extended, sensors.health_extended)
        return self._frame(_SYS_STATUS.msg_id, payload)

    def altitude(self, t_us: int, *, amsl_m: float, local_m: float, relative_m: float) -> bytes:
        """ALTITUDE (PX4's stream): ``altitude_monotonic`` and ``altitude_amsl`` the altitude AMSL (no barometer
        model: the state's), ``altitude_local`` above the local origin, ``altitude_relative`` above home (NaN
        without one); no terrain or distance sensor: NaN."""
        nan = math.nan
        return self._frame(_ALTITUDE.msg_id, _ALTITUDE.pack_fields(t_us, amsl_m, amsl_m, local_m, relative_m, nan,
                                                                   nan))

    def extended_sys_state(self, landed_state: int) -> bytes:
        return self._frame(_EXTENDED_SYS_STATE.msg_id, _PACK_EXTENDED_SYS_STATE(0, landed_state))

    def position_target_local_ned(self, ms: int, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float, yaw_rate: float,
                                  type_mask: int = 0) -> bytes:
        payload = _PACK_POSITION_TARGET_LOCAL_NED(ms, pos[0], pos[1], pos[2], vel[0], vel[1], vel[2], acc[0], acc[1],
                                                  acc[2], yaw, yaw_rate, type_mask, 1)
        return self._frame(_POSITION_TARGET_LOCAL_NED.msg_id, payload)

    def attitude_target(self, ms: int, q: tuple[float, float, float, float], thrust: float) -> bytes:
        payload = _PACK_ATTITUDE_TARGET(ms, q[0], q[1], q[2], q[3], 0.0, 0.0, 0.0, thrust, 7)  # no body rates
        return self._frame(_ATTITUDE_TARGET.msg_id, payload)

    def home_position(self, t_us: int, home_ned: Vec3, geo: Vec3) -> bytes:
        """Home: local (NED, m) and geodetic (lat, lon deg, alt m AMSL)."""
        payload = _HOME_POSITION.pack_fields(round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0),
                                             home_ned[0], home_ned[1], home_ned[2], (1.0, 0.0, 0.0, 0.0), 0.0, 0.0,
                                             0.0, t_us)
        return self._frame(_HOME_POSITION.msg_id, payload)

    def global_position_int(self, ms: int, geo: Vec3, rel_alt_m: float, vel_ned: Vec3, hdg_rad: float) -> bytes:
        hdg = round(math.degrees(hdg_rad) % 360.0 * 100.0) % 36000
        payload = _PACK_GLOBAL_POSITION_INT(
            ms, round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0), round(rel_alt_m * 1000.0),
            _i16(vel_ned[0] * 100.0), _i16(vel_ned[1] * 100.0), _i16(vel_ned[2] * 100.0), hdg)
        return self._frame(_GLOBAL_POSITION_INT.msg_id, payload)

    def gps_raw_int(self, t_us: int, geo: Vec3, vel_ned: Vec3) -> bytes:
        ground = math.hypot(vel_ned[0], vel_ned[1])
        cog = round(math.degrees(math.atan2(vel_ned[1], vel_ned[0])) % 360.0 * 100.0) % 36000 if ground > 0.2 \
            else 0xFFFF
        payload = _PACK_GPS_RAW_INT(
            t_us, round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0), GPS_EPH, GPS_EPV,
            min(0xFFFE, round(ground * 100.0)), cog, GPS_FIX_3D, GPS_SATELLITES, round(geo[2] * 1000.0), GPS_H_ACC_MM,
            GPS_V_ACC_MM, 100, 0, 0)
        return self._frame(_GPS_RAW_INT.msg_id, payload)

    def gps_raw_int_report(self, t_us: int, g: GpsReport) -> bytes:
        """GPS_RAW_INT of the plant's receiver (a ``plantlink.GpsReport`` of HIL_GPS): its fix type, satellites,
        position, eph/epv (cm; h_acc/v_acc the same in mm, unknown stays unknown), speed and course."""
        h_acc = 0 if g.eph == 0xFFFF else g.eph * 10
        v_acc = 0 if g.epv == 0xFFFF else g.epv * 10
        payload = _PACK_GPS_RAW_INT(
            t_us, g.lat, g.lon, g.alt, g.eph, g.epv, g.vel, g.cog, g.fix_type, g.satellites_visible, g.alt, h_acc,
            v_acc, 0, 0, 0)
        return self._frame(_GPS_RAW_INT.msg_id, payload)

    def gps_global_origin(self, t_us: int, origin: Vec3) -> bytes:
        payload = _GPS_GLOBAL_ORIGIN.pack_fields(round(origin[0] * 1e7), round(origin[1] * 1e7),
                                                 round(origin[2] * 1000.0), t_us)
        return self._frame(_GPS_GLOBAL_ORIGIN.msg_id, payload)

    def vfr_hud(self, vel_ned: Vec3, hdg_rad: float, throttle: float, alt_m: float) -> bytes:
        ground = math.hypot(vel_ned[0], vel_ned[1])
        payload = _PACK_VFR_HUD(ground, ground, alt_m, -vel_ned[2], round(math.degrees(hdg_rad)) % 360,
                                max(0, min(100, round(throttle * 100.0))))
        return self._frame(_VFR_HUD.msg_id, payload)

    def battery_status(self, *, voltage_v: float, current_a: float, used_mah: float, remaining: float,
                       n_cells: int, charge_state: int) -> bytes:
        cell_mv = min(0xFFFE, round(voltage_v / max(1, n_cells) * 1000.0))
        cells = [cell_mv if i < n_cells else 0xFFFF for i in range(10)]
        # current_battery is int16 cA: BAT_I_HOVER's 200 A at full thrust is ~800 A, beyond it (clamped, as
        # SYS_STATUS does); current_consumed int32 mAh.
        current_ca = max(-32768, min(32767, round(current_a * 100.0)))
        used = max(-2**31, min(2**31 - 1, round(used_mah)))
        payload = _BATTERY_STATUS.pack_fields(0, 1, 3, 0x7FFF, cells, current_ca, used, -1,
                                              round(remaining * 100.0), 0, charge_state, (0, 0, 0, 0), 0, 0)
        return self._frame(_BATTERY_STATUS.msg_id, payload)

    def message(self, name: str, fields: dict) -> bytes:
        """Any message by name and fields (the mission server's answers)."""
        layout = get_layout(name)
        return self._frame(layout.msg_id, layout.pack_fields(**fields))

    def estimator_status(self, t_us: int, valid: bool) -> bytes:
        payload = _PACK_ESTIMATOR_STATUS(t_us, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                         ESTIMATOR_FLAGS_GOOD if valid else 0)
        return self._frame(_ESTIMATOR_STATUS.msg_id, payload)

    def system_time(self, unix_us: int, ms: int) -> bytes:
        return self._frame(_SYSTEM_TIME.msg_id, _PACK_SYSTEM_TIME(unix_us, ms))

    def debug_vect(self, name: str, t_us: int, v: Vec3) -> bytes:
        return self._frame(_DEBUG_VECT.msg_id, _PACK_DEBUG_VECT(t_us, v[0], v[1], v[2], name.encode()[:10]))

    def timesync(self, tc1: int, ts1: int) -> bytes:
        return self._frame(_TIMESYNC.msg_id, _TIMESYNC.pack_fields(tc1, ts1))

    def ping(self, time_usec: int, seq: int, target_system: int, target_component: int) -> bytes:
        return self._frame(_PING.msg_id, _PING.pack_fields(time_usec, seq, target_system, target_component))

    def autopilot_version(self, capabilities: int, uid: int) -> bytes:
        payload = _AUTOPILOT_VERSION.pack_fields(capabilities, FLIGHT_SW_VERSION, 0, 0, 0, bytes(8), bytes(8),
                                                 bytes(8), 0, 0, uid, bytes(18))
        return self._frame(_AUTOPILOT_VERSION.msg_id, payload)
