"""fc's telemetry encoding held to pymavlink, the MAVLink reference implementation: every stream fc builds
(``fc.mavlink.assembly.stream_frame`` over ``fc.mavlink.telemetry.Outbox``'s wire-order packers) decodes with
pymavlink's generated dialect (CRC and CRC_EXTRA checked, nothing left over) into the snapshot's values field by
field in MAVLink's units, for the snapshots of a core on the ground, flying, with and without a GPS receiver, at
the fields' limits, and with no plant state yet; and each Outbox method on edge values.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import pytest
from pymavlink.dialects.v20 import development as pm

from fc.config import load_config
from fc.health import Sensors
from fc.mavlink import standard_modes
from fc.mavlink import telemetry as tm
from fc.mavlink.assembly import PER_LINK, stream_frame, stream_frames
from fc.mavlink.telemetry import (
    CAPABILITIES,
    ESO_DRPY,
    ESO_DXYZ,
    ESTIMATOR_FLAGS_GOOD,
    FLIGHT_SW_VERSION,
    GPS_EPH,
    GPS_EPV,
    GPS_H_ACC_MM,
    GPS_V_ACC_MM,
    Outbox,
    time_boot_ms,
)
from fc.vehicle import Vehicle
from mavlean import Encoder, Parser, get_layout
from mavlean.codec import MSG_ID_ODOMETRY
from sitl_common import frames, plantlink

GpsReport = plantlink.GpsReport
UNIX_S = 1_765_000_000.123456  # the host's clock while these tests run (SYSTEM_TIME)


# ---- the reference: pymavlink decodes fc's bytes; every field is held to the snapshot, in MAVLink's units -----------
_PM = pm.MAVLink(None)


def _f32(x: float) -> float:
    """``x`` as a float32 field carries it."""
    return struct.unpack("<f", struct.pack("<f", x))[0]


def _decoded(data: bytes) -> list[Any]:
    """Every message pymavlink finds in ``data`` (CRC with its CRC_EXTRA checked), none left over."""
    parser = pm.MAVLink(None)
    msgs = parser.parse_buffer(data) or []
    assert parser.total_receive_errors == 0 and not parser.buf[parser.buf_index:], data.hex()
    return msgs


def _same(got: Any, want: Any) -> bool:
    """A decoded field against its expected value: floats as float32 (NaN is NaN, -0.0 keeps its sign)."""
    if isinstance(want, float):
        w = _f32(want)
        return (math.isnan(got) and math.isnan(w)) or (got == w and math.copysign(1, got) == math.copysign(1, w))
    if isinstance(want, (list, tuple)):
        return len(got) == len(want) and all(_same(g, w) for g, w in zip(got, want))
    return got == want


def _check(msg: Any, name: str, fields: dict[str, Any], *, system_id: int) -> None:
    assert msg.get_type() == name and msg.get_srcSystem() == system_id and msg.get_srcComponent() == 1, msg
    for field, want in fields.items():
        assert _same(getattr(msg, field), want), (name, field, getattr(msg, field), want)


def _deg_e7(x: float) -> int:
    return round(x * 1e7)


def _cdeg(rad: float) -> int:
    return round(math.degrees(rad) % 360.0 * 100.0) % 36000


def expected(s: Any, link: Any, msg_id: int, links: Sequence[Any]) -> list[tuple[str, dict[str, Any]]]:
    """What each stream says about the snapshot ``s`` (a ``Vehicle.status()``), field by field in MAVLink's units
    (common.xml), as (message name, fields); [] where there is nothing to send (no plant state yet, no home)."""
    st, odo, t = s.state, s.odo, s.t_us
    ms = time_boot_ms(t)
    plant = st is not None and odo is not None
    if msg_id == tm.HEARTBEAT:
        return [("HEARTBEAT", {"type": pm.MAV_TYPE_QUADROTOR, "autopilot": pm.MAV_AUTOPILOT_PX4,
                               "base_mode": s.base_mode, "custom_mode": s.custom_mode,
                               "system_status": s.system_status, "mavlink_version": 3})]
    if msg_id == tm.AUTOPILOT_VERSION:
        return [("AUTOPILOT_VERSION", {"capabilities": CAPABILITIES, "flight_sw_version": FLIGHT_SW_VERSION,
                                       "uid": link.system_id})]
    if msg_id == tm.SYS_STATUS:
        return [("SYS_STATUS", {
            "errors_comm": min(0xFFFF, sum(x.malformed for x in links)),
            "voltage_battery": round(s.battery_voltage_v * 1000.0),
            "current_battery": min(32767, round(s.battery_current_a * 100.0)),
            "battery_remaining": round(s.battery_remaining * 100.0),
            "onboard_control_sensors_present": s.sensors.present,
            "onboard_control_sensors_enabled": s.sensors.enabled,
            "onboard_control_sensors_health": s.sensors.health,
            "onboard_control_sensors_present_extended": s.sensors.present_extended,
            "onboard_control_sensors_enabled_extended": s.sensors.enabled_extended,
            "onboard_control_sensors_health_extended": s.sensors.health_extended,
        })]
    if msg_id == tm.ALTITUDE:
        if s.state is None:
            return []
        up = s.state.pos[2]
        relative = up - s.home_enu[2] if s.home_enu is not None else math.nan
        return [("ALTITUDE", {"time_usec": t, "altitude_monotonic": s.geo.origin[2] + up,
                              "altitude_amsl": s.geo.origin[2] + up, "altitude_local": up,
                              "altitude_relative": relative, "altitude_terrain": math.nan,
                              "bottom_clearance": math.nan})]
    if msg_id == tm.CURRENT_MODE:
        return [("CURRENT_MODE", {"standard_mode": standard_modes.standard_mode(s.mode),
                                  "custom_mode": s.custom_mode, "intended_custom_mode": s.intended_custom_mode})]
    if msg_id == tm.EXTENDED_SYS_STATE:
        return [("EXTENDED_SYS_STATE", {"vtol_state": 0, "landed_state": s.landed_state})]
    if msg_id == tm.MISSION_CURRENT:
        return [("MISSION_CURRENT", dict(s.mission))]
    if msg_id == tm.BATTERY_STATUS:
        cell_mv = round(s.battery_voltage_v / s.battery_cells * 1000.0)
        return [("BATTERY_STATUS", {
            "voltages": [cell_mv if i < s.battery_cells else 0xFFFF for i in range(10)],
            "current_battery": max(-32768, min(32767, round(s.battery_current_a * 100.0))),
            "current_consumed": round(s.battery_used_mah), "battery_remaining": round(s.battery_remaining * 100.0),
            "charge_state": s.battery_level, "temperature": 0x7FFF, "energy_consumed": -1})]
    if msg_id == tm.GPS_GLOBAL_ORIGIN:
        lat, lon, alt = s.geo.origin
        return [("GPS_GLOBAL_ORIGIN", {"latitude": _deg_e7(lat), "longitude": _deg_e7(lon),
                                       "altitude": round(alt * 1000.0), "time_usec": t})]
    if msg_id == tm.ESTIMATOR_STATUS:
        return [("ESTIMATOR_STATUS", {"time_usec": t, "flags": ESTIMATOR_FLAGS_GOOD if st is not None else 0})]
    if msg_id == tm.SYSTEM_TIME:
        return [("SYSTEM_TIME", {"time_unix_usec": int(UNIX_S * 1e6), "time_boot_ms": ms})]
    if msg_id == tm.HOME_POSITION:
        if s.home_enu is None:
            return []
        lat, lon, alt = s.geo.to_geodetic(s.home_enu)
        e, n, u = s.home_enu
        return [("HOME_POSITION", {"latitude": _deg_e7(lat), "longitude": _deg_e7(lon),
                                   "altitude": round(alt * 1000.0), "x": n, "y": e, "z": -u,
                                   "q": [1.0, 0.0, 0.0, 0.0], "time_usec": t})]
    if msg_id == tm.POSITION_TARGET_LOCAL_NED:
        sp = s.setpoint
        (e, n, u), (ve, vn, vu), (ae, an, au) = sp.pos, sp.vel, sp.acc
        return [("POSITION_TARGET_LOCAL_NED", {
            "time_boot_ms": ms, "coordinate_frame": pm.MAV_FRAME_LOCAL_NED, "type_mask": 0,
            "x": n, "y": e, "z": -u, "vx": vn, "vy": ve, "vz": -vu, "afx": an, "afy": ae, "afz": -au,
            "yaw": frames.wrap_pi(math.pi / 2 - sp.yaw_rad), "yaw_rate": -sp.yaw_rate_radps})]
    if msg_id == tm.ATTITUDE_TARGET:
        phi, theta, psi = s.att_ref_rad
        return [("ATTITUDE_TARGET", {"time_boot_ms": ms, "type_mask": 7, "thrust": s.thrust,
                                     "q": list(frames.quat_from_euler(phi, -theta,
                                                                      frames.wrap_pi(math.pi / 2 - psi))),
                                     "body_roll_rate": 0.0, "body_pitch_rate": 0.0, "body_yaw_rate": 0.0})]
    if msg_id == tm.DEBUG_VECT:
        d = s.disturbance_estimates
        return [("DEBUG_VECT", {"name": ESO_DXYZ, "time_usec": t, "x": d[1], "y": d[0], "z": -d[2]}),
                ("DEBUG_VECT", {"name": ESO_DRPY, "time_usec": t, "x": d[3], "y": -d[4], "z": -d[5]})]
    if not plant:  # the messages below describe the plant state: none before the first
        return []
    (e, n, u), (phi, theta, psi) = st.pos, st.att
    rates = {"rollspeed": odo.rollspeed, "pitchspeed": odo.pitchspeed, "yawspeed": odo.yawspeed}
    yaw_ned = frames.wrap_pi(math.pi / 2 - psi)
    if msg_id == tm.ATTITUDE:
        return [("ATTITUDE", {"time_boot_ms": ms, "roll": phi, "pitch": -theta, "yaw": yaw_ned, **rates})]
    if msg_id == tm.LOCAL_POSITION_NED:
        return [("LOCAL_POSITION_NED", {"time_boot_ms": ms, "x": odo.x, "y": odo.y, "z": odo.z,
                                        "vx": odo.vx, "vy": odo.vy, "vz": odo.vz})]
    if msg_id == tm.ATTITUDE_QUATERNION:
        q1, q2, q3, q4 = odo.q
        return [("ATTITUDE_QUATERNION", {"time_boot_ms": ms, "q1": q1, "q2": q2, "q3": q3, "q4": q4, **rates})]
    lat, lon, alt = s.geo.to_geodetic(st.pos)
    ground = math.hypot(odo.vx, odo.vy)
    if msg_id == tm.GLOBAL_POSITION_INT:
        home_u = 0.0 if s.home_enu is None else s.home_enu[2]
        return [("GLOBAL_POSITION_INT", {
            "time_boot_ms": ms, "lat": _deg_e7(lat), "lon": _deg_e7(lon), "alt": round(alt * 1000.0),
            "relative_alt": round((u - home_u) * 1000.0), "vx": round(odo.vx * 100.0), "vy": round(odo.vy * 100.0),
            "vz": round(odo.vz * 100.0), "hdg": _cdeg(yaw_ned)})]
    if msg_id == tm.GPS_RAW_INT:
        g = s.gps
        if g is not None:  # simlink's receiver (HIL_GPS), passed on; h_acc / v_acc its eph / epv in mm
            return [("GPS_RAW_INT", {
                "time_usec": t, "fix_type": g.fix_type, "lat": g.lat, "lon": g.lon, "alt": g.alt, "eph": g.eph,
                "epv": g.epv, "vel": g.vel, "cog": g.cog, "satellites_visible": g.satellites_visible,
                "h_acc": 0 if g.eph == 0xFFFF else g.eph * 10, "v_acc": 0 if g.epv == 0xFFFF else g.epv * 10})]
        return [("GPS_RAW_INT", {  # without one, a 3D fix made of the state
            "time_usec": t, "fix_type": 3, "lat": _deg_e7(lat), "lon": _deg_e7(lon), "alt": round(alt * 1000.0),
            "eph": GPS_EPH, "epv": GPS_EPV, "vel": round(ground * 100.0),
            "cog": _cdeg(math.atan2(odo.vy, odo.vx)) if ground > 0.2 else 0xFFFF, "satellites_visible": 10,
            "alt_ellipsoid": round(alt * 1000.0), "h_acc": GPS_H_ACC_MM, "v_acc": GPS_V_ACC_MM})]
    if msg_id == tm.VFR_HUD:
        return [("VFR_HUD", {"airspeed": ground, "groundspeed": ground, "alt": s.geo.origin[2] + u,
                             "climb": -odo.vz, "heading": round(math.degrees(yaw_ned)) % 360,
                             "throttle": max(0, min(100, round(s.thrust * 100.0)))})]
    return []


# ---- the tests ---------------------------------------------------------------------------------------------------
STATE = (0.5, -1.0, 2.0, 0.1, -0.2, 0.3, 0.05, -0.02, 0.4, 0.01, 0.02, -0.03)
STREAMS = sorted(set(tm.API_RATES_HZ) | set(tm.GCS_RATES_HZ) | {tm.AUTOPILOT_VERSION, 12_345})


def _core(state: tuple[float, ...] | None) -> Vehicle:
    v = Vehicle(load_config())
    if state is not None:
        gram = plantlink.encode_state(Encoder(1, 200), time_usec=3_000_000, state=state, accel_enu=(0.0, 0.0, 0.0),
                                      gravity_mps2=9.81)
        (frame,) = [f for f in Parser(hot_ids=(MSG_ID_ODOMETRY,)).feed(gram) if f.msg_id == MSG_ID_ODOMETRY]
        v.plant_link(True, first=True)
        v.on_state(3_000_000, plantlink.decode_state(frame), frame.fields)
    return v


def _snapshots() -> list[Any]:
    ground = _core(STATE).status()
    sp = ground.setpoint._replace(pos=(1.0, -2.0, 3.5), vel=(0.5, 0.25, -0.125), acc=(0.1, 0.0, -0.3),
                                  yaw_rad=0.7, yaw_rate_radps=-0.2)
    flying = ground._replace(armed=True, base_mode=157, mode=(6, 0), system_status=4, landed_state=2,
                             thrust=0.43, setpoint=sp, att_ref_rad=(0.05, -0.1, 1.2), battery_remaining=0.731,
                             battery_voltage_v=15.93, battery_current_a=11.7, battery_used_mah=512.4,
                             disturbance_estimates=(0.1, -0.2, 0.3, 0.01, -0.02, 0.03),
                             mission={"seq": 2, "total": 5, "mission_state": 3, "mission_mode": 1})
    gps = GpsReport(3_000_000, 3, 473977420, 85455940, 488123, 80, 120, 150, 100, -50, 20, 4500, 10)
    extremes = flying._replace(gps=gps._replace(eph=0xFFFF, epv=0xFFFF, cog=0xFFFF), home_enu=None,
                               battery_current_a=300.0, battery_voltage_v=65.0, thrust=1.0)
    nothing = _core(None).status()
    return [ground, flying, flying._replace(gps=gps), extremes, nothing]


@pytest.fixture(autouse=True)
def _frozen_clock(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(time, "time", lambda: UNIX_S)  # SYSTEM_TIME's unix time


def test_every_stream_of_every_snapshot_decodes_with_pymavlink_to_the_snapshots_values() -> None:
    link = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=3)
    sent = 0
    for s in _snapshots():
        for msg_id in STREAMS:
            got = _decoded(stream_frame(s, link, msg_id, links=[link]))
            want = expected(s, link, msg_id, [link])
            assert [m.get_type() for m in got] == [name for name, _ in want], (msg_id, s.armed, s.state is None)
            for msg, (name, fields) in zip(got, want):
                _check(msg, name, fields, system_id=1)
            sent += bool(got)
    assert sent > 4 * 19  # every stream of the snapshots with a state, the plant-state ones absent without


def test_a_due_times_frames_shared_between_links_are_each_links_own_encoding() -> None:
    """stream_frames with a shared dict (fc's fast path) gives every link the bytes it gets built alone: its own
    sequence numbers (wrapping past 255), ids and CRCs, for every stream (DEBUG_VECT's two frames, the empty
    ones, the clock's SYSTEM_TIME); a signed link neither shares nor takes a shared frame."""
    ids = [m for m in STREAMS if m != 12_345]
    for s in _snapshots():
        for seqs in ((0, 0), (250, 3), (17, 255)):
            shared_links = [SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=k) for k in (1, 2)]
            alone_links = [SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=k) for k in (1, 2)]
            for links in (shared_links, alone_links):
                for link, seq in zip(links, seqs):
                    link.outbox.encoder.seq = seq
            shared: dict[int, bytes] = {}
            for a, b in zip(shared_links, alone_links):
                got = stream_frames(s, a, ids, links=shared_links, shared=shared)
                assert got == stream_frames(s, b, ids, links=alone_links)
                assert a.outbox.encoder.seq == b.outbox.encoder.seq
            assert set(shared) == set(ids) - PER_LINK and shared[tm.DEBUG_VECT].count(b"\xfd") >= 2
    signed = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=0)
    signed.outbox.encoder.signer = lambda frame: bytes(frame) + bytes(13)
    shared = {tm.ATTITUDE: b"not a frame"}
    got = stream_frames(_snapshots()[1], signed, [tm.ATTITUDE, tm.LOCAL_POSITION_NED], shared=shared)
    assert shared == {tm.ATTITUDE: b"not a frame"} and got.count(bytes(13)) == 2


