"""Geofence (mission type 1) and rally points (type 2) through the real stack with pymavlink, as QGroundControl
speaks them: upload, download and clear of each type beside the mission (each stored on its own); a polygon of 2
vertices refused with MAV_MISSION_ERROR; a flight that leaves an inclusion polygon and takes GF_ACTION 5 (hold
where it crossed, then land there)."""

from __future__ import annotations

import math
from typing import Any

import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.station.client import PX4_MAIN_AUTO, PX4_SUB_AUTO_LAND, PX4_SUB_AUTO_LOITER, waypoint

pytestmark = pytest.mark.sitl

HOME = (47.397742, 8.545594, 488.0)
FENCE_T = mavlink.MAV_MISSION_TYPE_FENCE
RALLY_T = mavlink.MAV_MISSION_TYPE_RALLY
Item = tuple[int, int, tuple[float, float, float, float], int, int, float]  # command, frame, params, x, y, z


def _xy(e: float, n: float) -> tuple[int, int]:
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *HOME)
    return round(float(lat) * 1e7), round(float(lon) * 1e7)


def vertices(corners: list[tuple[float, float]], *, group: float = 0.0,
             command: int = mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION) -> list[Item]:
    """QGC's items of one polygon: a vertex each, param1 the vertex count, param2 the inclusion group."""
    return [(command, mavlink.MAV_FRAME_GLOBAL, (float(len(corners)), group, 0.0, 0.0), *_xy(e, n), 0.0)
            for e, n in corners]


def upload(v: Any, items: list[Item], mtype: int) -> int:
    """MISSION_COUNT, then each MISSION_ITEM_INT fc asks for (of ``mtype``); the MISSION_ACK's result."""
    mav = v.conn.mav
    mav.mission_count_send(v.target_system, v.target_component, len(items), mtype)
    while True:
        msg = v.wait_for(lambda m: m.get_type() in ("MISSION_REQUEST_INT", "MISSION_ACK"), timeout_s=10.0,
                         what="fc's mission requests")
        assert msg.mission_type == mtype
        if msg.get_type() == "MISSION_ACK":
            return int(msg.type)
        cmd, frame, p, x, y, z = items[msg.seq]
        mav.mission_item_int_send(v.target_system, v.target_component, msg.seq, frame, cmd, 0, 1, *p, x, y, z, mtype)


def download(v: Any, mtype: int) -> list[Any]:
    mav = v.conn.mav
    mav.mission_request_list_send(v.target_system, v.target_component, mtype)
    count = v.wait_for(lambda m: m.get_type() == "MISSION_COUNT" and m.mission_type == mtype, timeout_s=10.0,
                       what="MISSION_COUNT")
    got = []
    for seq in range(count.count):
        mav.mission_request_int_send(v.target_system, v.target_component, seq, mtype)
        got.append(v.wait_for(lambda m, s=seq: m.get_type() == "MISSION_ITEM_INT" and m.seq == s, timeout_s=10.0,
                              what=f"item {seq}"))
    mav.mission_ack_send(v.target_system, v.target_component, mavlink.MAV_MISSION_ACCEPTED, mtype)
    return got


def fields(m: Any) -> Item:
    return (m.command, m.frame, (m.param1, m.param2, m.param3, m.param4), m.x, m.y, m.z)


