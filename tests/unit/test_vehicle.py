"""The vehicle core (fc.vehicle) without sockets, on a fake clock: the paper's plant (simlink's model, RK4 at the
exchange rate, the ground plane) stepped in the loop, simulated time and wall time passed in by the test."""

from __future__ import annotations

import itertools
import math
from types import SimpleNamespace
from typing import Any

import pytest
from reference.sim import Simulator

from fc.commander import (
    LAND,
    LOITER,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MISSION,
    OFFBOARD,
    POSCTL,
    RTL,
    TAKEOFF,
    px4_custom_mode,
)
from fc.config import load_config
from fc.mavlink.gcs import Command, MissionRequest, ModeRequest, PositionTarget
from fc.mission import MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_MISSION_TYPE_MISSION, MissionItem
from fc.navigator.modes import HoldTask, OffboardTask
from fc.params import ParamStore
from fc.replies import Ack, Heartbeat, Messages, Text
from fc.setpoint import local_ned_values
from fc.vehicle import Vehicle
from simlink.plant import VehicleParams
from simlink.world.contact import apply_ground
from sitl_common.plantlink import PlantState

EXCHANGE_HZ = 500
STEP_US = 1_000_000 // EXCHANGE_HZ
GCS = dict(src_system=255, src_component=190)
ADDR = ("127.0.0.1", 14550)
MSG_ID_MISSION_COUNT = 44
MSG_ID_MISSION_ITEM_INT = 73
MAV_CMD_NAV_WAYPOINT = 16
POS_ONLY = 0b0000_1111_1111_1000  # SET_POSITION_TARGET_LOCAL_NED: position (and yaw rate ignored)
POS_YAW = 0b0000_1001_1111_1000  # position + yaw


class Bench:
    """The core in the loop with the plant; ``wall_rate`` wall seconds pass per simulated second (0: frozen)."""

    def __init__(self, params: dict[str, float] | None = None, *, wall_rate: float = 1.0) -> None:
        config = load_config()
        store = ParamStore(config)
        for name, value in (params or {}).items():
            ok, why = store.set(name, value)
            assert ok, why
        self.v = Vehicle(store.to_config(), param_store=store)
        self.vp = VehicleParams()
        self.sim = Simulator(params=self.vp, physics_hz=EXCHANGE_HZ, compiled=False)  # on the ground at the origin
        self.sim.release()
        self.t_us = 1_000_000
        self.wall_s = 500.0
        self.wall_rate = wall_rate
        self.replies: list[Any] = []
        self.stream: dict[str, float] | None = None  # offboard setpoint fields sent at 50 Hz while set
        self.v.plant_link(True, first=True)
        self.step()  # a first state: home, a valid estimate

    # ---- the loop ----------------------------------------------------------------------------------------------
    def step(self) -> None:
        s = self.sim.state
        t = self.t_us
        if self.stream is not None and t % 20_000 == 0:
            self.send(PositionTarget(local_ned_values({"time_boot_ms": 0, **self.stream}), 255, ADDR))
        st = PlantState(t, (s[0], s[1], s[2]), (s[6], s[7], s[8]), (s[3], s[4], s[5]), (s[9], s[10], s[11]))
        self.v.on_state(t, st)
        self.v.after_state(t, wall_s=self.wall_s)
        self.replies += self.v.take_replies()
        self.sim.step(self.v.controls)
        self.sim.state, _ = apply_ground(self.sim.state, self.sim.applied, params=self.vp)
        self.t_us += STEP_US
        self.wall_s += STEP_US * 1e-6 * self.wall_rate

    def run(self, seconds: float, until: Any = None) -> float:
        """Step for ``seconds`` of simulated time or until ``until()``; the simulated seconds it took."""
        t0 = self.t_us
        for _ in range(round(seconds * EXCHANGE_HZ)):
            self.step()
            if until is not None and until():
                break
        return (self.t_us - t0) * 1e-6

    # ---- requests ----------------------------------------------------------------------------------------------
    def send(self, req: Any) -> list[Any]:
        out = list(self.v.handle(req, link="gcs", wall_s=self.wall_s))
        self.replies += out
        return out

    def command(self, command: int, *params: float) -> int:
        p = (*params, *(0.0,) * (7 - len(params)))
        acks = [r for r in self.send(Command(command, p, 255, 190, ADDR)) if isinstance(r, Ack)]
        assert len(acks) == 1 and acks[0].command == command and acks[0].link == "gcs"
        return acks[0].result

    def set_mode(self, mode: tuple[int, int]) -> int:
        req = ModeRequest(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, px4_custom_mode(*mode), 255, 190, ADDR)
        (ack,) = [r for r in self.send(req) if isinstance(r, Ack)]
        return ack.result

    def arm(self) -> None:
        assert self.command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV_RESULT_ACCEPTED

    def take_off(self) -> None:
        self.arm()
        assert self.command(MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 7) == MAV_RESULT_ACCEPTED
        self.run(10.0, until=lambda: self.v.commander.mode == LOITER)
        assert self.v.commander.mode == LOITER and abs(self.pos[2] - 2.5) < 0.15

    # ---- what the test reads ---------------------------------------------------------------------------------
    @property
    def pos(self) -> tuple[float, float, float]:
        s = self.sim.state
        return (s[0], s[1], s[2])

    def texts(self) -> list[str]:
        return [r.text for r in self.replies if isinstance(r, Text)]

    def messages(self, name: str) -> list[dict[str, Any]]:
        return [m.fields for r in self.replies if isinstance(r, Messages) for m in r.msgs if m.name == name]