def test_the_outbox_methods_decode_with_pymavlink_on_edge_values() -> None:
    ob = Outbox(7)
    nan, inf = math.nan, math.inf
    zero3 = (0.0, 0.0, 0.0)
    unknown_gps = GpsReport(1, 0, 0, 0, 0, 0xFFFF, 0xFFFF, 0, 0, 0, 0, 0xFFFF, 0)
    cases: list[tuple[bytes, str, dict[str, Any]]] = [
        (ob.heartbeat(base_mode=0, custom_mode=0, system_status=0), "HEARTBEAT",
         {"type": pm.MAV_TYPE_QUADROTOR, "autopilot": pm.MAV_AUTOPILOT_PX4, "base_mode": 0, "custom_mode": 0,
          "system_status": 0, "mavlink_version": 3}),
        (ob.heartbeat(base_mode=255, custom_mode=0xFFFFFFFF, system_status=8, mav_type=6, autopilot=8), "HEARTBEAT",
         {"type": 6, "autopilot": 8, "base_mode": 255, "custom_mode": 0xFFFFFFFF, "system_status": 8}),
        (ob.attitude(0, zero3, zero3), "ATTITUDE", {"time_boot_ms": 0, "roll": 0.0, "yawspeed": 0.0}),
        (ob.attitude(0xFFFFFFFF, (nan, inf, -inf), (1e-45, -0.0, 3.4e38)), "ATTITUDE",
         {"time_boot_ms": 0xFFFFFFFF, "roll": nan, "pitch": inf, "yaw": -inf, "rollspeed": 1e-45,
          "pitchspeed": -0.0, "yawspeed": 3.4e38}),
        (ob.local_position_ned(5, (1.0, -2.0, 3.0), (0.1, 0.2, -0.3)), "LOCAL_POSITION_NED",
         {"time_boot_ms": 5, "x": 1.0, "y": -2.0, "z": 3.0, "vx": 0.1, "vy": 0.2, "vz": -0.3}),
        (ob.attitude_quaternion(9, (1.0, 0.0, 0.0, 0.0), (0.1, -0.2, 0.3)), "ATTITUDE_QUATERNION",
         {"time_boot_ms": 9, "q1": 1.0, "q2": 0.0, "q3": 0.0, "q4": 0.0, "rollspeed": 0.1, "pitchspeed": -0.2,
          "yawspeed": 0.3, "repr_offset_q": [0.0, 0.0, 0.0, 0.0]}),
        (ob.sys_status(Sensors(0, 0, 0), errors_comm=70_000, battery=None), "SYS_STATUS",
         {"errors_comm": 0xFFFF, "voltage_battery": 0xFFFF, "current_battery": -1, "battery_remaining": -1,
          "onboard_control_sensors_present": 0, "onboard_control_sensors_health": 0}),
        (ob.sys_status(Sensors(0xFFFFFFFF, 0x80000001, 0x10000020, 1, 1, 1), errors_comm=0,
                       battery=(80.0, 500.0, 1.0)),
         "SYS_STATUS", {"errors_comm": 0, "voltage_battery": 0xFFFE, "current_battery": 32767,
                        "battery_remaining": 100, "onboard_control_sensors_present": 0xFFFFFFFF,
                        "onboard_control_sensors_enabled": 0x80000001, "onboard_control_sensors_health": 0x10000020,
                        "onboard_control_sensors_present_extended": 1, "onboard_control_sensors_enabled_extended": 1,
                        "onboard_control_sensors_health_extended": 1}),
        (ob.extended_sys_state(0), "EXTENDED_SYS_STATE", {"vtol_state": 0, "landed_state": 0}),
        (ob.position_target_local_ned(1, (1.0, 2.0, 3.0), zero3, zero3, 0.0, 0.0, type_mask=0xFFFF),
         "POSITION_TARGET_LOCAL_NED", {"time_boot_ms": 1, "type_mask": 0xFFFF, "coordinate_frame": 1, "x": 1.0,
                                       "y": 2.0, "z": 3.0}),
        (ob.attitude_target(3, (0.0, 0.0, 0.0, 0.0), 0.0), "ATTITUDE_TARGET",
         {"time_boot_ms": 3, "q": [0.0] * 4, "thrust": 0.0, "type_mask": 7}),
        (ob.global_position_int(1, (-89.9, -179.9, -400.0), -1e3, (400.0, -400.0, 0.004), -7.0),
         "GLOBAL_POSITION_INT", {"lat": -899_000_000, "lon": -1_799_000_000, "alt": -400_000,
                                 "relative_alt": -1_000_000, "vx": 32767, "vy": -32768, "vz": 0,
                                 "hdg": round(math.degrees(-7.0 + 4 * math.pi) * 100.0)}),
        (ob.gps_raw_int(2**63, (47.4, 8.5, 9000.0), (0.1, 0.1, 0.0)), "GPS_RAW_INT",
         {"time_usec": 2**63, "lat": 474_000_000, "lon": 85_000_000, "alt": 9_000_000, "vel": 14, "cog": 0xFFFF,
          "fix_type": 3}),  # slower than 0.2 m/s: no course
        (ob.gps_raw_int(1, (47.4, 8.5, 490.0), (-3.0, 4.0, 1.0)), "GPS_RAW_INT",
         {"vel": 500, "cog": round(math.degrees(math.atan2(4.0, -3.0)) * 100.0)}),
        (ob.gps_raw_int_report(1, unknown_gps), "GPS_RAW_INT",
         {"fix_type": 0, "eph": 0xFFFF, "epv": 0xFFFF, "cog": 0xFFFF, "h_acc": 0, "v_acc": 0}),
        (ob.vfr_hud((3.0, -4.0, 0.5), -0.001, 1.5, -10.0), "VFR_HUD",
         {"groundspeed": 5.0, "airspeed": 5.0, "heading": 0, "throttle": 100, "alt": -10.0, "climb": -0.5}),
        (ob.estimator_status(0, False), "ESTIMATOR_STATUS", {"time_usec": 0, "flags": 0}),
        (ob.estimator_status(2**64 - 1, True), "ESTIMATOR_STATUS",
         {"time_usec": 2**64 - 1, "flags": ESTIMATOR_FLAGS_GOOD}),
        (ob.system_time(0, 0), "SYSTEM_TIME", {"time_unix_usec": 0, "time_boot_ms": 0}),
        (ob.debug_vect("", 0, zero3), "DEBUG_VECT", {"name": "", "time_usec": 0}),
        (ob.debug_vect("A_VERY_LONG_NAME", 1, (nan, 1.0, -1.0)), "DEBUG_VECT",
         {"name": "A_VERY_LON", "x": nan, "y": 1.0, "z": -1.0}),  # char[10]
    ]
    for frame, name, fields in cases:
        (msg,) = _decoded(frame)
        _check(msg, name, fields, system_id=7)
    # A value out of its field's range is refused (struct), not wrapped.
    with pytest.raises(struct.error):
        ob.attitude(-1, zero3, zero3)


