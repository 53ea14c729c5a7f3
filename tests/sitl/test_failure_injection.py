"""MAV_CMD_INJECT_FAILURE through the real stack with pymavlink (docs/faults.md): DENIED while SYS_FAILURE_EN = 0,
hostile parameters refused with a COMMAND_ACK, the GPS failure forwarded to simlink's receiver (fc's GPS health
goes, then comes back on OK), the battery's failures in SYS_STATUS, the MAVLink signal's failure silencing one
link both ways until OK."""

from __future__ import annotations

import itertools
import math
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import CUSTOM, LAND, POSCTL, SET_MODE, Station, after_ms, disarmed, param_set, vehicle

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

INJECT = mavlink.MAV_CMD_INJECT_FAILURE
GPS, VIO, BATTERY, MOTOR, LINK = 4, 6, 100, 101, 105
OK, OFF, STUCK, WRONG = 0, 1, 2, 4
GPS_WORLD = {"gps": {"enabled": True}}
GPS_BIT = mavlink.MAV_SYS_STATUS_SENSOR_GPS
BATTERY_BIT = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY


def _inject(station: Station, unit: float, ftype: float, instance: float = 0.0) -> int:
    return station.ack_result(INJECT, unit, ftype, instance, 0.0, 0.0, 0.0, 0.0)


def _sys_status(station: Station) -> object:
    return station.expect_type("SYS_STATUS", timeout=30.0)


def test_inject_failure_denied_disabled_hostile_refused_gps_battery_and_link(tmp_path: Path,
                                                                             sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, world=GPS_WORLD, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        # SYS_FAILURE_EN = 0 (PX4's default): DENIED, with the reason.
        assert _inject(api, GPS, OFF) == mavlink.MAV_RESULT_DENIED
        api.wait(api.has_text("SYS_FAILURE_EN"), "the refusal's STATUSTEXT")
        assert param_set(gcs, "SYS_FAILURE_EN", 1) == 1
        # Hostile or unimplemented: one COMMAND_ACK each, nothing changes.
        for params, result in (((55, OFF, 0), mavlink.MAV_RESULT_UNSUPPORTED),  # no such unit
                               ((GPS, 99, 0), mavlink.MAV_RESULT_UNSUPPORTED),  # no such type
                               ((GPS, OFF, 7), mavlink.MAV_RESULT_UNSUPPORTED),  # no such instance
                               ((math.nan, OFF, 0), mavlink.MAV_RESULT_DENIED),
                               ((GPS, math.inf, 0), mavlink.MAV_RESULT_DENIED),
                               ((MOTOR, OFF, 1), mavlink.MAV_RESULT_UNSUPPORTED),  # this world has no rotors
                               ((VIO, 5, 0), mavlink.MAV_RESULT_UNSUPPORTED)):  # slow: not implemented
            assert _inject(api, *params) == result, params
        api.drain()
        assert api.expect_type("SYS_STATUS", lambda m: m.onboard_control_sensors_health & GPS_BIT, timeout=30.0)
        # GPS off: simlink's receiver goes silent; fc's GPS health goes after its 1 s timeout, and comes back on OK.
        assert _inject(api, GPS, OFF) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.has_text("GPS lost"), "the GPS-lost STATUSTEXT")
        lost = api.expect_type("SYS_STATUS", lambda m: not m.onboard_control_sensors_health & GPS_BIT, timeout=30.0)
        assert lost.onboard_control_sensors_present & GPS_BIT  # present, in error: PX4's "required, but missing"
        raw = sum(m.get_type() == "GPS_RAW_INT" for m in api.seen)
        api.wait(after_ms(api, 1.0), "1 s of vehicle time")
        assert sum(m.get_type() == "GPS_RAW_INT" for m in api.seen) == raw  # a silent receiver: nothing to report
        assert _inject(api, GPS, OK) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.has_text("GPS regained"), "the GPS-regained STATUSTEXT")
        assert api.expect_type("GPS_RAW_INT", timeout=30.0).fix_type == mavlink.GPS_FIX_TYPE_3D_FIX
        # Battery wrong: it reads just below BAT_CRIT_THR (7 %): 6 % and critical; off: disconnected (SYS_STATUS's
        # battery fields unknown, the battery unhealthy); OK: the model's charge again.
        assert _inject(api, BATTERY, WRONG) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.has_text("battery critical: 6% left"), "the critical-battery STATUSTEXT")
        api.expect_type("SYS_STATUS", lambda m: m.battery_remaining == 6
                        and not m.onboard_control_sensors_health & BATTERY_BIT, timeout=30.0)
        assert _inject(api, BATTERY, OFF) == mavlink.MAV_RESULT_ACCEPTED
        api.expect_type("SYS_STATUS", lambda m: (m.voltage_battery, m.current_battery, m.battery_remaining)
                        == (0xFFFF, -1, -1) and not m.onboard_control_sensors_health & BATTERY_BIT, timeout=30.0)
        assert _inject(api, BATTERY, OK) == mavlink.MAV_RESULT_ACCEPTED
        api.expect_type("SYS_STATUS", lambda m: m.battery_remaining == 100
                        and m.onboard_control_sensors_health & BATTERY_BIT, timeout=30.0)
        # MAVLink signal off on the GCS link (instance 1), from the API link: answered, then silent both ways.
        assert _inject(api, LINK, OFF, 1) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(after_ms(api, 0.2), "the GCS link's last datagrams")
        gcs.drain()
        heard = len(gcs.seen)
        gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        api.wait(after_ms(api, 2.0), "2 s of vehicle time")  # 1 Hz HEARTBEAT, 50 Hz ATTITUDE: none arrive
        gcs.drain()
        assert len(gcs.seen) == heard
        assert _inject(api, LINK, OK, 1) == mavlink.MAV_RESULT_ACCEPTED
        gcs.expect_type("HEARTBEAT", timeout=30.0)