def offboard_stream(x_n: float, y_e: float, z_d: float) -> dict[str, float]:
    return {"coordinate_frame": 1, "type_mask": POS_ONLY, "x": x_n, "y": y_e, "z": z_d, "vx": 0.0, "vy": 0.0,
            "vz": 0.0, "afx": 0.0, "afy": 0.0, "afz": 0.0, "yaw": 0.0, "yaw_rate": 0.0}


def fly_offboard(bench: Bench) -> None:
    """Stream a setpoint 3 m up (NED 2 m north, 1 m east), enter OFFBOARD, arm, fly there."""
    bench.stream = offboard_stream(2.0, 1.0, -3.0)
    bench.run(0.2)
    assert bench.set_mode(OFFBOARD) == MAV_RESULT_ACCEPTED
    bench.arm()
    bench.run(8.0)


def test_offboard_setpoint_stream_flies_the_vehicle_there_through_on_state() -> None:
    b = Bench()
    assert b.v.status().landed_state == MAV_LANDED_STATE_ON_GROUND
    fly_offboard(b)
    e, n, u = b.pos
    assert (e, n, u) == pytest.approx((1.0, 2.0, 3.0), abs=0.05)  # ENU of NED (2, 1, -3)
    status = b.v.status()
    assert status.armed and status.mode == OFFBOARD and isinstance(b.v.navigator.task, OffboardTask)
    assert status.landed_state == MAV_LANDED_STATE_IN_AIR
    assert status.setpoint.pos == pytest.approx((1.0, 2.0, 3.0))
    hover = b.vp.gravity_mps2 / b.v.cascade.config.limits.thrust_max_mps2
    assert status.controls[0] == pytest.approx(hover, rel=0.05)  # the normalised thrust holding it up
    assert any(isinstance(r, Heartbeat) for r in b.replies)  # arm and mode changes announced at once


def test_a_snapshot_without_the_sensor_masks_is_the_full_snapshot_but_for_them() -> None:
    b = Bench()
    full, lean = b.v.status(), b.v.status(sensors=False)
    assert full.sensors is not None and lean.sensors is None
    assert lean._replace(sensors=full.sensors) == full


@pytest.mark.parametrize(("action", "then"), [(4, LAND), (5, LOITER)])
def test_offboard_loss_holds_com_fail_act_t_then_does_com_obl_rc_act(action: int, then: tuple[int, int]) -> None:
    b = Bench({"COM_OBL_RC_ACT": action, "COM_OF_LOSS_T": 0.5, "COM_FAIL_ACT_T": 1.0})
    fly_offboard(b)
    b.stream = None
    lost_after = b.run(3.0, until=lambda: b.v.commander.failsafe is not None)
    assert lost_after == pytest.approx(0.52, abs=0.03)  # COM_OF_LOSS_T, checked at 50 Hz
    assert b.v.commander.mode == LOITER and "offboard setpoints lost" in " ".join(b.texts())
    assert isinstance(b.v.navigator.task, HoldTask)
    held = b.run(3.0, until=lambda: b.v.commander.mode != LOITER)
    if then == LOITER:
        assert held == pytest.approx(3.0, abs=0.01) and b.v.commander.mode == LOITER  # hold is the action
        assert b.pos == pytest.approx((1.0, 2.0, 3.0), abs=0.1)
    else:
        assert held == pytest.approx(1.0, abs=0.03) and b.v.commander.mode == then


def test_offboard_loss_needs_the_wall_clock_too() -> None:
    """A simulation far faster than real time: no wall time passes, so the stream is not declared lost."""
    b = Bench({"COM_OF_LOSS_T": 0.5}, wall_rate=0.0)
    fly_offboard(b)
    b.stream = None
    b.run(2.0)
    assert b.v.commander.failsafe is None and b.v.commander.mode == OFFBOARD


def test_gcs_loss_after_com_dl_loss_t_does_nav_dll_act_return() -> None:
    b = Bench({"NAV_DLL_ACT": 2, "COM_DL_LOSS_T": 5, "COM_FAIL_ACT_T": 0.5, "RTL_RETURN_ALT": 4.0,
               "RTL_DESCEND_ALT": 3.0})
    b.v.gcs_heartbeat(wall_s=b.wall_s)
    heard_us = b.t_us
    b.take_off()
    b.run(10.0, until=lambda: b.v.commander.failsafe is not None)
    assert b.v.commander.failsafe == "GCS link lost"
    assert (b.t_us - STEP_US - heard_us) * 1e-6 == pytest.approx(5.0, abs=0.03)  # COM_DL_LOSS_T, at 50 Hz
    assert b.v.commander.mode == LOITER  # holding COM_FAIL_ACT_T first
    held = b.run(2.0, until=lambda: b.v.commander.mode == RTL)
    assert b.v.commander.mode == RTL and held == pytest.approx(0.5, abs=0.03)
    back = b.v.gcs_heartbeat(wall_s=b.wall_s)  # the GCS is back: the return carries on (acting, not holding)
    assert b.v.commander.mode == RTL and "GCS connection regained" in [r.text for r in back if isinstance(r, Text)]


