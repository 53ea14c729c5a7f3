"""A small ground-control client over pymavlink's mavutil, used by the mission scripts and the tests.

It does what a script against a real PX4 does: listen on the offboard-API port, wait for the autopilot's
heartbeat, stream setpoints, switch to OFFBOARD, arm, fly a trajectory, and wait for conditions with timeouts.
Setpoints are given in the paper's frame (ENU) and converted to NED in ``sitl_common.frames``.

Case time: the flight controller announces the arm instant as ``NAMED_VALUE_INT "CASE_T0"`` (ms of
``time_boot_ms``); the client's case time is ``time_boot_ms - CASE_T0`` of the telemetry it receives, so a
trajectory is sampled on the vehicle's simulated clock, never on the wall clock.

Deterministic flights (``Vehicle(sync=True)`` or ``fly(..., sync=True)``): before streaming, the client sets the
vehicle's ``SIM_OF_WAIT`` to 1, so fc holds each tick until this script's samples cover it, and sets it back to 0
when its trajectory is done (the declaration that no more samples come). The plant trajectory then does not
depend on when the samples arrive, even if this process is stalled (docs/sitl.md).
"""

from __future__ import annotations

import gc
import importlib
import math
import socket
import struct
import time
from collections import deque
from collections.abc import Callable
from typing import Any, NamedTuple

from pymavlink import mavutil

from fc.control.samples import Setpoint
from gcs_scripts.station.receive import Receiver, lean_writer, time_boot_ms_of
from sitl_common import frames

mavlink = mavutil.mavlink

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LOITER = 3
PX4_SUB_AUTO_MISSION = 4
PX4_SUB_AUTO_RTL = 5
PX4_SUB_AUTO_LAND = 6
MISSION_STATE_COMPLETE = 5


class MissionItem(NamedTuple):
    """One mission item as MISSION_ITEM_INT carries it: ``lat``/``lon`` in degrees (NaN: here), ``alt`` in m
    (above home in the default frame GLOBAL_RELATIVE_ALT_INT, AMSL in GLOBAL_INT), ``params`` param1..4."""

    command: int
    lat: float = math.nan
    lon: float = math.nan
    alt: float = math.nan
    params: tuple[float, float, float, float] = (0.0, 0.0, 0.0, math.nan)
    frame: int = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def waypoint(lat: float, lon: float, alt: float, *, hold_s: float = 0.0, radius_m: float = 0.0,
             yaw_deg: float = math.nan) -> MissionItem:
    return MissionItem(mavlink.MAV_CMD_NAV_WAYPOINT, lat, lon, alt, (hold_s, radius_m, 0.0, yaw_deg))


def takeoff(alt: float) -> MissionItem:
    return MissionItem(mavlink.MAV_CMD_NAV_TAKEOFF, math.nan, math.nan, alt)


def return_to_launch() -> MissionItem:
    return MissionItem(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0.0, 0.0, 0.0, (0.0, 0.0, 0.0, 0.0),
                       mavlink.MAV_FRAME_MISSION)
# Position, velocity, acceleration and yaw used; yaw rate ignored (PX4's POSITION_TARGET_TYPEMASK bits).
MASK_PVA_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


#: The telemetry the client's clock (``time_boot_ms``) follows, and every type ``Vehicle._handle`` reads.
_CLOCK_TYPES = frozenset({"ATTITUDE", "LOCAL_POSITION_NED", "NAMED_VALUE_INT"})
_WATCHED = _CLOCK_TYPES | {"HEARTBEAT", "STATUSTEXT"}


#: The listening socket's receive buffer asked for (the kernel caps it at net.core.rmem_max).
RECEIVE_BUFFER_BYTES = 4 << 20


def warm_up() -> None:
    """Import the MAVLink 2 dialect module that mavutil switches to on a connection's first MAVLink 2 frame
    (``mavutil.set_dialect``: ~0.3 s), so that neither a first message nor a process forked after this waits for it."""
    importlib.import_module(f"pymavlink.dialects.v20.{mavutil.current_dialect}")


class ClientError(RuntimeError):
    """A condition was not met in time, or a command was refused."""


