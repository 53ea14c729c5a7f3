"""Streaming a trajectory to the vehicle as OFFBOARD setpoints on its simulated clock: one leg of
``gcs_scripts.station.client.Vehicle.fly`` (its docstring: the lead, the pre-arm stream, chained legs)."""

from __future__ import annotations

import math
import time
from collections.abc import Callable

from fc.control.samples import Setpoint
from gcs_scripts.station.client import PX4_MAIN_OFFBOARD, ClientError, Vehicle, mavlink
from sitl_common.startup import mark


def offboard_now(v: Vehicle) -> bool:
    """The vehicle is armed and in OFFBOARD (its last HEARTBEAT)."""
    hb = v.last.get("HEARTBEAT")
    return hb is not None and v.armed and (hb.custom_mode >> 16) & 0xFF == PX4_MAIN_OFFBOARD


def fly_leg(v: Vehicle, trajectory: Callable[[float], Setpoint], *, duration_s: float, rate_hz: float,
            lead_s: float, pre_arm_s: float, timeout_s: float) -> None:
    """One leg. Disarmed: the first leg (stream, OFFBOARD, arm; its t = 0 is the arming, CASE_T0). Armed: a
    chained leg, flown on from wherever the vehicle is, its t = 0 the moment it starts (no re-arming; OFFBOARD
    again first if the vehicle is in another mode)."""
    chained = v.armed
    if not chained:
        v.case_t0_ms = None
    # Only what this loop uses, at its own rate (as MAVSDK and QGC ask for their streams): at --speed max a
    # script that has to parse the onboard profile's 100 Hz ATTITUDE and LOCAL_POSITION_NED falls behind
    # the vehicle, and every setpoint it sends is late by its backlog.
    for message_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
        v.set_message_rate(message_id, rate_hz)
    period_ms = 1000.0 / rate_hz
    lead_ms = round(lead_s * 1000.0)
    deadline = time.monotonic() + timeout_s
    start_ms = None
    next_ms = -math.inf
    while not offboard_now(v):  # pre-OFFBOARD stream of the trajectory's first sample
        msg = v.recv(0.5)
        if time.monotonic() > deadline:
            raise ClientError("timed out streaming pre-arm setpoints")
        if msg is None or msg.get_type() not in ("LOCAL_POSITION_NED", "ATTITUDE"):
            continue
        start_ms = v.time_boot_ms if start_ms is None else start_ms
        if v.time_boot_ms >= next_ms:
            next_ms = v.time_boot_ms + period_ms
            v.send_setpoint(trajectory(0.0), stamp_ms=v.time_boot_ms)
        if v.time_boot_ms - start_ms >= pre_arm_s * 1000.0:
            break
    if not offboard_now(v):
        v.set_offboard()
    if chained:
        t0_ms = v.time_boot_ms  # this leg's t = 0
    else:
        v.send_setpoint(trajectory(0.0), stamp_ms=v.time_boot_ms)
        mark("fly:offboard")
        v.arm()
        v.wait_for(lambda m: v.case_t0_ms is not None, timeout_s=30.0, what="CASE_T0")
        mark("fly:armed")
        assert v.case_t0_ms is not None
        t0_ms = v.case_t0_ms
    sent_ms = float(v.time_boot_ms - t0_ms)  # leg time (ms) of the last sample sent
    k = 0
    while k * period_ms <= sent_ms + lead_ms:  # catch up: every sample from the leg's start to the lead
        v.send_setpoint(trajectory(k * period_ms * 1e-3), stamp_ms=t0_ms + round(k * period_ms))
        k += 1
    while True:
        if time.monotonic() > deadline:
            raise ClientError(f"timed out flying {duration_s} s of leg time")
        v.pose_seen = False
        if not v.recv_all(1.0) or not v.pose_seen:
            continue
        t_case = (v.time_boot_ms - t0_ms) * 1e-3
        v.leg_time_s = t_case
        if t_case >= duration_s:
            return
        while k * period_ms <= t_case * 1000.0 + lead_ms:
            v.send_setpoint(trajectory(k * period_ms * 1e-3), stamp_ms=t0_ms + round(k * period_ms))
            k += 1