def test_battery_status_clamps_a_current_beyond_int16_instead_of_raising() -> None:
    # BAT_I_HOVER's documented maximum (200 A) at twice the hover thrust draws ~570 A: 57,000 cA does not fit
    # BATTERY_STATUS.current_battery (int16); it is clamped, as SYS_STATUS clamps it.
    from fc.battery import Battery
    from fc.params import ALL_PARAMS

    params = {d.name: d.default for d in ALL_PARAMS}
    params["BAT_I_HOVER"] = next(d.max for d in ALL_PARAMS if d.name == "BAT_I_HOVER")
    battery = Battery(params)
    battery.update(0, 2.0)
    battery.update(1_000_000, 2.0)
    assert battery.current_a > 327.67
    decode = pm.MAVLink(None).parse_buffer
    frame = Outbox(7).battery_status(voltage_v=battery.voltage_v, current_a=battery.current_a,
                                     used_mah=battery.used_mah, remaining=battery.remaining, n_cells=4,
                                     charge_state=1)
    msg = decode(frame)[0]
    assert msg.current_battery == 32767
    assert msg.current_consumed == round(battery.used_mah) > 0
    low = Outbox(7).battery_status(voltage_v=16.0, current_a=-400.0, used_mah=0.0, remaining=0.5, n_cells=4,
                                   charge_state=1)
    assert decode(low)[0].current_battery == -32768


def test_the_wire_packers_follow_pymavlink_s_wire_order() -> None:
    # _wire_packer checks the names it is given against the layout at import; one wrong order is refused.
    from fc.mavlink.telemetry import _wire_packer

    layout = get_layout("VFR_HUD")
    with pytest.raises(AssertionError, match="wire order"):
        _wire_packer(layout, *layout.fieldnames)  # definition order, not wire order
    assert _wire_packer(layout, *layout.wire_fieldnames) == layout.packer.pack