class Vehicle:
    """One autopilot seen through one UDP endpoint."""

    def __init__(self, url: str = "udpin:127.0.0.1:14540", *, source_system: int = 245,
                 source_component: int = 190, on_message: Callable[[Any], None] | None = None,
                 sync: bool = False) -> None:
        self.sync = sync  # fly() sets SIM_OF_WAIT around its stream (module docstring)
        self.conn = mavutil.mavlink_connection(url, source_system=source_system,
                                               source_component=source_component, robust_parsing=True)
        self.on_message = on_message
        self.target_system = 0
        self.target_component = 0
        self.case_t0_ms: int | None = None
        self.time_boot_ms = 0
        self.last: dict[str, Any] = {}
        self.statustext: list[str] = []
        self._last_gcs_heartbeat = -math.inf
        self.leg_time_s = 0.0  # how far the current (or last) fly() leg got, on the vehicle's clock
        # A listening UDP connection reads whole datagrams and decodes lazily (gcs_scripts.station.receive); any other
        # kind of connection goes through mavutil.recv_match.
        conn = self.conn
        lean = isinstance(conn, mavutil.mavudp) and conn.udp_server
        #: The lean receive path (None: mavutil.recv_match).
        self.receiver: Receiver | None = Receiver(conn) if lean else None
        if lean:  # its sends (setpoints, heartbeats) without mavudp.write's per-call bookkeeping
            conn.write = lean_writer(conn)
            # Room for the telemetry of a busy moment (up to net.core.rmem_max): a datagram dropped on a full
            # buffer may be the COMMAND_ACK or PARAM_VALUE a command waits for, which costs a resend timeout.
            conn.port.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, RECEIVE_BUFFER_BYTES)
        self._queue: deque[Any] = deque()  # messages of the datagrams read, not yet handed out
        self.pose_seen = False  # an ATTITUDE or LOCAL_POSITION_NED was handled (fly()'s loop resets it)

    @property
    def local_port(self) -> int:
        """The UDP port this client listens on (useful with ``udpin:127.0.0.1:0``)."""
        return int(self.conn.port.getsockname()[1])

    def close(self) -> None:
        self.conn.close()

    # -- receiving -------------------------------------------------------------------------------------------
    def _handle(self, msg: Any) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        self.last[kind] = msg
        if kind in _WATCHED:
            if kind in _CLOCK_TYPES:
                t = time_boot_ms_of(msg)  # read from the frame: nothing else of a streamed message is decoded
                if t is not None and t > self.time_boot_ms:
                    self.time_boot_ms = t
                if kind != "NAMED_VALUE_INT":
                    self.pose_seen = True
            if kind == "HEARTBEAT" and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
                self.target_system = msg.get_srcSystem()
                self.target_component = msg.get_srcComponent()
            elif kind == "NAMED_VALUE_INT" and msg.name.rstrip("\x00") == "CASE_T0":
                self.case_t0_ms = int(msg.value)
            elif kind == "STATUSTEXT":
                self.statustext.append(msg.text.rstrip("\x00"))
        if self.on_message is not None:
            self.on_message(msg)

    def recv_all(self, timeout_s: float) -> bool:
        """Handle the messages of the next datagram (with the lean path; else the next message) and any still
        queued; False after ``timeout_s`` of silence. fly()'s loop: its decisions follow the vehicle clock,
        which is the same for every message of one datagram."""
        queue = self._queue
        if not self._refill(timeout_s):
            return False
        handle = self._handle
        pop = queue.popleft
        while queue:
            handle(pop())
        return True

    def _refill(self, timeout_s: float) -> bool:
        """Keep the GCS heartbeat going; if nothing is queued, queue the next datagram's messages (the lean path)
        or the next message (mavutil's); False after ``timeout_s`` of silence."""
        self._heartbeat()
        queue = self._queue
        if queue:
            return True
        rx = self.receiver
        if rx is None:
            msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
            if msg is None:
                return False
            queue.append(msg)
            return True
        return rx.fill(queue, timeout_s)

    def recv(self, timeout_s: float) -> Any | None:
        """One message (or None after ``timeout_s`` of silence); keeps the GCS heartbeat going."""
        if not self._refill(timeout_s):
            return None
        msg = self._queue.popleft()
        self._handle(msg)
        return msg

    def wait_for(self, predicate: Callable[[Any], bool], *, timeout_s: float, what: str) -> Any:
        """Receive until ``predicate(msg)`` holds; ``ClientError`` naming ``what`` after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise ClientError(f"timed out after {timeout_s} s waiting for {what}")
            msg = self.recv(min(remaining, 0.5))
            if msg is not None and predicate(msg):
                return msg

    def wait_heartbeat(self, timeout_s: float = 30.0) -> Any:
        return self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.autopilot == mavlink.MAV_AUTOPILOT_PX4,
                             timeout_s=timeout_s, what="an autopilot HEARTBEAT")

    def _heartbeat(self) -> None:
        now = time.monotonic()
        if now - self._last_gcs_heartbeat >= 1.0:
            self._last_gcs_heartbeat = now
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)

    # -- commands --------------------------------------------------------------------------------------------
    def command(self, command: int, *params: float, timeout_s: float = 5.0, retries: int = 3) -> int:
        """COMMAND_LONG, resent until its COMMAND_ACK arrives; returns the MAV_RESULT."""
        p = [float(v) for v in params] + [0.0] * (7 - len(params))
        return self._until_ack(command, lambda attempt: self.conn.mav.command_long_send(
            self.target_system, self.target_component, command, attempt, *p), timeout_s=timeout_s, retries=retries)

    def _until_ack(self, command: int, send: Callable[[int], object], *, timeout_s: float, retries: int) -> int:
        """``send(attempt)`` until a COMMAND_ACK for ``command`` arrives; its MAV_RESULT."""
        ack = self._resend_until(send, lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                                 what=f"COMMAND_ACK for {command}", timeout_s=timeout_s, retries=retries)
        if ack is None:
            raise ClientError(f"no COMMAND_ACK for command {command} after {retries} tries")
        return int(ack.result)

    def _resend_until(self, send: Callable[[int], object], pred: Callable[[Any], bool], *, what: str,
                      timeout_s: float, retries: int) -> Any:
        """``send(attempt)``, then wait ``timeout_s / retries`` for a message matching ``pred``, ``retries``
        times; the matching message, or ``None``."""
        for attempt in range(retries):
            send(attempt)
            try:
                return self.wait_for(pred, timeout_s=timeout_s / retries, what=what)
            except ClientError:
                continue
        return None

    def set_param(self, name: str, value: float, *, timeout_s: float = 5.0) -> None:
        """PARAM_SET by the type the vehicle reports for ``name`` (PARAM_REQUEST_READ first); a refusal (the
        echo keeps the old value) raises ``ClientError`` with the vehicle's STATUSTEXT."""
        self.conn.mav.param_request_read_send(self.target_system, self.target_component, name.encode(), -1)
        pv = self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name, timeout_s=timeout_s,
                           what=f"PARAM_VALUE {name} (is it a parameter?)")
        try:
            if pv.param_type == mavlink.MAV_PARAM_TYPE_INT32:
                self.set_param_int(name, int(value), timeout_s=timeout_s)
            else:
                self.set_param_float(name, value, timeout_s=timeout_s)
        except ClientError:
            raise ClientError(f"{name} = {value} refused: {self.statustext[-1:]}") from None

    def set_param_float(self, name: str, value: float, *, timeout_s: float = 5.0, retries: int = 3) -> None:
        """PARAM_SET of a REAL32 parameter, resent until the echoed PARAM_VALUE has the value."""
        self._param_set(name, value, struct.pack("<f", float(value)), mavlink.MAV_PARAM_TYPE_REAL32,
                        timeout_s=timeout_s, retries=retries)

    def set_param_int(self, name: str, value: int, *, timeout_s: float = 5.0, retries: int = 3) -> None:
        """PARAM_SET of an INT32 parameter (bytewise, as PX4), resent until the echoed PARAM_VALUE has the value."""
        self._param_set(name, value, struct.pack("<i", int(value)), mavlink.MAV_PARAM_TYPE_INT32,
                        timeout_s=timeout_s, retries=retries)

    def _param_set(self, name: str, value: float, wire_bytes: bytes, param_type: int, *, timeout_s: float,
                   retries: int) -> None:
        """Send PARAM_SET with the 4 bytes ``wire_bytes`` until a PARAM_VALUE of ``name`` echoes them."""
        wire = struct.unpack("<f", wire_bytes)[0]
        echo = self._resend_until(
            lambda _attempt: self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(),
                                                          wire, param_type),
            lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name
            and struct.pack("<f", m.param_value) == wire_bytes,
            what=f"PARAM_VALUE {name}", timeout_s=timeout_s, retries=retries)
        if echo is None:
            raise ClientError(f"PARAM_SET {name} = {value}: no matching PARAM_VALUE after {retries} tries")

    def arm(self) -> None:
        result = self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise ClientError(f"arming refused (MAV_RESULT {result}): {self.statustext[-3:]}")

    def disarm(self) -> None:
        self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)

    def set_mode(self, main_mode: int, sub_mode: int = 0) -> int:
        return self.command(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                            main_mode, sub_mode)

    def _mode_of(self, msg: Any) -> tuple[int, int]:
        return (msg.custom_mode >> 16) & 0xFF, (msg.custom_mode >> 24) & 0xFF

    def _hb_is(self, main: int, sub: int) -> Callable[[Any], bool]:
        return lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1 and self._mode_of(m) == (main, sub)

    def _refused(self, what: str, result: int) -> ClientError:
        return ClientError(f"{what} refused (MAV_RESULT {result}): {self.statustext[-3:]}")

    # -- missions (the mission protocol, as against PX4) -------------------------------------------------------
    def upload_mission(self, items: list[MissionItem], *, timeout_s: float = 10.0) -> None:
        """MISSION_COUNT, then each MISSION_ITEM_INT the vehicle asks for, until its MISSION_ACK (a refusal
        raises ``ClientError`` naming the MAV_MISSION_RESULT)."""
        mav = self.conn.mav
        ts, tc = self.target_system, self.target_component
        mav.mission_count_send(ts, tc, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        deadline = time.monotonic() + timeout_s
        while True:
            left = deadline - time.monotonic()
            if left <= 0:
                raise ClientError(f"mission upload timed out after {timeout_s} s")
            msg = self.wait_for(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"),
                                timeout_s=left, what="the vehicle's mission requests")
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise ClientError(f"mission refused (MAV_MISSION_RESULT {msg.type}): {self.statustext[-2:]}")
                return
            seq = int(msg.seq)
            if not 0 <= seq < len(items):
                raise ClientError(f"the vehicle asked for item {seq} of {len(items)}")
            it = items[seq]
            glob = it.frame != mavlink.MAV_FRAME_MISSION
            x = (round(it.lat * 1e7) if glob and math.isfinite(it.lat) else 0x7FFFFFFF if glob else 0)
            y = (round(it.lon * 1e7) if glob and math.isfinite(it.lon) else 0x7FFFFFFF if glob else 0)
            if glob and not math.isfinite(it.lat):
                x = y = 0  # "here" (PX4 reads 0, 0 of a takeoff/land as the current position)
            mav.mission_item_int_send(ts, tc, seq, it.frame, it.command, 0, 1, *it.params, x, y, it.alt,
                                      mavlink.MAV_MISSION_TYPE_MISSION)

    def start_mission(self, *, timeout_s: float = 10.0) -> None:
        """Arm if not armed, then AUTO.MISSION (DO_SET_MODE); waits for the mode in the HEARTBEAT."""
        if not self.armed:
            self.arm()
        result = self.set_mode(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self._refused("AUTO.MISSION", result)
        self.wait_for(self._hb_is(PX4_MAIN_AUTO, PX4_SUB_AUTO_MISSION), timeout_s=timeout_s, what="AUTO.MISSION")

    def wait_mission_done(self, *, timeout_s: float = 120.0) -> list[int]:
        """Until MISSION_CURRENT says complete (or the vehicle disarmed after the mission's landing); returns
        the MISSION_ITEM_REACHED sequence numbers seen."""
        reached: list[int] = []

        def done(m: Any) -> bool:
            if m.get_type() == "MISSION_ITEM_REACHED":
                reached.append(int(m.seq))
            return m.get_type() == "MISSION_CURRENT" and m.mission_state == MISSION_STATE_COMPLETE

        self.wait_for(done, timeout_s=timeout_s, what="the mission's end (MISSION_CURRENT complete)")
        return reached

    @property
    def armed(self) -> bool:
        hb = self.last.get("HEARTBEAT")
        return hb is not None and bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)

    def goto(self, *, lat: float | None = None, lon: float | None = None, alt_amsl: float | None = None,
             enu: tuple[float, float, float] | None = None, tolerance_m: float = 0.3,
             timeout_s: float = 60.0) -> None:
        """DO_REPOSITION (geodetic: lat/lon deg, alt m AMSL; or ``enu`` in the local frame, converted with the
        vehicle's GPS_GLOBAL_ORIGIN), then wait until the vehicle is within ``tolerance_m`` of it."""
        if enu is not None:
            import pymap3d
            origin = self.wait_for(lambda m: m.get_type() == "GPS_GLOBAL_ORIGIN", timeout_s=10.0,
                                   what="GPS_GLOBAL_ORIGIN") if "GPS_GLOBAL_ORIGIN" not in self.last \
                else self.last["GPS_GLOBAL_ORIGIN"]
            lat, lon, alt_amsl = pymap3d.enu2geodetic(enu[0], enu[1], enu[2], origin.latitude * 1e-7,
                                                      origin.longitude * 1e-7, origin.altitude * 1e-3)
        if lat is None or lon is None or alt_amsl is None:
            raise ValueError("goto: give lat, lon and alt_amsl, or enu")
        result = self.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, -1.0,
                                  mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, math.nan,
                                  round(float(lat) * 1e7), round(float(lon) * 1e7), float(alt_amsl))
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self._refused("goto", result)
        import pymap3d

        def near(m: Any) -> bool:
            if m.get_type() != "GLOBAL_POSITION_INT":
                return False
            e, n, u = pymap3d.geodetic2enu(m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3, lat, lon, alt_amsl)
            return math.sqrt(e * e + n * n + u * u) <= tolerance_m

        self.wait_for(near, timeout_s=timeout_s, what=f"the goto target within {tolerance_m} m")

    def rtl(self, *, wait_disarmed: bool = True, timeout_s: float = 120.0) -> None:
        """NAV_RETURN_TO_LAUNCH; waits for AUTO.RTL, then (``wait_disarmed``) for the landing's disarm."""
        result = self.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self._refused("return to launch", result)
        self.wait_for(self._hb_is(PX4_MAIN_AUTO, PX4_SUB_AUTO_RTL), timeout_s=10.0, what="AUTO.RTL")
        if wait_disarmed:
            self.wait_disarmed(timeout_s=timeout_s)

    def land(self, *, wait_disarmed: bool = True, timeout_s: float = 120.0) -> None:
        result = self.command(mavlink.MAV_CMD_NAV_LAND)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise self._refused("land", result)
        if wait_disarmed:
            self.wait_disarmed(timeout_s=timeout_s)

    def wait_disarmed(self, *, timeout_s: float = 120.0) -> None:
        self.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.get_srcComponent() == 1
                      and not m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED, timeout_s=timeout_s, what="disarmed")

    def command_int(self, command: int, frame: int, *params: float, timeout_s: float = 5.0, retries: int = 3) -> int:
        """COMMAND_INT (param1..4, x, y as int, z), resent until its COMMAND_ACK; returns the MAV_RESULT."""
        p1, p2, p3, p4, x, y, z = params
        return self._until_ack(command, lambda _attempt: self.conn.mav.command_int_send(
            self.target_system, self.target_component, frame, command, 0, 0, p1, p2, p3, p4, int(x), int(y), z),
            timeout_s=timeout_s, retries=retries)

    def set_message_rate(self, message_id: int, rate_hz: float) -> int:
        """MAV_CMD_SET_MESSAGE_INTERVAL on this link (0 Hz: stop the stream); returns the MAV_RESULT."""
        interval_us = -1.0 if rate_hz <= 0 else 1e6 / rate_hz
        return self.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, message_id, interval_us)

    def set_offboard(self) -> None:
        result = self.set_mode(PX4_MAIN_OFFBOARD)
        if result != mavlink.MAV_RESULT_ACCEPTED:
            raise ClientError(f"OFFBOARD refused (MAV_RESULT {result}): {self.statustext[-3:]}")

    # -- setpoints -------------------------------------------------------------------------------------------
    def send_setpoint(self, sp: Setpoint, *, stamp_ms: int) -> None:
        """SET_POSITION_TARGET_LOCAL_NED from a paper-frame (ENU) setpoint, stamped in the vehicle's time."""
        n, e, d = frames.enu_to_ned(sp.pos)
        vn, ve, vd = frames.enu_to_ned(sp.vel)
        an, ae, ad = frames.enu_to_ned(sp.acc)
        self.conn.mav.set_position_target_local_ned_send(
            stamp_ms & 0xFFFFFFFF, self.target_system, self.target_component, mavlink.MAV_FRAME_LOCAL_NED,
            MASK_PVA_YAW, n, e, d, vn, ve, vd, an, ae, ad, frames.yaw_enu_to_ned(sp.yaw_rad), 0.0,
        )

    def case_time_s(self) -> float | None:
        """Seconds since the vehicle was released (None before arming)."""
        if self.case_t0_ms is None:
            return None
        return (self.time_boot_ms - self.case_t0_ms) * 1e-3

    def fly(self, trajectory: Callable[[float], Setpoint], *, duration_s: float, rate_hz: float = 50.0,
            lead_s: float = 2.0, pre_arm_s: float = 0.3, timeout_s: float = 600.0, sync: bool | None = None) -> None:
        """Stream ``trajectory(t_case)`` from before arming to ``duration_s`` of case time, as PX4 wants it:
        setpoints first, then OFFBOARD, then arm. Setpoints are sent on the vehicle's simulated clock at
        ``rate_hz`` (each telemetry message advances it). It first asks this link for LOCAL_POSITION_NED and
        ATTITUDE at ``rate_hz`` (MAV_CMD_SET_MESSAGE_INTERVAL); they stay at that rate afterwards.

        Each sample is sent ``lead_s`` ahead of the vehicle's clock, stamped with the time it is for: fc queues
        samples stamped in the future and flies, at each tick, the one stamped nearest to it, propagated with its
        velocity and acceleration over at most half a streaming period. So this script's own latency (up to
        ``lead_s`` of simulated time) does not change what the vehicle flies. On arming the samples for the
        first ``lead_s`` go out at once. At ``--speed max`` (20x and more) 2 s of simulated time are ~90 ms of
        this script's wall time: the margin for being stalled (measured: with 0.5 s, one 30 ms stall of this
        process took the helix's RMS error from 0.016 to 0.23 m). For the same reason the cyclic garbage
        collector leaves the objects that existed before the flight alone while it streams (``gc.freeze``): in a
        big process (a pytest session) one full collection took 87 ms.
        """
        from gcs_scripts.station.stream import fly_leg  # (it imports this module)

        sync = self.sync if sync is None else sync
        frozen_before = gc.get_freeze_count() > 0
        gc.freeze()
        try:
            if sync:
                self.set_param_int("SIM_OF_WAIT", 1)
            fly_leg(self, trajectory, duration_s=duration_s, rate_hz=rate_hz, lead_s=lead_s, pre_arm_s=pre_arm_s,
                    timeout_s=timeout_s)
            if sync:
                self.set_param_int("SIM_OF_WAIT", 0)  # done: the vehicle waits for no more samples
        finally:
            if not frozen_before:  # the caller's own frozen objects stay frozen
                gc.unfreeze()
