"""A GCS link (the GCS port and the API port): receive, validate and decode requests; send telemetry and answers.

Incoming datagrams go through ``mavlean.Parser`` (never raises, CRC-checked, counts bad bytes) and the frames
this controller handles are decoded by pymavlink (``MAVLink.decode``). What comes out of :meth:`GcsLink.read`
is a list of requests addressed to us (target system 0 or ours, target component 0 or ours); everything else
is counted and dropped. A sender of a valid frame becomes a destination of the link.
"""

from __future__ import annotations

from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from mavlean import Parser

from .link import RECV_BYTES, Address, UdpLink
from .telemetry import MAV_COMP_ID_AUTOPILOT1, Outbox

MSG_ID_SET_MODE = mavlink.MAVLINK_MSG_ID_SET_MODE
MSG_ID_COMMAND_INT = mavlink.MAVLINK_MSG_ID_COMMAND_INT
MSG_ID_COMMAND_LONG = mavlink.MAVLINK_MSG_ID_COMMAND_LONG
MSG_ID_SET_POSITION_TARGET_LOCAL_NED = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
HANDLED_IDS = frozenset(
    {MSG_ID_SET_MODE, MSG_ID_COMMAND_INT, MSG_ID_COMMAND_LONG, MSG_ID_SET_POSITION_TARGET_LOCAL_NED}
)

#: The SET_POSITION_TARGET_LOCAL_NED fields a setpoint is made of (``fc.setpoint.sample_from_local_ned``).
POSITION_TARGET_FIELDS = ("coordinate_frame", "type_mask", "time_boot_ms", "x", "y", "z", "vx", "vy", "vz",
                          "afx", "afy", "afz", "yaw", "yaw_rate")


class Command(NamedTuple):
    """COMMAND_LONG (params 1..7) or COMMAND_INT (params 1..4, x, y, z)."""

    command: int
    params: tuple[float, ...]
    src_system: int
    src_component: int
    addr: Address


class ModeRequest(NamedTuple):
    """SET_MODE (answered like DO_SET_MODE, as PX4 does)."""

    base_mode: int
    custom_mode: int
    src_system: int
    src_component: int
    addr: Address


class PositionTarget(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED; ``fields`` by name (:data:`POSITION_TARGET_FIELDS`)."""

    fields: dict[str, Any]
    src_system: int
    addr: Address


Request = Command | ModeRequest | PositionTarget


class GcsLink:
    """One MAVLink link to ground stations / APIs, with its own sequence counter and counters."""

    def __init__(self, name: str, bind: Address, remote: Address | None, system_id: int) -> None:
        self.name = name
        self.udp = UdpLink(name, bind, remote)
        self.outbox = Outbox(system_id)
        self.system_id = system_id
        self._parser = Parser(hot_ids=())
        self._mav = mavlink.MAVLink(None, system_id, MAV_COMP_ID_AUTOPILOT1)
        self._mav.robust_parsing = True
        self.datagrams = 0
        self.frames = 0
        self.malformed = 0  # datagrams with bytes that are not valid frames, frames pymavlink cannot decode
        self.not_for_us = 0  # requests for another system or component

    def send(self, data: bytes) -> None:
        self.udp.send(data)

    def _for_us(self, target_system: int, target_component: int | None) -> bool:
        if target_system not in (0, self.system_id):
            return False
        return target_component is None or target_component in (0, MAV_COMP_ID_AUTOPILOT1)

    def read(self) -> list[Request]:
        """Receive one datagram (the socket is readable) and return the requests in it."""
        try:
            data, addr = self.udp.sock.recvfrom(RECV_BYTES)
        except OSError:
            return []
        self.datagrams += 1
        parser = self._parser
        garbage = parser.garbage_bytes
        frames = parser.feed(data)
        if parser.garbage_bytes != garbage:
            self.malformed += 1
        if not frames:
            return []
        self.frames += len(frames)
        self.udp.add_peer(addr)
        out: list[Request] = []
        for frame in frames:
            if frame.msg_id not in HANDLED_IDS:
                continue
            try:
                msg = self._mav.decode(bytearray(frame.raw))
                req = self._request(frame.msg_id, msg, frame.sysid, frame.compid, addr)
            except Exception:  # a peer's bytes must never take the process down
                self.malformed += 1
                continue
            if req is None:
                self.not_for_us += 1
            else:
                out.append(req)
        return out

    def _request(self, msg_id: int, msg: Any, sysid: int, compid: int, addr: Address) -> Request | None:
        if msg_id == MSG_ID_COMMAND_LONG:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            return Command(int(msg.command), params, sysid, compid, addr)
        if msg_id == MSG_ID_COMMAND_INT:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            return Command(int(msg.command), params, sysid, compid, addr)
        if msg_id == MSG_ID_SET_POSITION_TARGET_LOCAL_NED:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return PositionTarget({k: getattr(msg, k) for k in POSITION_TARGET_FIELDS}, sysid, addr)
        if msg_id == MSG_ID_SET_MODE:
            if not self._for_us(msg.target_system, None):
                return None
            return ModeRequest(int(msg.base_mode), int(msg.custom_mode), sysid, compid, addr)
        return None

    def close(self) -> None:
        self.udp.close()
