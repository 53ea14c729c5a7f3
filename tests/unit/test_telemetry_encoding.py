"""fc's telemetry encoding held to the previous one, byte for byte: ``fc.mavlink.telemetry.Outbox`` (wire-order
packers) and ``fc.mavlink.assembly.stream_frame`` (a builder per stream) against the code they replaced (below,
as it was: every message through ``MessageLayout.pack_fields``, the streams in one chain of comparisons), for the
snapshots of a core on the ground, flying, with and without a GPS receiver, and with no plant state yet.
"""

from __future__ import annotations

import math
import struct
import time
from collections.abc import Sequence
from types import SimpleNamespace
from typing import Any

import pytest

from fc.config import load_config
from fc.health import Sensors
from fc.mavlink import telemetry as tm
from fc.mavlink.assembly import PER_LINK, stream_frame, stream_frames
from fc.mavlink.telemetry import (
    _ATTITUDE,
    _ATTITUDE_QUATERNION,
    _ATTITUDE_TARGET,
    _AUTOPILOT_VERSION,
    _BATTERY_STATUS,
    _COMMAND_ACK,
    _DEBUG_VECT,
    _ESTIMATOR_STATUS,
    _EXTENDED_SYS_STATE,
    _GLOBAL_POSITION_INT,
    _GPS_GLOBAL_ORIGIN,
    _GPS_RAW_INT,
    _HEARTBEAT,
    _HOME_POSITION,
    _LOCAL_POSITION_NED,
    _NAMED_VALUE_INT,
    _PING,
    _POSITION_TARGET_LOCAL_NED,
    _STATUSTEXT,
    _SYS_STATUS,
    _SYSTEM_TIME,
    _TIMESYNC,
    _VFR_HUD,
    CAPABILITIES,
    ESTIMATOR_FLAGS_GOOD,
    FLIGHT_SW_VERSION,
    GPS_EPH,
    GPS_EPV,
    GPS_FIX_3D,
    GPS_H_ACC_MM,
    GPS_SATELLITES,
    GPS_V_ACC_MM,
    MAV_AUTOPILOT_PX4,
    MAV_COMP_ID_AUTOPILOT1,
    MAV_TYPE_QUADROTOR,
    MAVLINK_VERSION,
    STATUSTEXT_MAX,
    Outbox,
    Vec3,
    _i16,
    time_boot_ms,
)
from fc.vehicle import Vehicle
from mavlean import Encoder, Parser, get_layout
from mavlean.codec import MSG_ID_ODOMETRY
from sitl_common import frames, plantlink

GpsReport = plantlink.GpsReport


