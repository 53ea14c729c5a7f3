"""Outgoing MAVLink frames of the GCS links (and the plant-link HEARTBEAT), one :class:`Outbox` per link.

Encoded with ``mavlean.Encoder`` (byte-identical to pymavlink's ``common`` dialect, a few microseconds instead of
tens), one sequence counter per link as PX4 does. ATTITUDE and LOCAL_POSITION_NED go out as one datagram
holding both frames.
"""

from __future__ import annotations

from mavlean import Encoder, get_layout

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
_U32 = 0xFFFFFFFF
STATUSTEXT_MAX = 50

Vec3 = tuple[float, float, float]


def time_boot_ms(t_us: int) -> int:
    """Simulated microseconds -> MAVLink ``time_boot_ms`` (uint32, wraps after 49.7 days)."""
    return (t_us // 1000) & _U32


class Outbox:
    """Frames from (system_id, component 1) with this link's sequence counter."""

    __slots__ = ("_att_id", "_enc", "_frame", "_lpos_id", "_pack_att", "_pack_lpos")

    def __init__(self, system_id: int, component_id: int = MAV_COMP_ID_AUTOPILOT1) -> None:
        self._enc = Encoder(system_id, component_id)
        self._frame = self._enc.encode_payload
        self._pack_att = _ATTITUDE.pack_fields
        self._pack_lpos = _LOCAL_POSITION_NED.pack_fields
        self._att_id = _ATTITUDE.msg_id
        self._lpos_id = _LOCAL_POSITION_NED.msg_id

    @property
    def encoder(self) -> Encoder:
        return self._enc

    def heartbeat(self, *, base_mode: int, custom_mode: int, system_status: int,
                  mav_type: int = MAV_TYPE_QUADROTOR, autopilot: int = MAV_AUTOPILOT_PX4) -> bytes:
        payload = _HEARTBEAT.pack_fields(mav_type, autopilot, base_mode, custom_mode, system_status, MAVLINK_VERSION)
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
