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
import math
import struct
import time
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from fc.control.cascade import Setpoint
from sitl_common import frames

mavlink = mavutil.mavlink

PX4_MAIN_OFFBOARD = 6
PX4_MAIN_AUTO = 4
PX4_SUB_AUTO_LOITER = 3
# Position, velocity, acceleration and yaw used; yaw rate ignored (PX4's POSITION_TARGET_TYPEMASK bits).
MASK_PVA_YAW = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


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
        t = getattr(msg, "time_boot_ms", None)
        if t is not None and kind in ("ATTITUDE", "LOCAL_POSITION_NED", "NAMED_VALUE_INT"):
            self.time_boot_ms = max(self.time_boot_ms, int(t))
        if kind == "HEARTBEAT" and msg.get_srcComponent() == mavlink.MAV_COMP_ID_AUTOPILOT1:
            self.target_system = msg.get_srcSystem()
            self.target_component = msg.get_srcComponent()
        elif kind == "NAMED_VALUE_INT" and msg.name.rstrip("\x00") == "CASE_T0":
            self.case_t0_ms = int(msg.value)
        elif kind == "STATUSTEXT":
            self.statustext.append(msg.text.rstrip("\x00"))
        if self.on_message is not None:
            self.on_message(msg)

    def recv(self, timeout_s: float) -> Any | None:
        """One message (or None after ``timeout_s`` of silence); keeps the GCS heartbeat going."""
        self._heartbeat()
        msg = self.conn.recv_match(blocking=True, timeout=timeout_s)
        if msg is not None:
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
        for attempt in range(retries):
            self.conn.mav.command_long_send(self.target_system, self.target_component, command, attempt, *p)
            try:
                ack = self.wait_for(lambda m: m.get_type() == "COMMAND_ACK" and m.command == command,
                                    timeout_s=timeout_s / retries, what=f"COMMAND_ACK for {command}")
            except ClientError:
                continue
            return int(ack.result)
        raise ClientError(f"no COMMAND_ACK for command {command} after {retries} tries")

    def set_param_int(self, name: str, value: int, *, timeout_s: float = 5.0, retries: int = 3) -> None:
        """PARAM_SET of an INT32 parameter (bytewise, as PX4), resent until the echoed PARAM_VALUE has the value."""
        wire = struct.unpack("<f", struct.pack("<i", int(value)))[0]
        for _ in range(retries):
            self.conn.mav.param_set_send(self.target_system, self.target_component, name.encode(), wire,
                                         mavlink.MAV_PARAM_TYPE_INT32)
            try:
                self.wait_for(lambda m: m.get_type() == "PARAM_VALUE" and m.param_id == name
                              and struct.pack("<f", m.param_value) == struct.pack("<f", wire),
                              timeout_s=timeout_s / retries, what=f"PARAM_VALUE {name}")
            except ClientError:
                continue
            return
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
        sync = self.sync if sync is None else sync
        frozen_before = gc.get_freeze_count() > 0
        gc.freeze()
        try:
            if sync:
                self.set_param_int("SIM_OF_WAIT", 1)
            self._fly(trajectory, duration_s=duration_s, rate_hz=rate_hz, lead_s=lead_s, pre_arm_s=pre_arm_s,
                      timeout_s=timeout_s)
            if sync:
                self.set_param_int("SIM_OF_WAIT", 0)  # done: the vehicle waits for no more samples
        finally:
            if not frozen_before:  # the caller's own frozen objects stay frozen
                gc.unfreeze()

    def _fly(self, trajectory: Callable[[float], Setpoint], *, duration_s: float, rate_hz: float, lead_s: float,
             pre_arm_s: float, timeout_s: float) -> None:
        self.case_t0_ms = None
        # Only what this loop uses, at its own rate (as MAVSDK and QGC ask for their streams): at --speed max a
        # script that has to parse the onboard profile's 100 Hz ATTITUDE and LOCAL_POSITION_NED falls behind
        # the vehicle, and every setpoint it sends is late by its backlog.
        for message_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            self.set_message_rate(message_id, rate_hz)
        period_ms = 1000.0 / rate_hz
        lead_ms = round(lead_s * 1000.0)
        deadline = time.monotonic() + timeout_s
        start_ms = None
        next_ms = -math.inf
        while True:  # pre-arm stream of the trajectory's first sample
            msg = self.recv(0.5)
            if time.monotonic() > deadline:
                raise ClientError("timed out streaming pre-arm setpoints")
            if msg is None or msg.get_type() not in ("LOCAL_POSITION_NED", "ATTITUDE"):
                continue
            start_ms = self.time_boot_ms if start_ms is None else start_ms
            if self.time_boot_ms >= next_ms:
                next_ms = self.time_boot_ms + period_ms
                self.send_setpoint(trajectory(0.0), stamp_ms=self.time_boot_ms)
            if self.time_boot_ms - start_ms >= pre_arm_s * 1000.0:
                break
        self.set_offboard()
        self.send_setpoint(trajectory(0.0), stamp_ms=self.time_boot_ms)
        self.arm()
        self.wait_for(lambda m: self.case_t0_ms is not None, timeout_s=30.0, what="CASE_T0")
        assert self.case_t0_ms is not None
        sent_ms = float(self.time_boot_ms - self.case_t0_ms)  # case time (ms) of the last sample sent
        k = 0
        while k * period_ms <= sent_ms + lead_ms:  # catch up: every sample from the release to the lead
            self.send_setpoint(trajectory(k * period_ms * 1e-3), stamp_ms=self.case_t0_ms + round(k * period_ms))
            k += 1
        while True:
            if time.monotonic() > deadline:
                raise ClientError(f"timed out flying {duration_s} s of case time")
            msg = self.recv(1.0)
            if msg is None or msg.get_type() not in ("LOCAL_POSITION_NED", "ATTITUDE"):
                continue
            t_case = self.case_time_s()
            assert t_case is not None
            if t_case >= duration_s:
                return
            while k * period_ms <= t_case * 1000.0 + lead_ms:
                self.send_setpoint(trajectory(k * period_ms * 1e-3), stamp_ms=self.case_t0_ms + round(k * period_ms))
                k += 1
