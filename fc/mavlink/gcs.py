"""A GCS link (the GCS port and the API port): receive, validate and decode requests; send telemetry and answers.

Incoming datagrams go through ``mavlean.Parser`` (never raises, CRC-checked, counts bad bytes); of the frames
this controller handles, HEARTBEAT and SET_POSITION_TARGET_LOCAL_NED (the steady stream of an offboard script)
are decoded by the parser itself, the others by pymavlink (``MAVLink.decode``). What comes out of :meth:`GcsLink.read`
is a list of requests addressed to us (target system 0 or ours, target component 0 or ours); everything else
is counted and dropped. A sender of a valid frame becomes a destination of the link.
"""

from __future__ import annotations

from operator import attrgetter
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as mavlink

from fc.setpoint import LOCAL_NED_FIELDS
from mavlean import Parser

from .link import RECV_BYTES, Address, UdpLink
from .log_download import LOG_IDS, LogRequest
from .signing import GOOD, UNSIGNED, UNSIGNED_OK, LinkSigning
from .telemetry import MAV_COMP_ID_AUTOPILOT1, Outbox

MSG_ID_SET_MODE = mavlink.MAVLINK_MSG_ID_SET_MODE
MSG_ID_COMMAND_INT = mavlink.MAVLINK_MSG_ID_COMMAND_INT
MSG_ID_COMMAND_LONG = mavlink.MAVLINK_MSG_ID_COMMAND_LONG
MSG_ID_SET_POSITION_TARGET_LOCAL_NED = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED
HANDLED_IDS = frozenset(
    {MSG_ID_SET_MODE, MSG_ID_COMMAND_INT, MSG_ID_COMMAND_LONG, MSG_ID_SET_POSITION_TARGET_LOCAL_NED}
)
# The parameter protocol and MAVLink FTP (answered by fc.params).
MSG_ID_PARAM_REQUEST_READ = mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_READ
MSG_ID_PARAM_REQUEST_LIST = mavlink.MAVLINK_MSG_ID_PARAM_REQUEST_LIST
MSG_ID_PARAM_SET = mavlink.MAVLINK_MSG_ID_PARAM_SET
MSG_ID_FILE_TRANSFER_PROTOCOL = mavlink.MAVLINK_MSG_ID_FILE_TRANSFER_PROTOCOL
PARAM_IDS = frozenset({MSG_ID_PARAM_REQUEST_READ, MSG_ID_PARAM_REQUEST_LIST, MSG_ID_PARAM_SET})
HANDLED_IDS = HANDLED_IDS | PARAM_IDS | {MSG_ID_FILE_TRANSFER_PROTOCOL}
# Link liveness, attitude setpoints, time synchronisation; REQUEST_DATA_STREAM is tolerated (no answer).
MSG_ID_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_SET_ATTITUDE_TARGET = mavlink.MAVLINK_MSG_ID_SET_ATTITUDE_TARGET
MSG_ID_TIMESYNC = mavlink.MAVLINK_MSG_ID_TIMESYNC
MSG_ID_PING = mavlink.MAVLINK_MSG_ID_PING
MSG_ID_REQUEST_DATA_STREAM = mavlink.MAVLINK_MSG_ID_REQUEST_DATA_STREAM
HANDLED_IDS = HANDLED_IDS | {MSG_ID_HEARTBEAT, MSG_ID_SET_ATTITUDE_TARGET, MSG_ID_TIMESYNC, MSG_ID_PING}
# MAVLink 2 signing (fc.mavlink.signing).
MSG_ID_SETUP_SIGNING = mavlink.MAVLINK_MSG_ID_SETUP_SIGNING
HANDLED_IDS = HANDLED_IDS | {MSG_ID_SETUP_SIGNING}
# The mission protocol (answered by fc.mission) and geodetic position targets.
MISSION_IDS = frozenset({mavlink.MAVLINK_MSG_ID_MISSION_COUNT, mavlink.MAVLINK_MSG_ID_MISSION_ITEM_INT,
                         mavlink.MAVLINK_MSG_ID_MISSION_ITEM, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_LIST,
                         mavlink.MAVLINK_MSG_ID_MISSION_REQUEST_INT, mavlink.MAVLINK_MSG_ID_MISSION_REQUEST,
                         mavlink.MAVLINK_MSG_ID_MISSION_ACK, mavlink.MAVLINK_MSG_ID_MISSION_CLEAR_ALL,
                         mavlink.MAVLINK_MSG_ID_MISSION_SET_CURRENT})
MSG_ID_SET_POSITION_TARGET_GLOBAL_INT = mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_GLOBAL_INT
HANDLED_IDS = HANDLED_IDS | MISSION_IDS | {MSG_ID_SET_POSITION_TARGET_GLOBAL_INT}
# Log download (answered by fc.mavlink.log_download).
HANDLED_IDS = HANDLED_IDS | LOG_IDS

#: The SET_POSITION_TARGET_LOCAL_NED fields a setpoint is made of (``fc.setpoint.sample_from_local_ned``).
POSITION_TARGET_FIELDS = LOCAL_NED_FIELDS
_POSITION_TARGET_VALUES = attrgetter(*POSITION_TARGET_FIELDS)