def test_takeoff_completes_to_a_hold_at_mis_takeoff_alt() -> None:
    b = Bench()
    b.arm()
    assert b.command(MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 7) == MAV_RESULT_ACCEPTED
    assert b.v.commander.mode == TAKEOFF
    took = b.run(10.0, until=lambda: b.v.commander.mode == LOITER)
    assert 2.5 / 1.5 < took < 4.0  # MIS_TAKEOFF_ALT 2.5 m at MPC_TKO_SPEED 1.5 m/s, then within 0.1 m
    task = b.v.navigator.task
    assert isinstance(task, HoldTask) and task.sp is not None and task.sp.pos[2] == pytest.approx(2.5)
    b.run(3.0)
    assert b.pos == pytest.approx((0.0, 0.0, 2.5), abs=0.05)
    assert "Takeoff complete: AUTO.LOITER" in b.texts()


@pytest.mark.parametrize(("param7", "up_m", "severity"), [(2.0, 2.5, 2), (488.0 + 2.45, 2.5, None),
                                                           (math.nan, 2.5, 6), (488.0 + 4.0, 4.0, None)])
def test_takeoff_altitude_below_home_plus_mis_takeoff_alt_is_raised_to_it(param7: float, up_m: float,
                                                                          severity: int | None) -> None:
    """PX4's rule: NAV_TAKEOFF param7 is AMSL (home 488 m); below home + MIS_TAKEOFF_ALT (2.5 m) it is raised to
    it with "Using minimum takeoff altitude" (critical if more than 0.1 m below; information when no altitude was
    given) and the vehicle flies there, armed, instead of landing at once."""
    b = Bench()
    b.arm()
    assert b.command(MAV_CMD_NAV_TAKEOFF, math.nan, math.nan, math.nan, math.nan, math.nan, math.nan,
                     param7) == MAV_RESULT_ACCEPTED
    b.run(10.0, until=lambda: b.v.commander.mode == LOITER)
    assert b.v.commander.mode == LOITER and b.v.commander.armed
    b.run(2.0)
    assert b.pos[2] == pytest.approx(up_m, abs=0.05)
    notes = [r for r in b.replies if isinstance(r, Text) and r.text.startswith("Using minimum takeoff altitude")]
    if severity is None:
        assert notes == []
    else:
        assert [(r.severity, r.text) for r in notes] == [(severity, "Using minimum takeoff altitude: 2.50 m")]


def test_targets_no_trajectory_reaches_are_refused_and_the_hold_flies_on() -> None:
    """A DO_REPOSITION or NAV_TAKEOFF 1e15 m up, or at 1e-9 m/s, has no jerk-limited leg (Ruckig fails): each is
    denied with its reason (as is a speed above MPC_XY_CRUISE's 20 m/s), and the vehicle keeps holding where it was
    (the cascade ticks on)."""
    b = Bench()
    b.take_off()
    lat, lon = b.v.geo.origin[0], b.v.geo.origin[1]
    MAV_CMD_DO_REPOSITION, MAV_RESULT_DENIED = 192, 2
    assert b.command(MAV_CMD_DO_REPOSITION, -1.0, 0.0, 0.0, math.nan, lat, lon, 1e15) == MAV_RESULT_DENIED
    assert b.command(MAV_CMD_DO_REPOSITION, 1e-9, 0.0, 0.0, math.nan, lat + 0.01, lon, 500.0) == MAV_RESULT_DENIED
    assert b.command(MAV_CMD_DO_REPOSITION, 1e30, 0.0, 0.0, math.nan, lat + 0.01, lon, 500.0) == MAV_RESULT_DENIED
    assert b.command(MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 6, 1e15) == MAV_RESULT_DENIED
    # (STATUSTEXT carries 50 characters: each reason fits)
    assert b.texts()[-4:] == ["Reposition denied: altitude beyond +-100 km", "Reposition denied: speed below 0.5 m/s",
                              "Reposition denied: speed above 20 m/s", "Takeoff denied: altitude beyond +-100 km"]
    b.run(2.0)
    assert b.v.commander.mode == LOITER and b.pos == pytest.approx((0.0, 0.0, 2.5), abs=0.1)


def test_land_then_the_land_detector_disarms_after_com_disarm_land() -> None:
    b = Bench({"COM_DISARM_LAND": 1.0})
    b.take_off()
    assert b.command(MAV_CMD_NAV_LAND) == MAV_RESULT_ACCEPTED and b.v.commander.mode == LAND
    b.run(15.0, until=lambda: b.v.failsafe.landed_since is not None)
    landed_us = b.v.failsafe.landed_since
    assert landed_us is not None and abs(b.pos[2]) < 0.01
    b.run(3.0, until=lambda: not b.v.commander.armed)
    assert not b.v.commander.armed and b.v.commander.mode == LOITER
    assert (b.t_us - STEP_US - landed_us) * 1e-6 == pytest.approx(1.0, abs=0.03)  # COM_DISARM_LAND, at 50 Hz
    assert "Disarmed: landed" in b.texts()
    b.step()  # the next state is answered with zero controls, disarmed
    assert not b.v.armed and b.v.status().controls == (0.0, 0.0, 0.0, 0.0)