def test_fence_rally_and_mission_are_uploaded_downloaded_and_cleared_each_on_its_own(sitl_vehicle) -> None:
    v = sitl_vehicle
    v.upload_mission([waypoint(47.3978, 8.5456, 3.0)])
    fence = vertices([(-20.0, -20.0), (20.0, -20.0), (20.0, 20.0), (-20.0, 20.0)], group=1.0)
    fence.append((mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, mavlink.MAV_FRAME_GLOBAL_INT, (3.0, 0.0, 0.0, 0.0),
                  *_xy(10.0, 10.0), 0.0))
    rally = [(mavlink.MAV_CMD_NAV_RALLY_POINT, mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, (0.0, 0.0, 0.0, 0.0),
              *_xy(e, n), z) for e, n, z in ((15.0, 0.0, 0.0), (-8.0, 4.0, 2.5))]
    assert upload(v, fence, FENCE_T) == mavlink.MAV_MISSION_ACCEPTED
    assert upload(v, rally, RALLY_T) == mavlink.MAV_MISSION_ACCEPTED
    # Download: every field as uploaded.
    assert [fields(m) for m in download(v, FENCE_T)] == fence
    assert [fields(m) for m in download(v, RALLY_T)] == rally
    assert len(download(v, mavlink.MAV_MISSION_TYPE_MISSION)) == 1  # the fence and rally left the mission alone
    # A polygon of 2 vertices: MAV_MISSION_ERROR (PX4's answer), the stored fence stays.
    assert upload(v, vertices([(0.0, 0.0), (5.0, 0.0)]), FENCE_T) == mavlink.MAV_MISSION_ERROR
    assert len(download(v, FENCE_T)) == 5
    # Clear the fence alone, then everything.
    v.conn.mav.mission_clear_all_send(v.target_system, v.target_component, FENCE_T)
    ack = v.wait_for(lambda m: m.get_type() == "MISSION_ACK", timeout_s=10.0, what="MISSION_ACK")
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_ACCEPTED, FENCE_T)
    assert (len(download(v, FENCE_T)), len(download(v, RALLY_T))) == (0, 2)
    assert len(download(v, mavlink.MAV_MISSION_TYPE_MISSION)) == 1
    v.conn.mav.mission_clear_all_send(v.target_system, v.target_component, mavlink.MAV_MISSION_TYPE_ALL)
    v.wait_for(lambda m: m.get_type() == "MISSION_ACK", timeout_s=10.0, what="MISSION_ACK")
    assert [len(download(v, t)) for t in (0, FENCE_T, RALLY_T)] == [0, 0, 0]


def _enu(v: Any) -> tuple[float, float, float]:
    lp = v.last["LOCAL_POSITION_NED"]
    return (lp.y, lp.x, -lp.z)


def test_leaving_an_inclusion_polygon_holds_where_it_crossed_then_lands_there(sitl_vehicle) -> None:
    v = sitl_vehicle
    v.set_param_int("GF_ACTION", 5)  # Land mode (after COM_FAIL_ACT_T of hold)
    v.set_param_float("COM_FAIL_ACT_T", 1.0)
    assert upload(v, vertices([(-4.0, -4.0), (4.0, -4.0), (4.0, 4.0), (-4.0, 4.0)]), FENCE_T) == 0
    v.arm()
    assert v.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 3.0) == 0
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (PX4_MAIN_AUTO << 16)
               | (PX4_SUB_AUTO_LOITER << 24) and abs(_enu(v)[2] - 3.0) < 0.2, timeout_s=30.0, what="at 3 m")
    track: list[tuple[float, float, float]] = []
    v.on_message = lambda m: track.append((m.y, m.x, -m.z)) if m.get_type() == "LOCAL_POSITION_NED" else None
    lat, lon = _xy(12.0, 0.0)  # a goto 12 m east: 8 m beyond the fence
    assert v.command_int(mavlink.MAV_CMD_DO_REPOSITION, mavlink.MAV_FRAME_GLOBAL_INT, -1.0,
                         mavlink.MAV_DO_REPOSITION_FLAGS_CHANGE_MODE, 0.0, math.nan, lat, lon, HOME[2] + 3.0) == 0
    v.wait_for(lambda m: m.get_type() == "STATUSTEXT" and m.text.startswith("Geofence violation"), timeout_s=30.0,
               what="the breach's STATUSTEXT")
    crossed = _enu(v)
    assert 4.0 <= crossed[0] <= 4.3  # told at the fence (4.04 m: one check per 20 ms of flight; telemetry's age)
    v.wait_for(lambda m: m.get_type() == "HEARTBEAT" and m.custom_mode == (PX4_MAIN_AUTO << 16)
               | (PX4_SUB_AUTO_LAND << 24), timeout_s=30.0, what="AUTO.LAND after COM_FAIL_ACT_T")
    held = _enu(v)
    assert math.dist(held[:2], crossed[:2]) < 1.0 and abs(held[2] - 3.0) < 0.2  # held there (4.65 m), not at 12 m
    v.wait_disarmed(timeout_s=60.0)
    assert max(p[0] for p in track) < crossed[0] + 1.0  # braking from the goto's speed: 4.97 m at the farthest
    e, n, u = _enu(v)
    assert math.dist((e, n), held[:2]) < 0.3 and abs(u) < 0.05  # landed where it held
    assert "Geofence violation" in v.statustext