class Command(NamedTuple):
    """COMMAND_LONG (params 1..7) or COMMAND_INT (params 1..4, x, y, z)."""

    command: int
    params: tuple[float, ...]
    src_system: int
    src_component: int
    addr: Address
    frame: int = -1  # COMMAND_INT's frame (x, y are degrees * 1e7 in its global frames); -1: COMMAND_LONG


class MissionRequest(NamedTuple):
    """A mission-protocol message (``msg``: the decoded record) for fc.mission."""

    msg_id: int
    msg: Any
    src_system: int
    src_component: int
    addr: Address


class GlobalTarget(NamedTuple):
    """SET_POSITION_TARGET_GLOBAL_INT (the decoded record)."""

    msg: Any
    src_system: int
    addr: Address


class ModeRequest(NamedTuple):
    """SET_MODE (answered like DO_SET_MODE, as PX4 does)."""

    base_mode: int
    custom_mode: int
    src_system: int
    src_component: int
    addr: Address


class PositionTarget(NamedTuple):
    """SET_POSITION_TARGET_LOCAL_NED; ``values``: its fields in :data:`POSITION_TARGET_FIELDS` order."""

    values: tuple[Any, ...]
    src_system: int
    addr: Address


class ParamRequest(NamedTuple):
    """PARAM_REQUEST_LIST, PARAM_REQUEST_READ (``param_index`` -1: by name) or PARAM_SET (``msg_id`` says which)."""

    msg_id: int
    param_id: str
    param_index: int
    param_value: float
    param_type: int
    src_system: int
    src_component: int
    addr: Address


class FtpRequest(NamedTuple):
    """FILE_TRANSFER_PROTOCOL: the 251-byte FTP payload."""

    payload: bytes
    src_system: int
    src_component: int
    addr: Address


class PeerHeartbeat(NamedTuple):
    """A HEARTBEAT from a peer (a GCS has ``mav_type`` MAV_TYPE_GCS)."""

    mav_type: int
    src_system: int
    src_component: int
    addr: Address


class AttitudeTargetRequest(NamedTuple):
    """SET_ATTITUDE_TARGET: ``q`` (w, x, y, z; body FRD in NED), normalised ``thrust``, ``type_mask``."""

    type_mask: int
    q: tuple[float, float, float, float]
    thrust: float
    src_system: int
    addr: Address


class TimeRequest(NamedTuple):
    """TIMESYNC (``a`` = tc1, ``b`` = ts1) or PING (``a`` = time_usec, ``b`` = seq; ``target_*`` as sent)."""

    msg_id: int
    a: int
    b: int
    target_system: int
    target_component: int
    src_system: int
    src_component: int
    addr: Address


class SetupSigning(NamedTuple):
    """SETUP_SIGNING for us. ``verified``: it passed the link's signature check (always, on an unsigned link);
    a SETUP_SIGNING that did not is still handed on (and nothing else of its frame), so it can be refused
    with a STATUSTEXT."""

    secret_key: bytes
    initial_timestamp: int
    verified: bool
    src_system: int
    src_component: int
    addr: Address


Request = Command | ModeRequest | PositionTarget
Request = Request | ParamRequest | FtpRequest
Request = Request | PeerHeartbeat | AttitudeTargetRequest | TimeRequest | SetupSigning
Request = Request | MissionRequest | GlobalTarget | LogRequest