# ---- the reference: the previous encoding, as it was ------------------------------------------------------------
class ReferenceOutbox:
    """fc.mavlink.telemetry.Outbox before the wire-order packers (every message through pack_fields)."""

    __slots__ = ("_att_id", "_enc", "_frame", "_lpos_id", "_pack_att", "_pack_lpos")

    def __init__(self, system_id: int, component_id: int = MAV_COMP_ID_AUTOPILOT1) -> None:
        self._enc = Encoder(system_id, component_id)
        self._frame = self._enc.encode_payload
        self._pack_att = _ATTITUDE.pack_fields
        self._pack_lpos = _LOCAL_POSITION_NED.pack_fields
        self._att_id = _ATTITUDE.msg_id
        self._lpos_id = _LOCAL_POSITION_NED.msg_id

    @property
    def encoder(self) -> Encoder:
        return self._enc

    def heartbeat(self, *, base_mode: int, custom_mode: int, system_status: int,
                  mav_type: int = MAV_TYPE_QUADROTOR, autopilot: int = MAV_AUTOPILOT_PX4) -> bytes:
        payload = _HEARTBEAT.pack_fields(mav_type, autopilot, base_mode, custom_mode, system_status, MAVLINK_VERSION)
        return self._frame(_HEARTBEAT.msg_id, payload)

    def attitude_position(self, ms: int, att_ned: Vec3, rates_frd: Vec3, pos_ned: Vec3, vel_ned: Vec3) -> bytes:
        """ATTITUDE (NED roll/pitch/yaw, FRD body rates) + LOCAL_POSITION_NED, one datagram."""
        frame = self._frame
        att = frame(self._att_id, self._pack_att(ms, att_ned[0], att_ned[1], att_ned[2],
                                                 rates_frd[0], rates_frd[1], rates_frd[2]))
        lpos = frame(self._lpos_id, self._pack_lpos(ms, pos_ned[0], pos_ned[1], pos_ned[2],
                                                    vel_ned[0], vel_ned[1], vel_ned[2]))
        return att + lpos

    def statustext(self, severity: int, text: str) -> bytes:
        data = text.encode("ascii", "replace")[:STATUSTEXT_MAX]
        return self._frame(_STATUSTEXT.msg_id, _STATUSTEXT.pack_fields(severity, data, 0, 0))

    def named_value_int(self, ms: int, name: str, value: int) -> bytes:
        return self._frame(_NAMED_VALUE_INT.msg_id, _NAMED_VALUE_INT.pack_fields(ms, name.encode()[:10], value))

    def command_ack(self, command: int, result: int, target_system: int, target_component: int) -> bytes:
        payload = _COMMAND_ACK.pack_fields(command, result, 0, 0, target_system, target_component)
        return self._frame(_COMMAND_ACK.msg_id, payload)

    def attitude(self, ms: int, att_ned: Vec3, rates_frd: Vec3) -> bytes:
        return self._frame(self._att_id, self._pack_att(ms, att_ned[0], att_ned[1], att_ned[2],
                                                        rates_frd[0], rates_frd[1], rates_frd[2]))

    def local_position_ned(self, ms: int, pos_ned: Vec3, vel_ned: Vec3) -> bytes:
        return self._frame(self._lpos_id, self._pack_lpos(ms, pos_ned[0], pos_ned[1], pos_ned[2],
                                                          vel_ned[0], vel_ned[1], vel_ned[2]))

    def attitude_quaternion(self, ms: int, q: tuple[float, float, float, float], rates_frd: Vec3) -> bytes:
        payload = _ATTITUDE_QUATERNION.pack_fields(ms, q[0], q[1], q[2], q[3], rates_frd[0], rates_frd[1],
                                                   rates_frd[2], (0.0, 0.0, 0.0, 0.0))
        return self._frame(_ATTITUDE_QUATERNION.msg_id, payload)

    def sys_status(self, sensors: Sensors, *, errors_comm: int,
                   battery: tuple[float, float, float] | None = None) -> bytes:
        present, enabled, health = sensors.present, sensors.enabled, sensors.health
        mv, ca, rem = (0xFFFF, -1, -1) if battery is None else (
            min(0xFFFE, round(battery[0] * 1000.0)), min(32767, round(battery[1] * 100.0)), round(battery[2] * 100))
        payload = _SYS_STATUS.pack_fields(present, enabled, health, 0, mv, ca, rem, 0, min(errors_comm, 0xFFFF),
                                          0, 0, 0, 0, sensors.present_extended, sensors.enabled_extended,
                                          sensors.health_extended)
        return self._frame(_SYS_STATUS.msg_id, payload)

    def extended_sys_state(self, landed_state: int) -> bytes:
        return self._frame(_EXTENDED_SYS_STATE.msg_id, _EXTENDED_SYS_STATE.pack_fields(0, landed_state))

    def position_target_local_ned(self, ms: int, pos: Vec3, vel: Vec3, acc: Vec3, yaw: float, yaw_rate: float,
                                  type_mask: int = 0) -> bytes:
        payload = _POSITION_TARGET_LOCAL_NED.pack_fields(ms, 1, type_mask, pos[0], pos[1], pos[2], vel[0], vel[1],
                                                         vel[2], acc[0], acc[1], acc[2], yaw, yaw_rate)
        return self._frame(_POSITION_TARGET_LOCAL_NED.msg_id, payload)

    def attitude_target(self, ms: int, q: tuple[float, float, float, float], thrust: float) -> bytes:
        payload = _ATTITUDE_TARGET.pack_fields(ms, 7, q, 0.0, 0.0, 0.0, thrust)  # body rates not used
        return self._frame(_ATTITUDE_TARGET.msg_id, payload)

    def home_position(self, t_us: int, home_ned: Vec3, geo: Vec3) -> bytes:
        """Home: local (NED, m) and geodetic (lat, lon deg, alt m AMSL)."""
        payload = _HOME_POSITION.pack_fields(round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0),
                                             home_ned[0], home_ned[1], home_ned[2], (1.0, 0.0, 0.0, 0.0), 0.0, 0.0,
                                             0.0, t_us)
        return self._frame(_HOME_POSITION.msg_id, payload)

    def global_position_int(self, ms: int, geo: Vec3, rel_alt_m: float, vel_ned: Vec3, hdg_rad: float) -> bytes:
        hdg = round(math.degrees(hdg_rad) % 360.0 * 100.0) % 36000
        payload = _GLOBAL_POSITION_INT.pack_fields(
            ms, round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0), round(rel_alt_m * 1000.0),
            _i16(vel_ned[0] * 100.0), _i16(vel_ned[1] * 100.0), _i16(vel_ned[2] * 100.0), hdg)
        return self._frame(_GLOBAL_POSITION_INT.msg_id, payload)

    def gps_raw_int(self, t_us: int, geo: Vec3, vel_ned: Vec3) -> bytes:
        ground = math.hypot(vel_ned[0], vel_ned[1])
        cog = round(math.degrees(math.atan2(vel_ned[1], vel_ned[0])) % 360.0 * 100.0) % 36000 if ground > 0.2 \
            else 0xFFFF
        payload = _GPS_RAW_INT.pack_fields(
            t_us, GPS_FIX_3D, round(geo[0] * 1e7), round(geo[1] * 1e7), round(geo[2] * 1000.0), GPS_EPH, GPS_EPV,
            min(0xFFFE, round(ground * 100.0)), cog, GPS_SATELLITES, round(geo[2] * 1000.0), GPS_H_ACC_MM,
            GPS_V_ACC_MM, 100, 0, 0)
        return self._frame(_GPS_RAW_INT.msg_id, payload)

    def gps_raw_int_report(self, t_us: int, g: GpsReport) -> bytes:
        """GPS_RAW_INT of the plant's receiver (a ``plantlink.GpsReport`` of HIL_GPS): its fix type, satellites,
        position, eph/epv (cm; h_acc/v_acc the same in mm, unknown stays unknown), speed and course."""
        h_acc = 0 if g.eph == 0xFFFF else g.eph * 10
        v_acc = 0 if g.epv == 0xFFFF else g.epv * 10
        payload = _GPS_RAW_INT.pack_fields(
            t_us, g.fix_type, g.lat, g.lon, g.alt, g.eph, g.epv, g.vel, g.cog, g.satellites_visible, g.alt, h_acc,
            v_acc, 0, 0, 0)
        return self._frame(_GPS_RAW_INT.msg_id, payload)

    def gps_global_origin(self, t_us: int, origin: Vec3) -> bytes:
        payload = _GPS_GLOBAL_ORIGIN.pack_fields(round(origin[0] * 1e7), round(origin[1] * 1e7),
                                                 round(origin[2] * 1000.0), t_us)
        return self._frame(_GPS_GLOBAL_ORIGIN.msg_id, payload)

    def vfr_hud(self, vel_ned: Vec3, hdg_rad: float, throttle: float, alt_m: float) -> bytes:
        ground = math.hypot(vel_ned[0], vel_ned[1])
        payload = _VFR_HUD.pack_fields(ground, ground, round(math.degrees(hdg_rad)) % 360,
                                       max(0, min(100, round(throttle * 100.0))), alt_m, -vel_ned[2])
        return self._frame(_VFR_HUD.msg_id, payload)

    def battery_status(self, *, voltage_v: float, current_a: float, used_mah: float, remaining: float,
                       n_cells: int, charge_state: int) -> bytes:
        cell_mv = min(0xFFFE, round(voltage_v / max(1, n_cells) * 1000.0))
        cells = [cell_mv if i < n_cells else 0xFFFF for i in range(10)]
        payload = _BATTERY_STATUS.pack_fields(0, 1, 3, 0x7FFF, cells, round(current_a * 100.0), round(used_mah), -1,
                                              round(remaining * 100.0), 0, charge_state, (0, 0, 0, 0), 0, 0)
        return self._frame(_BATTERY_STATUS.msg_id, payload)

    def message(self, name: str, fields: dict) -> bytes:
        """Any message by name and fields (the mission server's answers)."""
        layout = get_layout(name)
        return self._frame(layout.msg_id, layout.pack_fields(**fields))

    def estimator_status(self, t_us: int, valid: bool) -> bytes:
        payload = _ESTIMATOR_STATUS.pack_fields(t_us, ESTIMATOR_FLAGS_GOOD if valid else 0, 0.0, 0.0, 0.0, 0.0,
                                                0.0, 0.0, 0.0, 0.0)
        return self._frame(_ESTIMATOR_STATUS.msg_id, payload)

    def system_time(self, unix_us: int, ms: int) -> bytes:
        return self._frame(_SYSTEM_TIME.msg_id, _SYSTEM_TIME.pack_fields(unix_us, ms))

    def debug_vect(self, name: str, t_us: int, v: Vec3) -> bytes:
        return self._frame(_DEBUG_VECT.msg_id, _DEBUG_VECT.pack_fields(name.encode()[:10], t_us, v[0], v[1], v[2]))

    def timesync(self, tc1: int, ts1: int) -> bytes:
        return self._frame(_TIMESYNC.msg_id, _TIMESYNC.pack_fields(tc1, ts1))

    def ping(self, time_usec: int, seq: int, target_system: int, target_component: int) -> bytes:
        return self._frame(_PING.msg_id, _PING.pack_fields(time_usec, seq, target_system, target_component))

    def autopilot_version(self, capabilities: int, uid: int) -> bytes:
        payload = _AUTOPILOT_VERSION.pack_fields(capabilities, FLIGHT_SW_VERSION, 0, 0, 0, bytes(8), bytes(8),
                                                 bytes(8), 0, 0, uid, bytes(18))
        return self._frame(_AUTOPILOT_VERSION.msg_id, payload)