def upload(b: Bench, items: list[MissionItem]) -> None:
    def req(msg_id: int, **fields: Any) -> MissionRequest:
        return MissionRequest(msg_id, SimpleNamespace(**{"mission_type": MAV_MISSION_TYPE_MISSION, **fields}), 255,
                              190, ADDR)

    b.send(req(MSG_ID_MISSION_COUNT, count=len(items)))
    for it in items:
        b.send(req(MSG_ID_MISSION_ITEM_INT, **it.wire()))
    assert [f["type"] for f in b.messages("MISSION_ACK")] == [0]  # MAV_MISSION_ACCEPTED
    assert len(b.v.missions.items) == len(items)


def test_a_mission_of_three_waypoints_is_flown_through_on_state_reaching_each_item() -> None:
    b = Bench()
    geo = b.v.geo
    points = [(8.0, 0.0), (8.0, 6.0), (0.0, 6.0)]  # ENU east, north (m)
    items = [MissionItem(0, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, math.nan),
                         0.0, 0.0, 3.0)]  # lat/lon 0: here
    for seq, (e, n) in enumerate(points, start=1):
        lat, lon, _ = geo.to_geodetic((e, n, 0.0))
        items.append(MissionItem(seq, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_WAYPOINT,
                                 (0.0, 0.5, 0.0, math.nan), lat, lon, 3.0))
    upload(b, items)
    assert b.set_mode(MISSION) == MAV_RESULT_ACCEPTED
    b.arm()
    b.run(40.0, until=lambda: len(b.messages("MISSION_ITEM_REACHED")) == 4)
    assert [f["seq"] for f in b.messages("MISSION_ITEM_REACHED")] == [0, 1, 2, 3]
    assert b.pos == pytest.approx((0.0, 6.0, 3.0), abs=0.5)  # within the items' acceptance radius (0.5 m)
    assert "Mission finished" in b.texts()


def test_rtl_climbs_returns_home_and_lands() -> None:
    b = Bench({"RTL_RETURN_ALT": 4.0, "RTL_DESCEND_ALT": 2.0, "COM_DISARM_LAND": 0.5})
    fly_offboard(b)  # 2.2 m from home at 3 m
    assert b.command(MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV_RESULT_ACCEPTED and b.v.commander.mode == RTL
    top = 0.0

    def disarmed() -> bool:
        nonlocal top
        top = max(top, b.pos[2])
        return not b.v.commander.armed

    b.run(30.0, until=disarmed)
    assert not b.v.commander.armed
    assert top == pytest.approx(4.0, abs=0.2)  # climbed to RTL_RETURN_ALT first
    assert math.hypot(b.pos[0], b.pos[1]) < 0.3 and abs(b.pos[2]) < 0.01  # landed at home


def test_plant_link_lost_while_armed_then_back_lands_the_vehicle() -> None:
    b = Bench()
    b.take_off()
    b.v.plant_link(False)  # the shell saw no state for LINK_TIMEOUT_S (wall)
    assert "plant link lost: armed, nothing to fly" in [r.text for r in b.v.take_replies() if isinstance(r, Text)]
    b.v.plant_link(True)  # states again: the failsafe is decided now, applied after the next state's reply
    assert b.v.commander.failsafe == "plant link was lost" and b.v.pending
    b.step()
    assert not b.v.pending and isinstance(b.v.navigator.task, HoldTask)
    b.run(8.0, until=lambda: b.v.commander.mode == LAND)
    assert b.v.commander.mode == LAND  # after COM_FAIL_ACT_T of hold
    assert b.pos == pytest.approx((0.0, 0.0, 2.5), abs=0.1)  # it held where it was
    b.run(15.0, until=lambda: not b.v.commander.armed)  # then it lands there and the land detector disarms it
    assert not b.v.commander.armed and abs(b.pos[2]) < 0.01 and math.hypot(b.pos[0], b.pos[1]) < 0.1


def _decode(frame: bytes) -> Any:
    from pymavlink.dialects.v20 import common as mavlink

    (msg,) = mavlink.MAVLink(None).parse_buffer(frame)
    return msg


def test_telemetry_is_built_from_the_status_snapshot_and_says_what_it_says() -> None:
    from fc.mavlink import telemetry as tm
    from fc.mavlink.assembly import stream_frame
    from fc.mavlink.telemetry import Outbox

    b = Bench()
    link = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=0)
    seen = []
    b.arm()
    assert b.command(MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 7) == MAV_RESULT_ACCEPTED
    for _ in range(3):  # taking off, holding after it, landing
        b.run(0.6)
        s = b.v.status()
        hb = _decode(stream_frame(s, link, tm.HEARTBEAT, links=[link]))
        ext = _decode(stream_frame(s, link, tm.EXTENDED_SYS_STATE, links=[link]))
        sys_status = _decode(stream_frame(s, link, tm.SYS_STATUS, links=[link]))
        cur = _decode(stream_frame(s, link, tm.MISSION_CURRENT, links=[link]))
        assert (hb.custom_mode, hb.base_mode, hb.system_status) == (s.custom_mode, s.base_mode, s.system_status)
        assert hb.custom_mode == px4_custom_mode(*s.mode) and bool(hb.base_mode & 128) == s.armed
        assert ext.landed_state == s.landed_state
        assert sys_status.voltage_battery == round(s.battery_voltage_v * 1000)
        assert sys_status.battery_remaining == round(s.battery_remaining * 100)
        assert cur.seq == s.mission["seq"]
        seen.append((s.mode, s.landed_state, s.task))
        # Every field by name is the core's own (the snapshot is built positionally).
        v, cmd = b.v, b.v.commander
        assert len(s) == len(type(s)._fields)
        assert (s.t_us, s.armed, s.mode_name, s.failsafe, s.t_arm_us, s.setpoint, s.controls, s.home_enu) == \
            (v.t_now, cmd.armed, cmd.mode_name, cmd.failsafe, v.t_arm, v.sp, v.controls, v.home)
        assert (s.state, s.pos_enu, s.odo, s.gps, s.geo, s.healthy) == (v.st, v.st.pos, v.odo, v.gps, v.geo, True)
        assert (s.battery_current_a, s.battery_used_mah, s.battery_level, s.battery_cells) == \
            (v.battery.current_a, v.battery.used_mah, v.battery.level, 4)
        assert s.att_ref_rad == v.cascade.att_ref and s.disturbance_estimates == v.cascade.disturbance_estimates
        assert s.thrust == pytest.approx(v.cascade.u_clip[0] / v.cascade.config.limits.thrust_max_mps2)
        assert s.mission == v.missions.mission_current().fields
        if s.mode == LOITER:
            b.command(MAV_CMD_NAV_LAND)
        else:
            b.run(5.0, until=lambda: b.v.commander.mode == LOITER)
    assert seen[0] == (TAKEOFF, 3, "TakeoffTask")  # MAV_LANDED_STATE_TAKEOFF
    assert seen[1][:2] == (LOITER, MAV_LANDED_STATE_IN_AIR)
    assert seen[2] == (LAND, 4, "LandTask")  # MAV_LANDED_STATE_LANDING
    # The battery drains in flight: the snapshot and SYS_STATUS both below full.
    assert b.v.status().battery_remaining < 1.0