class GcsLink:
    """One MAVLink link to ground stations / APIs, with its own sequence counter and counters."""

    def __init__(self, name: str, bind: Address, remote: Address | None, system_id: int,
                 signing: LinkSigning | None = None) -> None:
        self.name = name
        self.udp = UdpLink(name, bind, remote)
        self.outbox = Outbox(system_id)
        self.system_id = system_id
        # The two frames a streaming offboard script sends all the time are decoded by mavlean (the same record
        # fields and values as pymavlink's, tested), the rest by pymavlink.
        self._parser = Parser(hot_ids=(MSG_ID_HEARTBEAT, MSG_ID_SET_POSITION_TARGET_LOCAL_NED))
        self._mav = mavlink.MAVLink(None, system_id, MAV_COMP_ID_AUTOPILOT1)
        self._mav.robust_parsing = True
        self.datagrams = 0
        self.frames = 0
        self.malformed = 0  # datagrams with bytes that are not valid frames, frames pymavlink cannot decode
        self.not_for_us = 0  # requests for another system or component
        # Valid frames of messages this controller does not handle, REQUEST_DATA_STREAM among them (MAVLink 1
        # stream control, which PX4 ignores too: tolerated, no answer).
        self.ignored = 0
        self.signing: LinkSigning | None = None
        self.set_signing(signing)

    def set_signing(self, signing: LinkSigning | None) -> None:
        """Sign what this link sends and accept only what is signed (None: neither). Counters carry over."""
        self.signing = signing
        self.outbox.encoder.signer = None if signing is None else signing.sign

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
        if self.udp.silent:  # a failed link (injected): what arrives is lost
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
        signing = self.signing
        out: list[Request] = []
        accepted = False
        for frame in frames:
            if signing is not None:  # verified before anything is decoded for the commander
                verdict = signing.check(frame.raw, frame.sysid, frame.compid)
                if verdict != GOOD and not (verdict == UNSIGNED and frame.msg_id in UNSIGNED_OK):
                    if verdict == UNSIGNED:
                        signing.unsigned += 1
                    if frame.msg_id == MSG_ID_SETUP_SIGNING:
                        out.append(SetupSigning(b"", 0, False, frame.sysid, frame.compid, addr))
                    continue
            accepted = True
            if frame.msg_id not in HANDLED_IDS:
                self.ignored += 1
                continue
            try:
                msg = frame.fields if frame.fields is not None else self._mav.decode(bytearray(frame.raw))
                req = self._request(frame.msg_id, msg, frame.sysid, frame.compid, addr)
            except Exception:  # a peer's bytes must never take the process down
                self.malformed += 1
                continue
            if req is None:
                self.not_for_us += 1
            else:
                out.append(req)
        if accepted:  # only a peer that sent something acceptable gets the link's telemetry
            self.udp.add_peer(addr)
        return out

    def _request(self, msg_id: int, msg: Any, sysid: int, compid: int, addr: Address) -> Request | None:
        if msg_id == MSG_ID_SET_POSITION_TARGET_LOCAL_NED:  # first: an OFFBOARD stream sends it at 50 Hz
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return PositionTarget(_POSITION_TARGET_VALUES(msg), sysid, addr)
        if msg_id in PARAM_IDS or msg_id == MSG_ID_FILE_TRANSFER_PROTOCOL:
            return self._param_request(msg_id, msg, sysid, compid, addr)
        if msg_id == MSG_ID_HEARTBEAT:
            return PeerHeartbeat(int(msg.type), sysid, compid, addr)
        if msg_id == MSG_ID_SET_ATTITUDE_TARGET:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            q = (float(msg.q[0]), float(msg.q[1]), float(msg.q[2]), float(msg.q[3]))
            return AttitudeTargetRequest(int(msg.type_mask), q, float(msg.thrust), sysid, addr)
        if msg_id == MSG_ID_TIMESYNC:
            return TimeRequest(msg_id, int(msg.tc1), int(msg.ts1), 0, 0, sysid, compid, addr)
        if msg_id == MSG_ID_PING:
            return TimeRequest(msg_id, int(msg.time_usec), int(msg.seq), int(msg.target_system),
                               int(msg.target_component), sysid, compid, addr)
        if msg_id == MSG_ID_COMMAND_LONG:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            params = (msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7)
            return Command(int(msg.command), params, sysid, compid, addr)
        if msg_id == MSG_ID_COMMAND_INT:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            params = (msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z)
            return Command(int(msg.command), params, sysid, compid, addr, int(msg.frame))
        if msg_id in MISSION_IDS:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return MissionRequest(msg_id, msg, sysid, compid, addr)
        if msg_id == MSG_ID_SET_POSITION_TARGET_GLOBAL_INT:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return GlobalTarget(msg, sysid, addr)
        if msg_id in LOG_IDS:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return LogRequest(msg_id, msg, sysid, compid, addr)
        if msg_id == MSG_ID_SET_MODE:
            if not self._for_us(msg.target_system, None):
                return None
            return ModeRequest(int(msg.base_mode), int(msg.custom_mode), sysid, compid, addr)
        if msg_id == MSG_ID_SETUP_SIGNING:
            if not self._for_us(msg.target_system, msg.target_component):
                return None
            return SetupSigning(bytes(msg.secret_key), int(msg.initial_timestamp), True, sysid, compid, addr)
        return None

    def counters(self) -> dict[str, int]:
        """What this link received and dropped (the parser's counts included)."""
        p = self._parser
        return {
            "datagrams": self.datagrams, "frames": self.frames, "malformed": self.malformed,
            "bad_crc": p.bad_crc, "truncated": p.truncated, "unknown_id": p.unknown_id, "bad_flags": p.bad_flags,
            "garbage_bytes": p.garbage_bytes, "ignored": self.ignored, "not_for_us": self.not_for_us,
            **(self.signing.counters() if self.signing is not None else {}),
        }

    def _param_request(self, msg_id: int, msg: Any, sysid: int, compid: int,
                       addr: Address) -> ParamRequest | FtpRequest | None:
        if not self._for_us(msg.target_system, msg.target_component):
            return None
        if msg_id == MSG_ID_FILE_TRANSFER_PROTOCOL:
            return FtpRequest(bytes(msg.payload), sysid, compid, addr)
        name = getattr(msg, "param_id", "")
        index = int(getattr(msg, "param_index", -1))
        value = float(getattr(msg, "param_value", 0.0))
        ptype = int(getattr(msg, "param_type", 0))
        return ParamRequest(msg_id, name, index, value, ptype, sysid, compid, addr)

    def close(self) -> None:
        self.udp.close()