def reference_stream_frame(s: Any, link: Any, msg_id: int, *, links: Sequence[Any] = ()) -> bytes:
    """One telemetry message for ``link`` from the snapshot ``s`` (or b"" if there is nothing to send: no plant
    state yet, no home); ``links``: every GCS link (SYS_STATUS counts their malformed frames)."""
    ob = link.outbox
    st, odo = s.state, s.odo
    if st is not None:  # the two most frequent streams first
        if msg_id == tm.ATTITUDE:
            return ob.attitude(time_boot_ms(s.t_us), frames.euler_enu_to_ned(st.att),
                               (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
        if msg_id == tm.LOCAL_POSITION_NED:
            return ob.local_position_ned(time_boot_ms(s.t_us), (odo.x, odo.y, odo.z), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.HEARTBEAT:
        return ob.heartbeat(base_mode=s.base_mode, custom_mode=s.custom_mode, system_status=s.system_status)
    if msg_id == tm.AUTOPILOT_VERSION:
        return ob.autopilot_version(CAPABILITIES, link.system_id)
    t = s.t_us
    ms = time_boot_ms(t)
    if msg_id == tm.SYS_STATUS:
        return ob.sys_status(s.sensors, errors_comm=sum(x.malformed for x in links),
                             battery=(s.battery_voltage_v, s.battery_current_a, s.battery_remaining))
    if msg_id == tm.EXTENDED_SYS_STATE:
        return ob.extended_sys_state(s.landed_state)
    if msg_id == tm.MISSION_CURRENT:
        return ob.message("MISSION_CURRENT", s.mission)
    if msg_id == tm.BATTERY_STATUS:
        return ob.battery_status(voltage_v=s.battery_voltage_v, current_a=s.battery_current_a,
                                 used_mah=s.battery_used_mah, remaining=s.battery_remaining, n_cells=s.battery_cells,
                                 charge_state=s.battery_level)
    if msg_id == tm.GPS_GLOBAL_ORIGIN:
        return ob.gps_global_origin(t, s.geo.origin)
    if msg_id == tm.ESTIMATOR_STATUS:
        return ob.estimator_status(t, s.state is not None)
    if msg_id == tm.SYSTEM_TIME:
        return ob.system_time(int(time.time() * 1e6), ms)
    if msg_id == tm.HOME_POSITION:
        home = s.home_enu
        return b"" if home is None else ob.home_position(t, frames.enu_to_ned(home), s.geo.to_geodetic(home))
    if msg_id == tm.POSITION_TARGET_LOCAL_NED:
        sp = s.setpoint
        return ob.position_target_local_ned(ms, frames.enu_to_ned(sp.pos), frames.enu_to_ned(sp.vel),
                                            frames.enu_to_ned(sp.acc), frames.yaw_enu_to_ned(sp.yaw_rad),
                                            frames.yaw_rate_ned_to_enu(sp.yaw_rate_radps))
    if msg_id == tm.ATTITUDE_TARGET:
        roll, pitch, yaw = frames.euler_enu_to_ned(s.att_ref_rad)
        return ob.attitude_target(ms, frames.quat_from_euler(roll, pitch, yaw), s.thrust)
    if msg_id == tm.DEBUG_VECT:
        d = s.disturbance_estimates
        return (ob.debug_vect(tm.ESO_DXYZ, t, frames.enu_to_ned((d[0], d[1], d[2])))
                + ob.debug_vect(tm.ESO_DRPY, t, (d[3], -d[4], -d[5])))
    if st is None or odo is None:  # the messages below describe the plant state: none before the first
        return b""
    if msg_id == tm.ATTITUDE_QUATERNION:
        q = odo.q
        return ob.attitude_quaternion(ms, (q[0], q[1], q[2], q[3]), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
    if msg_id == tm.GLOBAL_POSITION_INT:
        home_z = s.home_enu[2] if s.home_enu is not None else 0.0
        return ob.global_position_int(ms, s.geo.to_geodetic(st.pos), st.pos[2] - home_z,
                                      (odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]))
    if msg_id == tm.GPS_RAW_INT:
        if s.gps is not None:  # simlink's receiver (HIL_GPS); without one, a fix made of the state
            return ob.gps_raw_int_report(t, s.gps)
        return ob.gps_raw_int(t, s.geo.to_geodetic(st.pos), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.VFR_HUD:
        return ob.vfr_hud((odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]), s.thrust,
                          s.geo.origin[2] + st.pos[2])
    return b""


# ---- the tests ---------------------------------------------------------------------------------------------------
STATE = (0.5, -1.0, 2.0, 0.1, -0.2, 0.3, 0.05, -0.02, 0.4, 0.01, 0.02, -0.03)
# ALTITUDE and CURRENT_MODE came after that encoding (tests/unit/test_vehicle.py decodes them with pymavlink).
STREAMS = sorted((set(tm.API_RATES_HZ) | set(tm.GCS_RATES_HZ) | {tm.AUTOPILOT_VERSION, 12_345})
                 - {tm.ALTITUDE, tm.CURRENT_MODE})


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
    flying = ground._replace(armed=True, base_mode=157, custom_mode=6 << 16, system_status=4, landed_state=2,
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
    monkeypatch.setattr(time, "time", lambda: 1_765_000_000.123456)  # SYSTEM_TIME's unix time, the same for both


def test_every_stream_of_every_snapshot_is_the_previous_encoding_byte_for_byte() -> None:
    new = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=3)
    ref = SimpleNamespace(outbox=ReferenceOutbox(1), system_id=1, malformed=3)
    sent = 0
    for s in _snapshots():
        for msg_id in STREAMS:
            got = stream_frame(s, new, msg_id, links=[new])
            assert got == reference_stream_frame(s, ref, msg_id, links=[ref]), (msg_id, s.armed, s.state is None)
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


def test_the_outbox_methods_are_the_previous_encoding_on_edge_values() -> None:
    new, ref = Outbox(7), ReferenceOutbox(7)
    nan, inf = math.nan, math.inf
    zero3 = (0.0, 0.0, 0.0)
    cases: list[tuple[str, tuple, dict]] = [
        ("heartbeat", (), {"base_mode": 0, "custom_mode": 0, "system_status": 0}),  # all zeros: truncated to 1 byte
        ("heartbeat", (), {"base_mode": 255, "custom_mode": 0xFFFFFFFF, "system_status": 8, "mav_type": 6,
                           "autopilot": 8}),
        ("attitude", (0, zero3, zero3), {}),
        ("attitude", (0xFFFFFFFF, (nan, inf, -inf), (1e-45, -0.0, 3.4e38)), {}),
        ("local_position_ned", (5, (1.0, -2.0, 3.0), zero3), {}),
        ("attitude_quaternion", (9, (1.0, 0.0, 0.0, 0.0), zero3), {}),
        ("sys_status", (Sensors(0, 0, 0),), {"errors_comm": 70_000, "battery": None}),
        ("sys_status", (Sensors(0xFFFFFFFF, 0x80000001, 0x10000020, 1, 1, 1),), {"errors_comm": 0,
                                                                               "battery": (80.0, 500.0, 1.0)}),
        ("extended_sys_state", (0,), {}),
        ("position_target_local_ned", (1, (1.0, 2.0, 3.0), zero3, zero3, 0.0, 0.0), {"type_mask": 0xFFFF}),
        ("position_target_local_ned", (1, zero3, zero3, zero3, 0.0, 0.0), {}),
        ("attitude_target", (3, (0.0, 0.0, 0.0, 0.0), 0.0), {}),
        ("global_position_int", (1, (-89.9, -179.9, -400.0), -1e3, (400.0, -400.0, 0.004), -7.0), {}),
        ("gps_raw_int", (2**63, (47.4, 8.5, 9000.0), (0.1, 0.1, 0.0)), {}),
        ("gps_raw_int", (1, (47.4, 8.5, 490.0), (-3.0, 4.0, 1.0)), {}),
        ("gps_raw_int_report", (1, GpsReport(1, 0, 0, 0, 0, 0xFFFF, 0xFFFF, 0, 0, 0, 0, 0xFFFF, 0)), {}),
        ("vfr_hud", ((0.0, 0.0, 0.0), -0.001, 1.5, -10.0), {}),
        ("estimator_status", (0, False), {}),
        ("estimator_status", (2**64 - 1, True), {}),
        ("system_time", (0, 0), {}),
        ("debug_vect", ("", 0, zero3), {}),
        ("debug_vect", ("A_VERY_LONG_NAME", 1, (nan, 1.0, -1.0)), {}),
    ]
    for name, args, kwargs in cases:
        assert getattr(new, name)(*args, **kwargs) == getattr(ref, name)(*args, **kwargs), (name, args, kwargs)
    # Values out of a field's range: both refuse them the same way (struct).
    for outbox in (new, ref):
        with pytest.raises(struct.error):
            outbox.attitude(-1, zero3, zero3)


def test_battery_status_clamps_a_current_beyond_int16_instead_of_raising() -> None:
    # BAT_I_HOVER's documented maximum (200 A) at twice the hover thrust draws ~570 A: 57,000 cA does not fit
    # BATTERY_STATUS.current_battery (int16); it is clamped, as SYS_STATUS clamps it.
    from pymavlink.dialects.v20 import common as pm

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
