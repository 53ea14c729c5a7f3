"""Telemetry, requests and the AUTO modes through the real stack (simlink + fc processes over UDP, pymavlink GCS).

Rates are counted over a window of the vehicle's simulated time (the ``time_boot_ms`` of its telemetry), never
against the wall clock.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development
from stack_helpers import ARM, ARMED_FLAG, LAND, LOITER, SET_MODE, TAKEOFF, Station, vehicle

from fc.mavlink.telemetry import API_RATES_HZ, CAPABILITIES, ESO_DRPY, ESO_DXYZ, GCS_RATES_HZ
from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

WINDOW_S = 4.0
NAMES = {mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT", mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
         mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE: "EXTENDED_SYS_STATE", mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
         mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "ATTITUDE_QUATERNION",
         mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "LOCAL_POSITION_NED",
         mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED: "POSITION_TARGET_LOCAL_NED",
         mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET: "ATTITUDE_TARGET",
         mavlink.MAVLINK_MSG_ID_HOME_POSITION: "HOME_POSITION",
         mavlink.MAVLINK_MSG_ID_ESTIMATOR_STATUS: "ESTIMATOR_STATUS", mavlink.MAVLINK_MSG_ID_SYSTEM_TIME: "SYSTEM_TIME",
         mavlink.MAVLINK_MSG_ID_DEBUG_VECT: "DEBUG_VECT",
         mavlink.MAVLINK_MSG_ID_GLOBAL_POSITION_INT: "GLOBAL_POSITION_INT",
         mavlink.MAVLINK_MSG_ID_GPS_RAW_INT: "GPS_RAW_INT",
         mavlink.MAVLINK_MSG_ID_GPS_GLOBAL_ORIGIN: "GPS_GLOBAL_ORIGIN",
         mavlink.MAVLINK_MSG_ID_VFR_HUD: "VFR_HUD", mavlink.MAVLINK_MSG_ID_BATTERY_STATUS: "BATTERY_STATUS",
         mavlink.MAVLINK_MSG_ID_MISSION_CURRENT: "MISSION_CURRENT", mavlink.MAVLINK_MSG_ID_ALTITUDE: "ALTITUDE",
         development.MAVLINK_MSG_ID_CURRENT_MODE: "CURRENT_MODE"}


def _rate(station: Station, kind: str, start_ms: int, end_ms: int) -> float:
    n = sum(1 for ms, m in station.stamped if start_ms < ms <= end_ms and m.get_type() == kind)
    if kind == "DEBUG_VECT":
        n //= 2  # ESO_DXYZ and ESO_DRPY together
    return n / ((end_ms - start_ms) * 1e-3)


def _window(station: Station, seconds: float) -> tuple[int, int]:
    start = station.wait(lambda: station.ms, "telemetry")
    station.run_for(seconds)
    return start, station.ms


def _near(rate: float, expected: float, window_s: float) -> bool:
    """Within one message per window (phase) and 10 % (a late tick)."""
    return abs(rate - expected) <= 1.0 / window_s + 0.1 * expected


def test_streams_arrive_at_their_default_rates_on_each_link(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        for station, rates in ((v.gcs, GCS_RATES_HZ), (v.api, API_RATES_HZ)):
            station.mav = development.MAVLink(None, station.mav.srcSystem, station.mav.srcComponent)
            station.mav.robust_parsing = True  # CURRENT_MODE is in the development dialect (a superset of common)
            start, end = _window(station, WINDOW_S)
            for msg_id, hz in rates.items():
                rate = _rate(station, NAMES[msg_id], start, end)
                assert _near(rate, hz, (end - start) * 1e-3), (station.port, NAMES[msg_id], rate, hz)
        # Contents: the ESO estimates by name, landed on the ground, home at the start, a valid estimator.
        names = {m.name for m in v.api.seen if m.get_type() == "DEBUG_VECT"}
        assert names == {ESO_DXYZ, ESO_DRPY}
        assert v.api.last("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND
        home = v.api.last("HOME_POSITION")
        assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        assert v.api.last("ESTIMATOR_STATUS").flags & mavlink.ESTIMATOR_ATTITUDE
        st = v.api.last("SYS_STATUS")
        assert st.onboard_control_sensors_health & mavlink.MAV_SYS_STATUS_PREARM_CHECK
        # The battery model (fc.battery): a full 4S pack at idle current sags by 0.5 A * 0.02 Ohm.
        assert st.voltage_battery == pytest.approx(4 * 4200 - 10, abs=3) and st.battery_remaining == 100
        assert st.current_battery == 50
        bat = v.api.last("BATTERY_STATUS")
        assert bat.voltages[:4] == [st.voltage_battery // 4] * 4 or abs(bat.voltages[0] - 4197) <= 2
        # The geodetic position at home (on the ground), its origin, the HUD's altitude AMSL.
        g = v.api.last("GLOBAL_POSITION_INT")
        assert (g.lat, g.lon) == (473977420, 85455940) and abs(g.alt - 488000) < 20 and abs(g.relative_alt) < 20
        o = v.api.last("GPS_GLOBAL_ORIGIN")
        assert (o.latitude, o.longitude, o.altitude) == (473977420, 85455940, 488000)
        assert v.api.last("VFR_HUD").alt == pytest.approx(488.0, abs=0.02)
        assert v.api.last("MISSION_CURRENT").mission_state == 1  # MISSION_STATE_NO_MISSION
        q = v.api.last("ATTITUDE_QUATERNION")
        assert math.hypot(q.q1, q.q2, q.q3, q.q4) == pytest.approx(1.0, abs=1e-5)


def test_set_message_interval_changes_disables_and_restores_a_stream(tmp_path: Path,
                                                                     sitl_zygote: Zygote | None) -> None:
    quat = mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION
    interval = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        api = v.api
        assert api.ack_result(interval, quat, 50_000) == mavlink.MAV_RESULT_ACCEPTED  # 20 Hz
        start, end = _window(api, WINDOW_S)
        assert _near(_rate(api, "ATTITUDE_QUATERNION", start, end), 20.0, WINDOW_S)
        start, end = _window(v.gcs, WINDOW_S)  # the GCS link keeps its own rate
        assert _near(_rate(v.gcs, "ATTITUDE_QUATERNION", start, end), GCS_RATES_HZ[quat], WINDOW_S)
        assert api.ack_result(interval, quat, -1) == mavlink.MAV_RESULT_ACCEPTED
        start, end = _window(api, 1.0)
        start, end = _window(api, WINDOW_S)
        assert _rate(api, "ATTITUDE_QUATERNION", start, end) == 0.0
        assert api.ack_result(interval, quat, 0) == mavlink.MAV_RESULT_ACCEPTED  # default again
        start, end = _window(api, WINDOW_S)
        assert _near(_rate(api, "ATTITUDE_QUATERNION", start, end), API_RATES_HZ[quat], WINDOW_S)
        # No such stream: UNSUPPORTED; REQUEST_DATA_STREAM (MAVLink 1) is tolerated without an answer.
        assert api.ack_result(interval, mavlink.MAVLINK_MSG_ID_RAW_IMU, 100_000) == mavlink.MAV_RESULT_UNSUPPORTED
        api.send(api.mav.request_data_stream_encode(1, 1, 0, 10, 1))
        api.run_for(0.5)
        assert api.ack_result(ARM, 0.0) == mavlink.MAV_RESULT_ACCEPTED
        acks = [m for m in api.seen if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 5  # one per command, none for REQUEST_DATA_STREAM


def test_request_message_timesync_and_ping(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    request = mavlink.MAV_CMD_REQUEST_MESSAGE
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        gcs = v.gcs
        assert gcs.ack_result(request, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mavlink.MAV_RESULT_ACCEPTED
        ver = gcs.expect_type("AUTOPILOT_VERSION")
        assert ver.capabilities == CAPABILITIES
        for bit in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT,
                    mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED,
                    mavlink.MAV_PROTOCOL_CAPABILITY_SET_ATTITUDE_TARGET,
                    mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT,  # fc.mission
                    mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
            assert ver.capabilities & bit
        assert gcs.ack_result(mavlink.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, 1) == mavlink.MAV_RESULT_ACCEPTED
        gcs.expect_type("AUTOPILOT_VERSION")
        assert gcs.ack_result(request, mavlink.MAVLINK_MSG_ID_HOME_POSITION) == mavlink.MAV_RESULT_ACCEPTED
        home = gcs.expect_type("HOME_POSITION")
        assert (home.x, home.y, home.z) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        # The geodetic home: PX4 SITL's default, the local frame's origin (fc.geo).
        assert (home.latitude, home.longitude, home.altitude) == (473977420, 85455940, 488000)
        assert gcs.ack_result(request, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT) == mavlink.MAV_RESULT_ACCEPTED
        gps = gcs.expect_type("GPS_RAW_INT")
        assert gps.fix_type == 3 and gps.satellites_visible >= 6 and gps.eph < 200
        assert abs(gps.lat - 473977420) < 10 and abs(gps.lon - 85455940) < 10  # on the ground at home (< 0.1 m)
        assert gcs.ack_result(request, mavlink.MAVLINK_MSG_ID_RAW_IMU) == mavlink.MAV_RESULT_UNSUPPORTED
        # TIMESYNC: a request (tc1 = 0) is answered with the vehicle's time in ns; PING requests are echoed.
        # The vehicle's clock is the plant's: under load simlink may not have run yet, so wait until it has.
        gcs.wait(lambda: gcs.ms > 0, "the vehicle's clock to run")
        gcs.send(gcs.mav.timesync_encode(0, 123456789))
        ts = gcs.expect_type("TIMESYNC", lambda m: m.ts1 == 123456789)
        assert ts.tc1 > 0 and abs(ts.tc1 // 1_000_000 - gcs.ms) < 1000  # simulated time
        gcs.send(gcs.mav.ping_encode(42, 7, 0, 0))
        ping = gcs.expect_type("PING", lambda m: m.seq == 7)
        assert ping.time_usec == 42 and ping.target_system == 255 and ping.target_component == 190


def test_takeoff_to_altitude_then_land_and_the_land_detector_disarms(tmp_path: Path,
                                                                     sitl_zygote: Zygote | None) -> None:
    nan = math.nan
    with vehicle(tmp_path, ground=True, zygote=sitl_zygote) as v:
        api = v.api
        assert api.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert api.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 492.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.mode_is(TAKEOFF, armed=True), "AUTO.TAKEOFF")
        api.wait(lambda: (s := api.last("EXTENDED_SYS_STATE")) and s.landed_state == mavlink.MAV_LANDED_STATE_TAKEOFF,
                 "landed state TAKEOFF")
        api.wait(api.mode_is(LOITER, armed=True), "AUTO.LOITER after the takeoff")
        assert api.altitude() == pytest.approx(4.0, abs=0.15)
        api.run_for(2.0)
        assert api.altitude() == pytest.approx(4.0, abs=0.05)  # holding there
        assert api.last("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_IN_AIR
        # Land: descend at ~0.7 m/s, touch down, the land detector disarms.
        assert api.ack_result(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.mode_is(LAND, armed=True), "AUTO.LAND")
        api.wait(lambda: api.altitude() < 3.0, "descending")
        vz = api.last("LOCAL_POSITION_NED").vz
        assert vz == pytest.approx(0.7, abs=0.1)  # NED: down is +z
        hb = api.wait(lambda: (h := api.last("HEARTBEAT")) and not h.base_mode & ARMED_FLAG and h, "disarmed")
        assert hb.custom_mode == LOITER
        api.wait(api.has_text("disarmed: landed"), "the land detector's STATUSTEXT")
        assert api.altitude() == pytest.approx(0.0, abs=0.01)
        api.wait(lambda: api.last("EXTENDED_SYS_STATE").landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND,
                 "landed state ON_GROUND")


def test_mode_takeoff_uses_the_default_altitude_and_heartbeat_shows_each_mode_at_once(
        tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, ground=True, zygote=sitl_zygote) as v:
        gcs = v.gcs
        assert gcs.ack_result(SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 2) == mavlink.MAV_RESULT_ACCEPTED
        # The HEARTBEAT right after the ACK already shows the new mode (sent at once, not at the next 1 Hz one).
        nxt = gcs.expect_type("HEARTBEAT")
        assert nxt.custom_mode == TAKEOFF
        assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(gcs.mode_is(LOITER, armed=True), "AUTO.LOITER after the takeoff")
        assert gcs.altitude() == pytest.approx(2.5, abs=0.15)  # MIS_TAKEOFF_ALT