def test_sys_status_sensor_bits_are_pxs_and_clear_when_their_source_fails() -> None:
    """SYS_STATUS as PX4 sets it (fc.health): the plant-fed sources (IMU, magnetometer, barometer, attitude and
    local position estimates, the odometry as VISION_POSITION) and the global position (GPS) present, enabled and
    healthy on a vehicle with a plant state, PREARM_CHECK healthy while it can arm; a lost plant link clears
    their health (they stay enabled: required, missing), a receiver's lost or stale fix clears GPS's."""
    from pymavlink.dialects.v20 import common as m

    from fc.mavlink import telemetry as tm
    from fc.mavlink.assembly import stream_frame
    from fc.mavlink.telemetry import Outbox
    from sitl_common.plantlink import GpsReport

    plant = (m.MAV_SYS_STATUS_SENSOR_3D_GYRO | m.MAV_SYS_STATUS_SENSOR_3D_ACCEL | m.MAV_SYS_STATUS_SENSOR_3D_MAG
             | m.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE | m.MAV_SYS_STATUS_SENSOR_ATTITUDE_STABILIZATION
             | m.MAV_SYS_STATUS_SENSOR_XY_POSITION_CONTROL | m.MAV_SYS_STATUS_AHRS
             | m.MAV_SYS_STATUS_SENSOR_VISION_POSITION)
    gps = m.MAV_SYS_STATUS_SENSOR_GPS
    battery = m.MAV_SYS_STATUS_SENSOR_BATTERY
    absent_ok = (m.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS | m.MAV_SYS_STATUS_SENSOR_RC_RECEIVER
                 | m.MAV_SYS_STATUS_LOGGING | m.MAV_SYS_STATUS_SENSOR_DIFFERENTIAL_PRESSURE)
    prearm = m.MAV_SYS_STATUS_PREARM_CHECK
    b = Bench()
    link = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=0)

    def sys_status() -> Any:
        return _decode(stream_frame(b.v.status(), link, tm.SYS_STATUS, links=[link]))

    ok = sys_status()
    assert ok.onboard_control_sensors_present == plant | gps | battery
    assert ok.onboard_control_sensors_enabled == plant | gps | battery
    assert ok.onboard_control_sensors_health == plant | gps | battery | absent_ok | prearm
    assert (ok.onboard_control_sensors_present_extended, ok.onboard_control_sensors_enabled_extended,
            ok.onboard_control_sensors_health_extended) == (0, 0, m.MAV_SYS_STATUS_RECOVERY_SYSTEM)
    b.arm()
    assert sys_status().onboard_control_sensors_health & prearm  # still could arm (PX4: can_arm in this mode)
    b.command(MAV_CMD_COMPONENT_ARM_DISARM, 0.0)
    # The plant link lost: its sources unhealthy but still present and enabled; no arming.
    b.v.plant_link(False)
    lost = sys_status()
    assert lost.onboard_control_sensors_present == plant | gps | battery
    assert lost.onboard_control_sensors_enabled == plant | gps | battery
    assert lost.onboard_control_sensors_health == battery | absent_ok
    b.v.plant_link(True)
    assert sys_status().onboard_control_sensors_health == ok.onboard_control_sensors_health
    # A receiver's fix: healthy while 3D and current; NO_FIX or a fix over 1 s old is no global position.
    t = b.v.t_now
    fix = GpsReport(t, 3, 473977420, 85455940, 488000, 80, 120, 0, 0, 0, 0, 0, 10)
    b.v.gps = fix
    assert sys_status().onboard_control_sensors_health & gps
    b.v.gps = fix._replace(fix_type=1)
    no_fix = sys_status()
    assert (no_fix.onboard_control_sensors_present & gps, no_fix.onboard_control_sensors_enabled & gps,
            no_fix.onboard_control_sensors_health & gps) == (gps, gps, 0)
    assert no_fix.onboard_control_sensors_health & plant == plant  # the odometry is still there
    b.v.gps = fix._replace(time_usec=t - 1_000_000)
    assert sys_status().onboard_control_sensors_health & gps
    b.v.gps = fix._replace(time_usec=t - 1_000_001)
    assert not sys_status().onboard_control_sensors_health & gps
    # AUTO.LAND cannot arm: PREARM_CHECK unhealthy, the sensors as before.
    b.v.gps = None
    assert b.set_mode(LAND) == MAV_RESULT_ACCEPTED
    in_land = sys_status()
    assert b.v.commander.mode == LAND
    assert in_land.onboard_control_sensors_health == ok.onboard_control_sensors_health & ~prearm


