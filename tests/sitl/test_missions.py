"""Missions, goto and return-to-launch through the real stack, driven by the project's own client
(``gcs_scripts.station.client.Vehicle`` via the ``sitl_vehicle`` fixture): upload, start, progress, finish, RTL and the
land detector's disarm; geodetic telemetry against the local position."""

from __future__ import annotations

import math
import time

import pymap3d
import pytest
from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.station.client import ClientError, MissionItem, return_to_launch, takeoff, waypoint

pytestmark = pytest.mark.sitl

HOME = (47.397742, 8.545594, 488.0)


def _geo(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = pymap3d.enu2geodetic(e, n, 0.0, *HOME)
    return float(lat), float(lon)


def _local(v) -> tuple[float, float, float]:
    lp = v.last["LOCAL_POSITION_NED"]
    return (lp.y, lp.x, -lp.z)  # ENU


def test_mission_flies_its_waypoints_then_returns_and_disarms(sitl_vehicle) -> None:
    v = sitl_vehicle
    v.set_param_float("RTL_RETURN_ALT", 4.0)
    v.set_param_float("RTL_DESCEND_ALT", 2.0)
    items = [takeoff(3.0), waypoint(*_geo(0.0, 4.0), 3.0), waypoint(*_geo(4.0, 4.0), 4.0, hold_s=1.0),
             MissionItem(mavlink.MAV_CMD_DO_CHANGE_SPEED, 0.0, 0.0, 0.0, (1.0, 2.0, -1.0, 0.0),
                         mavlink.MAV_FRAME_MISSION),
             waypoint(*_geo(4.0, 0.0), 3.0), return_to_launch()]
    v.upload_mission(items)
    track: list[tuple[float, float, float]] = []
    v.on_message = lambda m: track.append((m.y, m.x, -m.z)) if m.get_type() == "LOCAL_POSITION_NED" else None
    v.start_mission()
    reached = v.wait_mission_done(timeout_s=120.0)
    assert reached == [0, 1, 2, 3, 4, 5]
    v.wait_disarmed(timeout_s=60.0)
    # It passed each waypoint within its acceptance radius (NAV_ACC_RAD 2 m) and came home.
    for e, n, u in [(0.0, 4.0, 3.0), (4.0, 4.0, 4.0), (4.0, 0.0, 3.0)]:
        assert min(math.dist(p, (e, n, u)) for p in track) < 0.5
    assert max(p[2] for p in track) == pytest.approx(4.0, abs=0.3)  # RTL_RETURN_ALT above home, no higher
    home = _local(v)
    assert math.hypot(home[0], home[1]) < 0.3 and abs(home[2]) < 0.05


def test_a_bad_item_is_refused_with_its_result(sitl_vehicle) -> None:
    v = sitl_vehicle
    with pytest.raises(ClientError, match="MAV_MISSION_RESULT 3"):
        v.upload_mission([takeoff(3.0), MissionItem(31000, 0.0, 0.0, 0.0)])
    with pytest.raises(ClientError, match=r"AUTO\.MISSION refused"):
        v.start_mission()  # nothing was stored: no mission


def test_goto_geodetic_and_local_then_land(sitl_vehicle) -> None:
    v = sitl_vehicle
    v.arm()
    assert v.command(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, 490.0) == 0
    lat, lon = _geo(3.0, -2.0)
    v.goto(lat=lat, lon=lon, alt_amsl=HOME[2] + 2.5, tolerance_m=0.2)
    e, n, u = _local(v)
    assert (e, n, u) == pytest.approx((3.0, -2.0, 2.5), abs=0.25)
    # Geodetic telemetry is the local position, converted: within a few cm.
    g = v.wait_for(lambda m: m.get_type() == "GLOBAL_POSITION_INT", timeout_s=5.0, what="GLOBAL_POSITION_INT")
    ge, gn, gu = pymap3d.geodetic2enu(g.lat * 1e-7, g.lon * 1e-7, g.alt * 1e-3, *HOME)
    assert (ge, gn, gu) == pytest.approx(_local(v), abs=0.1)
    v.goto(enu=(0.0, 1.0, 2.0), tolerance_m=0.2)
    v.land(timeout_s=60.0)
    assert _local(v)[2] == pytest.approx(0.0, abs=0.05)


def test_chained_fly_legs_each_run_their_own_time_from_where_the_vehicle_is(sitl_vehicle) -> None:
    from fc.control.cascade import Setpoint

    v = sitl_vehicle
    v.fly(lambda t: Setpoint(pos=(0.0, 0.0, 2.0)), duration_s=4.0)
    t0 = v.case_t0_ms
    first_end = v.time_boot_ms
    assert _local(v) == pytest.approx((0.0, 0.0, 2.0), abs=0.05)
    # Leg 2: 3 m east in 3 s (a ramp from where leg 1 left it), then held: its t starts at 0 again.
    v.fly(lambda t: Setpoint(pos=(min(t / 3.0, 1.0) * 3.0, 0.0, 2.0), vel=(1.0 if t < 3.0 else 0.0, 0.0, 0.0)),
          duration_s=5.0)
    assert v.case_t0_ms == t0  # not re-armed
    assert v.leg_time_s >= 5.0 and (v.time_boot_ms - first_end) * 1e-3 >= 5.0  # the whole leg, on the vehicle
    assert _local(v) == pytest.approx((3.0, 0.0, 2.0), abs=0.05)
    assert sum("Armed" in t for t in v.statustext) == 1


def test_do_set_mission_current_jumps_to_the_item_given(sitl_vehicle) -> None:
    """MAV_CMD_DO_SET_MISSION_CURRENT while flying to waypoint 1: the vehicle goes to item 3 at once, never
    reaching item 2 (4 m east, 4 m north), and MISSION_CURRENT follows."""
    v = sitl_vehicle
    skipped = (4.0, 4.0, 3.0)
    items = [takeoff(3.0), waypoint(*_geo(0.0, 4.0), 3.0), waypoint(*_geo(*skipped[:2]), 3.0),
             waypoint(*_geo(4.0, 0.0), 3.0)]
    v.upload_mission(items)
    track: list[tuple[float, float, float]] = []
    v.on_message = lambda m: track.append((m.y, m.x, -m.z)) if m.get_type() == "LOCAL_POSITION_NED" else None
    v.start_mission()
    v.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 1, timeout_s=60.0, what="item 1 current")
    assert v.command(mavlink.MAV_CMD_DO_SET_MISSION_CURRENT, 3) == mavlink.MAV_RESULT_ACCEPTED
    v.wait_for(lambda m: m.get_type() == "MISSION_CURRENT" and m.seq == 3, timeout_s=10.0, what="item 3 current")
    reached = v.wait_mission_done(timeout_s=120.0)
    assert 2 not in reached and 3 in reached and reached == sorted(reached)
    assert min(math.dist(p, (4.0, 0.0, 3.0)) for p in track) < 0.5  # item 3 flown to
    assert min(math.dist(p, skipped) for p in track) > 2.0  # item 2 not