def test_mavlink_signal_off_loses_the_gcs_and_nav_dll_act_acts(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """The GCS link (instance 1) failed while armed: its ground station goes on heartbeating, fc hears nothing; after
    COM_DL_LOSS_T (5 s, simulated and wall) "Connection to ground station lost" and NAV_DLL_ACT 3 (Land), seen on
    the API link; after OK the heartbeats are heard again: "GCS connection regained"."""
    params = {"SYS_FAILURE_EN": 1, "NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5, "COM_DISARM_LAND": -1}
    with vehicle(tmp_path, params=params, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        assert gcs.ack_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert _inject(api, LINK, OFF, 1) == mavlink.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + 30.0
        while not api.mode_is(LAND, armed=True)():  # the GCS station heartbeats into the failed link
            assert time.monotonic() < deadline, "no NAV_DLL_ACT landing"
            gcs.heartbeat()
            api._pump(time.monotonic() + 0.3)
        assert api.has_text("Connection to ground station lost")()
        assert _inject(api, LINK, OK, 1) == mavlink.MAV_RESULT_ACCEPTED
        while not api.has_text("GCS connection regained")():
            assert time.monotonic() < deadline + 30.0, "the link did not come back"
            gcs.heartbeat()
            api._pump(time.monotonic() + 0.3)


def test_motor_stuck_holds_its_rotor_and_the_rotor_count_is_refused_while_armed(tmp_path: Path,
                                                                                sitl_zygote: Zygote | None) -> None:
    """The rotor-level vehicle hovering at 3 m (AUTO.LOITER): PARAM_SET CA_ROTOR_COUNT 0 while armed is refused (the
    old 4 echoed, a STATUSTEXT, the lockstep goes on); motor 3 stuck (rotor 2) is accepted and simlink's rotor 2
    then delivers one command whatever fc sends it, through the landing fc is switched to: simlink's log shows
    U1 = 9.8 (c0 + c1 + held + c3) with ``held`` constant while fc's c2 moves."""
    from sitl_common.mcaplog import read_messages

    params = {"SYS_FAILURE_EN": 1, "CA_ROTOR_COUNT": 4, "COM_DISARM_LAND": -1}
    with vehicle(tmp_path, initial=(0.0, 0.0, 3.0), params=params, world={"rotors": {"enabled": True}},
                 zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        assert gcs.ack_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(after_ms(api, 0.5), "0.5 s of hover")
        assert param_set(gcs, "CA_ROTOR_COUNT", 0) == 4
        gcs.wait(gcs.has_text("CA_ROTOR_COUNT: only while disarmed"), "the refusal's STATUSTEXT")
        assert _inject(api, MOTOR, STUCK, 3) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.has_text("Failure injection: motor 3 stuck"), "the injection's STATUSTEXT")
        api.wait(after_ms(api, 0.5), "0.5 s stuck in the hover")
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_LAND, 0.0) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(after_ms(api, 1.5), "1.5 s of landing")
    rows = [(r["controls"], r["applied"]) for _, _, r in read_messages(tmp_path / "sim.mcap", topics=["/sim/state"])
            if r["released"]]
    rotor2 = [a[0] / 9.8 - (c[0] + c[1] + c[3]) for c, a in rows]  # what rotor 2 delivered (instant actuators)
    onset = next(i for i, (c, _) in enumerate(rows) if abs(rotor2[i] - c[2]) > 1e-6)
    assert all(abs(rotor2[i] - rows[i][0][2]) < 1e-6 for i in range(onset))  # before: it follows fc
    held = rotor2[onset]
    assert max(abs(r - held) for r in rotor2[onset:]) < 1e-6 and 0.15 < held < 0.35  # a hover command, held
    assert max(abs(c[2] - held) for c, _ in rows[onset:]) > 0.05  # while fc's command for it moved away


def test_odometry_off_in_position_mode_descends_and_lands_where_it_was(tmp_path: Path,
                                                                       sitl_zygote: Zygote | None) -> None:
    """POSCTL at 1.5 m in the ideal world, the odometry off: after 1 s "Odometry lost", PX4's mode fallback
    (Descend, shown as AUTO.LAND) at once; fc descends on the height the odometry still gives, at MPC_LAND_SPEED
    (0.7 m/s), and the land detector disarms. The true vehicle (simlink's log) lands within 2 cm of where it was
    when the odometry went, and never sinks faster than 0.8 m/s."""
    from sitl_common.mcaplog import read_messages

    with vehicle(tmp_path, initial=(0.0, 0.0, 1.5), params={"SYS_FAILURE_EN": 1, "COM_DISARM_LAND": 0.5},
                 zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        assert gcs.ack_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(SET_MODE, CUSTOM, 3, 0) == mavlink.MAV_RESULT_ACCEPTED  # POSCTL
        gcs.wait(gcs.mode_is(POSCTL, armed=True), "POSCTL")
        api.wait(after_ms(api, 0.3), "0.3 s in POSCTL")
        assert _inject(api, VIO, OFF) == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(gcs.has_text("Odometry lost: no local position"), "the odometry-lost STATUSTEXT")
        gcs.wait(gcs.mode_is(LAND), "the Descend (AUTO.LAND)")
        gcs.wait(gcs.has_text("Failsafe: no local position"), "the failsafe's STATUSTEXT")
        gcs.wait(disarmed(gcs), "disarmed by the land detector")
    rows = [r for _, _, r in read_messages(tmp_path / "sim.mcap", topics=["/sim/state"]) if r["released"]]
    onset = next(i for i, r in enumerate(rows) if r["dropped"])
    start, end = rows[onset]["state"], rows[-1]["state"]
    assert math.hypot(end[0] - start[0], end[1] - start[1]) < 0.02
    assert end[2] < 0.01 and start[2] == pytest.approx(1.5, abs=0.02)
    assert min(r["state"][8] for r in rows) > -0.8


def test_battery_and_link_failures_scheduled_in_the_scenario_act_at_their_case_times(
        tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """The scenario's world.faults schedules fc's own units (fc reads the file simlink flies): the battery wrong
    from 0.5 s of case time (critical: COM_LOW_BAT_ACT 2 lands after the failsafe's hold of 0.5 s) and the GCS link
    off from 0.5 s to 1.5 s (its ATTITUDE stream stops for that second, the API link's does not)."""
    world = {"faults": [{"unit": "battery", "type": "wrong", "start_s": 0.5},
                        {"unit": "mavlink_signal", "type": "off", "instance": 1, "start_s": 0.5, "end_s": 1.5}]}
    params = {"COM_LOW_BAT_ACT": 2, "COM_FAIL_ACT_T": 0.5, "COM_DISARM_LAND": -1}
    with vehicle(tmp_path, initial=(0.0, 0.0, 1.0), params=params, world=world, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        assert api.ack_result(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.has_text("battery critical: 6% left"), "the scheduled battery failure")
        api.wait(api.mode_is(LAND, armed=True), "COM_LOW_BAT_ACT's landing")
        api.wait(api.has_text("Failure injection: mavlink_signal 1 ok"), "the GCS link's window end")
        gcs.wait(lambda: gcs.ms > api.ms - 100, "the GCS link's telemetry again")
        arm_ms = next(m.value for m in api.seen if m.get_type() == "NAMED_VALUE_INT" and m.name == "CASE_T0")
    assert api.has_text("Failure injection: battery wrong")()

    def gaps(station: Station) -> list[tuple[int, int]]:
        t = sorted({m.time_boot_ms for m in station.seen if m.get_type() == "ATTITUDE"})
        return [(a - arm_ms, b - a) for a, b in itertools.pairwise(t) if b - a > 100]

    ((start_ms, gap_ms),) = gaps(gcs)
    assert 480 <= start_ms <= 520 and 950 <= gap_ms <= 1050
    assert gaps(api) == []