def test_current_mode_says_the_failsafes_mode_and_the_users_and_altitude_the_height() -> None:
    """CURRENT_MODE (standard mode, custom mode, the mode the user asked for) and ALTITUDE from the snapshot, decoded
    with pymavlink's development dialect: OFFBOARD (no standard mode) 3 m up, then the offboard-loss failsafe's
    hold (AUTO.LOITER in force, OFFBOARD intended), then POSCTL asked for (POSITION_HOLD, intended too)."""
    from pymavlink.dialects.v20 import development

    from fc.mavlink import telemetry as tm
    from fc.mavlink.assembly import stream_frame
    from fc.mavlink.telemetry import Outbox

    b = Bench({"COM_OBL_RC_ACT": 5, "COM_OF_LOSS_T": 0.5})
    link = SimpleNamespace(outbox=Outbox(1), system_id=1, malformed=0)
    mav = development.MAVLink(None)

    def decode(msg_id: int) -> Any:
        (msg,) = mav.parse_buffer(stream_frame(b.v.status(), link, msg_id, links=[link]))
        return msg

    fly_offboard(b)
    cur = decode(tm.CURRENT_MODE)
    off = px4_custom_mode(*OFFBOARD)
    assert (cur.standard_mode, cur.custom_mode, cur.intended_custom_mode) == (0, off, off)
    alt = decode(tm.ALTITUDE)
    up = b.pos[2]
    assert up == pytest.approx(3.0, abs=0.05)
    assert alt.time_usec == b.v.t_now
    assert (alt.altitude_amsl, alt.altitude_monotonic) == (pytest.approx(488.0 + up, abs=1e-4),) * 2
    assert alt.altitude_local == pytest.approx(up, abs=1e-5)
    assert alt.altitude_relative == pytest.approx(up - b.v.home[2], abs=1e-5)
    assert math.isnan(alt.altitude_terrain) and math.isnan(alt.bottom_clearance)
    b.stream = None
    b.run(3.0, until=lambda: b.v.commander.failsafe is not None)
    cur = decode(tm.CURRENT_MODE)
    assert (cur.standard_mode, cur.custom_mode, cur.intended_custom_mode) == (0, px4_custom_mode(*LOITER), off)
    assert b.set_mode(POSCTL) == MAV_RESULT_ACCEPTED
    cur = decode(tm.CURRENT_MODE)
    pos = px4_custom_mode(*POSCTL)
    assert (cur.standard_mode, cur.custom_mode, cur.intended_custom_mode) == \
        (development.MAV_STANDARD_MODE_POSITION_HOLD, pos, pos)


def _climb_to(b: Bench, up_m: float) -> None:
    b.arm()
    assert b.command(MAV_CMD_NAV_TAKEOFF, *(math.nan,) * 6, 488.0 + up_m) == MAV_RESULT_ACCEPTED
    b.run(40.0, until=lambda: b.v.commander.mode == LOITER)
    b.run(1.0)
    assert b.pos[2] == pytest.approx(up_m, abs=0.05)


@pytest.mark.parametrize(("alt1", "alt2"), [(10.0, 5.0), (15.0, 8.0)])
def test_landing_descends_at_mpc_z_v_auto_dn_and_slows_to_mpc_land_speed_by_mpc_land_alt2(alt1: float,
                                                                                       alt2: float) -> None:
    """PX4's landing speeds (FlightTaskAuto): MPC_Z_V_AUTO_DN (1.5 m/s) above MPC_LAND_ALT1, slowing evenly to
    MPC_LAND_SPEED (0.7 m/s) by MPC_LAND_ALT2, heights above home; flown from 20 m with the plant in the loop."""
    b = Bench({"MPC_LAND_ALT1": alt1, "MPC_LAND_ALT2": alt2})
    _climb_to(b, 20.0)
    assert b.command(MAV_CMD_NAV_LAND) == MAV_RESULT_ACCEPTED
    track: list[tuple[float, float]] = []  # (height, reference vz)

    def disarmed() -> bool:
        track.append((b.pos[2], b.v.sp.vel[2]))
        return not b.v.commander.armed

    took = b.run(60.0, until=disarmed)
    assert not b.v.commander.armed and b.pos[2] == pytest.approx(0.0, abs=0.05)
    high = [vz for h, vz in track if alt1 + 1.0 < h < 18.0]
    low = [vz for h, vz in track if 0.2 < h < alt2 - 0.5]
    mid = [vz for h, vz in track if alt2 + 0.5 < h < alt1 - 0.5]
    assert high and all(vz == pytest.approx(-1.5) for vz in high)
    assert low and all(vz == pytest.approx(-0.7) for vz in low)
    assert mid and all(-1.5 < vz < -0.7 for vz in mid) and mid == sorted(mid)  # slowing all the way
    # The reference's time to the ground: (20 - alt1) / 1.5, the band at its mean speed, alt2 / 0.7 (+ ramps);
    # the land detector then takes ~1.4 s and COM_DISARM_LAND 2 s. At MPC_LAND_SPEED all the way: 28.6 s + 3.4.
    expected = (20.0 - alt1) / 1.5 + (alt1 - alt2) / 1.1 + alt2 / 0.7
    assert expected + 2.5 < took < expected + 5.5, (took, expected)