def _stream_global(v, frame: int, lat: float, lon: float, alt: float, until, what: str) -> None:
    """SET_POSITION_TARGET_GLOBAL_INT (position and yaw) at every position report, until ``until()``."""
    mask = 0b0000_1101_1111_1000  # position and yaw
    end = time.monotonic() + 60.0
    while not until():
        assert time.monotonic() < end, f"timed out streaming until {what}"
        v.conn.mav.set_position_target_global_int_send(v.time_boot_ms & 0xFFFFFFFF, 1, 1, frame, mask,
                                                       round(lat * 1e7), round(lon * 1e7), alt,
                                                       0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        v.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=5.0, what="LOCAL_POSITION_NED")


def test_set_position_target_global_int_flies_to_the_geodetic_target(sitl_vehicle) -> None:
    """OFFBOARD on SET_POSITION_TARGET_GLOBAL_INT: altitude above home (GLOBAL_RELATIVE_ALT_INT), then AMSL
    (GLOBAL_INT), each flown to where its latitude and longitude are in the local frame."""
    v = sitl_vehicle
    v.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=10.0, what="LOCAL_POSITION_NED")
    t0 = v.time_boot_ms

    def near(e: float, n: float, u: float):
        return lambda: math.dist(_local(v), (e, n, u)) < 0.1

    lat, lon = _geo(3.0, -2.0)
    rel = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    _stream_global(v, rel, lat, lon, 2.5, lambda: v.time_boot_ms - t0 > 300, "a pre-OFFBOARD stream")
    v.set_offboard()
    v.arm()
    _stream_global(v, rel, lat, lon, 2.5, near(3.0, -2.0, 2.5), "3 m east, 2 m south, 2.5 m up")
    lat, lon = _geo(0.0, 1.0)
    _stream_global(v, mavlink.MAV_FRAME_GLOBAL_INT, lat, lon, HOME[2] + 1.5, near(0.0, 1.0, 1.5),
                   "1 m north, 489.5 m AMSL")
    assert v.armed