@pytest.mark.parametrize(("cone", "top_m"), [(45, 10.0), (0, 15.0)])
def test_rtl_near_home_returns_inside_rtl_cone_ang(cone: int, top_m: float) -> None:
    """RTL 10 m from home at 10 m (RTL_MIN_DIST 10 m): PX4 1.14+'s cone (45 deg: 10 m high there) needs no climb,
    so it flies home at 10 m and lands; without a cone (0) it climbs to RTL_RETURN_ALT (15 m) first."""
    b = Bench({"RTL_CONE_ANG": cone, "RTL_RETURN_ALT": 15.0, "COM_DISARM_LAND": 0.5})
    _climb_to(b, 10.0)
    b.stream = offboard_stream(0.0, 10.0, -10.0)  # NED: 10 m east
    b.run(0.2)
    assert b.set_mode(OFFBOARD) == MAV_RESULT_ACCEPTED
    b.run(8.0)
    b.stream = None
    assert b.pos == pytest.approx((10.0, 0.0, 10.0), abs=0.05)
    assert b.command(MAV_CMD_NAV_RETURN_TO_LAUNCH) == MAV_RESULT_ACCEPTED and b.v.commander.mode == RTL
    top = 0.0
    off_home = []

    def disarmed() -> bool:
        nonlocal top
        top = max(top, b.pos[2])
        if b.pos[2] < 9.0:
            off_home.append(math.hypot(b.pos[0], b.pos[1]))
        return not b.v.commander.armed

    b.run(60.0, until=disarmed)
    assert not b.v.commander.armed and b.pos[2] == pytest.approx(0.0, abs=0.05)
    assert top == pytest.approx(top_m, abs=0.1)
    assert math.hypot(b.pos[0], b.pos[1]) <= 0.1 and max(off_home) <= 0.2  # over home before it descends


MAV_CMD_DO_ORBIT = 34


def test_do_orbit_flies_pxs_orbit_radius_speed_direction_yaw_and_centre() -> None:
    """MAV_CMD_DO_ORBIT as PX4's orbit mode (POSCTL.ORBIT in HEARTBEAT): round the centre at the radius and speed
    given, clockwise for a positive radius, facing the centre (yaw behaviour 0) or along the tangent (3); a speed
    above sqrt(2 m/s^2 * r) is lowered to it; a radius outside 1..1000 m or a disarmed vehicle is DENIED."""
    from fc.commander import ORBIT

    nan = math.nan
    b = Bench()
    assert b.command(MAV_CMD_DO_ORBIT, 3.0, 2.0, 0.0, nan, nan, nan, nan) == 2  # MAV_RESULT_DENIED: disarmed
    _climb_to(b, 5.0)
    # Centre where the vehicle is (NaN), 3 m clockwise at 2 m/s facing the centre, at its altitude.
    assert b.command(MAV_CMD_DO_ORBIT, 3.0, 2.0, 0.0, nan, nan, nan, nan) == MAV_RESULT_ACCEPTED
    s = b.v.status()
    assert s.mode == ORBIT and s.custom_mode == px4_custom_mode(3, 1) and s.mode_name == "POSCTL.ORBIT"
    b.run(8.0)  # the approach leg and the speed-up

    def orbit_track(seconds: float, centre: tuple[float, float]) -> list[tuple[float, float, float, float]]:
        out = []
        for _ in range(round(seconds * EXCHANGE_HZ)):
            b.step()
            st = b.v.st
            e, n = st.pos[0] - centre[0], st.pos[1] - centre[1]
            sp = b.v.sp
            ang_sp = math.atan2(sp.pos[1] - centre[1], sp.pos[0] - centre[0])
            out.append((math.hypot(e, n), math.atan2(n, e), math.hypot(st.vel[0], st.vel[1]), st.att[2]))
            yaw_ref.append((ang_sp, sp.yaw_rad))
        return out

    yaw_ref: list[tuple[float, float]] = []  # (the reference's angle about the centre, its yaw)

    def off(a: float, b_: float) -> float:
        return abs((a - b_ + math.pi) % (2 * math.pi) - math.pi)

    track = orbit_track(6.0, (0.0, 0.0))
    assert max(abs(r - 3.0) for r, _, _, _ in track) < 0.1
    assert max(abs(v - 2.0) for _, _, v, _ in track) < 0.1
    swept = sum((b2 - a2 + math.pi) % (2 * math.pi) - math.pi for (_, a2, _, _), (_, b2, _, _)
                in itertools.pairwise(track))
    assert swept == pytest.approx(-2.0 / 3.0 * 6.0, rel=0.03)  # clockwise (ENU angle falling) at v / r
    # The yaw reference faces the centre; the paper's attitude PD (no rate feed-forward by default) follows the
    # turning reference at a steady lag (about a second of the turn: 0.67 rad at 0.67 rad/s).
    assert max(off(yaw, ang + math.pi) for ang, yaw in yaw_ref) < 1e-9
    facing = [off(yaw, ang + math.pi) for _, ang, _, yaw in track]
    assert max(facing) - min(facing) < 0.02 and max(facing) < 0.75
    yaw_ref.clear()
    assert b.pos[2] == pytest.approx(5.0, abs=0.05)
    # A new orbit while orbiting: centre 10 m north (lat/lon), 4 m counter-clockwise, 10 m/s asked, along the
    # tangent, 7 m above home (AMSL 495): the speed is sqrt(2 * 4) = 2.83 m/s.
    lat, lon, _ = b.v.geo.to_geodetic((0.0, 10.0, 0.0))
    assert b.command(MAV_CMD_DO_ORBIT, -4.0, 10.0, 3.0, nan, lat, lon, 495.0) == MAV_RESULT_ACCEPTED
    b.run(15.0)
    track = orbit_track(5.0, (0.0, 10.0))
    assert max(abs(r - 4.0) for r, _, _, _ in track) < 0.15
    assert max(abs(v - math.sqrt(8.0)) for _, _, v, _ in track) < 0.15
    swept = sum((b2 - a2 + math.pi) % (2 * math.pi) - math.pi for (_, a2, _, _), (_, b2, _, _)
                in itertools.pairwise(track))
    assert swept == pytest.approx(math.sqrt(8.0) / 4.0 * 5.0, rel=0.03)  # counter-clockwise
    assert max(off(yaw, ang + math.pi / 2) for ang, yaw in yaw_ref) < 1e-9  # along the tangent
    tangent = [off(yaw, ang + math.pi / 2) for _, ang, _, yaw in track]
    assert max(tangent) - min(tangent) < 0.02 and max(tangent) < 0.8
    assert b.pos[2] == pytest.approx(7.0, abs=0.05)
    assert b.command(MAV_CMD_DO_ORBIT, 0.5, 1.0, 0.0, nan, nan, nan, nan) == 2  # radius below 1 m: DENIED
    assert b.v.commander.mode == ORBIT


def test_odometry_lost_in_a_position_mode_descends_at_once_and_not_while_disarmed() -> None:
    """The odometry flagged lost at every 50 Hz check: after 1 s "Odometry lost: no local position" and, in
    AUTO.LOITER, PX4's mode fallback at once (no hold): AUTO.LAND, "Failsafe: no local position: landing"; further
    checks change nothing, and the landing stays one when the odometry is back. Disarmed: reported only."""
    idle = Bench()
    for k in range(60):
        idle.v.failsafe.odometry_check(idle.t_us + k * 20_000, flagged_lost=True)
    idle.replies += idle.v.take_replies()
    assert "Odometry lost: no local position" in idle.texts() and idle.v.commander.mode == LOITER
    b = Bench()
    b.take_off()
    fs, t0 = b.v.failsafe, b.t_us
    modes = []
    for k in range(60):
        fs.odometry_check(t0 + k * 20_000, flagged_lost=True)
        modes.append(b.v.commander.mode)
    b.replies += b.v.take_replies()
    assert modes == [LOITER] * 50 + [LAND] * 10  # lost at 1.0 s of flagged checks
    assert b.v.commander.failsafe == "no local position" and b.v.commander.armed
    assert "Odometry lost: no local position" in b.texts() and "Failsafe: no local position: landing" in b.texts()
    fs.odometry_check(t0 + 60 * 20_000, flagged_lost=False)
    b.replies += b.v.take_replies()
    assert "Odometry regained" in b.texts() and b.v.commander.mode == LAND


def test_arming_is_refused_in_a_mode_whose_position_estimate_is_lost_and_allowed_once_it_is_back() -> None:
    """PX4's mode requirements as arming checks (modeCheck.cpp): with the odometry lost, no mode that needs the
    local position arms ("No valid local position estimate"); with only the GPS fix lost, AUTO.LOITER does not
    ("No valid global position estimate") while POSCTL, which needs only the local position, does."""
    b = Bench()
    fs, t0 = b.v.failsafe, b.t_us
    for k in range(60):
        fs.odometry_check(t0 + k * 20_000, flagged_lost=True)
    assert fs.odometry_lost and b.v.commander.mode == LOITER
    for mode in (LOITER, POSCTL):
        assert b.set_mode(mode) == MAV_RESULT_ACCEPTED
        assert b.command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV_RESULT_TEMPORARILY_REJECTED
        assert not b.v.commander.armed
    b.replies += b.v.take_replies()
    assert "Arming denied: No valid local position estimate" in b.texts()
    fs.odometry_check(t0 + 60 * 20_000, flagged_lost=False)
    fs.global_position_check(t0 + 60 * 20_000, ok=False)
    assert b.set_mode(LOITER) == MAV_RESULT_ACCEPTED
    assert b.command(MAV_CMD_COMPONENT_ARM_DISARM, 1.0) == MAV_RESULT_TEMPORARILY_REJECTED
    b.replies += b.v.take_replies()
    assert "Arming denied: No valid global position estimate" in b.texts()
    assert b.set_mode(POSCTL) == MAV_RESULT_ACCEPTED
    b.arm()
    assert b.v.commander.armed and b.v.commander.mode == POSCTL
