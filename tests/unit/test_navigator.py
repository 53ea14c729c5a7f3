"""The navigator (fc.navigator) on a fake clock with a perfect vehicle (it is where the reference is): legs within
their limits, missions item by item (waypoints, hold, speed change, jumps, land), RTL's phases, goto; and the
geodetic frame (fc.geo) and the battery model (fc.battery)."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fc.battery import BATTERY_DEFAULTS, CRITICAL, LOW, OK, Battery
from fc.geo import DEFAULT_HOME, GeoError, GeoFrame, parse_home
from fc.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_JUMP,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MissionItem,
)
from fc.navigator import NAV_DEFAULTS, GotoTask, MissionTask, RtlTask
from fc.navigator.trajectory import Leg, leg_limits

DT_US = 10_000  # 100 Hz, the cascade's position rate


def test_leg_respects_its_limits_and_arrives_at_rest() -> None:
    leg = Leg((0.0, 0.0, 0.0), (30.0, 40.0, 0.0), v_max=5.0, a_max=2.0)
    ts = np.arange(0.0, leg.duration_s + 1.0, 0.01)
    samples = [leg.sample(t) for t in ts]
    speed = [math.hypot(*s[1]) for s in samples]
    acc = [math.hypot(*s[2]) for s in samples]
    assert max(speed) == pytest.approx(5.0) and max(acc) == pytest.approx(2.0)
    assert leg.duration_s == pytest.approx(50.0 / 5.0 + 5.0 / 2.0)  # trapezoid: L/v + v/a
    assert samples[-1][0] == pytest.approx((30.0, 40.0, 0.0)) and speed[-1] == 0.0
    # Velocity is the derivative of the position (fed forward consistently).
    pos = np.array([s[0] for s in samples])
    vel = np.array([s[1] for s in samples])
    assert np.max(np.abs(np.gradient(pos[:, 0], 0.01) - vel[:, 0])) < 0.05
    short = Leg((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), v_max=5.0, a_max=2.0)  # a triangle
    assert short.duration_s == pytest.approx(2.0 * math.sqrt(1.0 / 2.0))
    with pytest.raises(ValueError, match="positive"):
        Leg((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), v_max=0.0, a_max=1.0)


def test_leg_limits_keep_each_axis_within_its_own() -> None:
    v, a = leg_limits((0, 0, 0), (3.0, 4.0, 5.0), v_xy=5.0, v_up=1.0, v_down=1.0, a_xy=3.0, a_z=1.0)
    vz = v * 5.0 / math.sqrt(50.0)
    assert vz == pytest.approx(1.0) and v * 5.0 / math.sqrt(50.0) <= 1.0 + 1e-12 and a * 5.0 / math.sqrt(50) <= 1.0


class Sim:
    """A perfect vehicle at the reference; the fake clock advances 10 ms per step."""

    def __init__(self, task, pos=(0.0, 0.0, 0.0)) -> None:
        self.task = task
        self.pos = pos
        self.t = 1_000_000
        self.events: list = []
        self.track: list = []
        task.enter(self.t, pos, 0.0)

    def run(self, until, max_s: float = 200.0) -> None:
        for _ in range(round(max_s * 1e6 / DT_US)):
            self.t += DT_US
            sp = self.task.reference(self.t, self.pos, 0.0)
            self.pos = sp.pos
            self.track.append((self.t, sp))
            self.events += self.task.take_events()
            if until():
                return
        raise AssertionError(f"not done after {max_s} s: {self.events}")


P = dict(NAV_DEFAULTS, RTL_RETURN_ALT=10.0, RTL_DESCEND_ALT=5.0)


def local(item: MissionItem, pos):
    return (item.lat_deg, item.lon_deg, item.alt_m) if not math.isnan(item.lat_deg) else (pos[0], pos[1], item.alt_m)


def item(seq: int, command: int, x: float = math.nan, y: float = math.nan, z: float = math.nan,
         params=(0.0, 0.0, 0.0, math.nan)) -> MissionItem:
    frame = MAV_FRAME_MISSION if command in (MAV_CMD_DO_JUMP, MAV_CMD_DO_CHANGE_SPEED) else \
        MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
    return MissionItem(seq, frame, command, params, x, y, z)


def test_mission_flies_its_items_in_order_with_hold_speed_and_jump() -> None:
    items = [item(0, MAV_CMD_NAV_TAKEOFF, z=3.0), item(1, MAV_CMD_NAV_WAYPOINT, 10.0, 0.0, 3.0, (2.0, 0, 0, math.nan)),
             item(2, MAV_CMD_DO_CHANGE_SPEED, params=(1.0, 2.0, -1.0, 0.0)),
             item(3, MAV_CMD_NAV_WAYPOINT, 10.0, 10.0, 3.0),
             item(4, MAV_CMD_DO_JUMP, params=(3.0, 1.0, 0.0, 0.0)),  # repeat item 3 once more
             item(5, MAV_CMD_NAV_LOITER_TIME, 0.0, 10.0, 4.0, (1.5, 0, 0, 0)), item(6, MAV_CMD_NAV_LAND, 0.0, 0.0)]
    task = MissionTask(P, items, 0, local, (0.0, 0.0, 0.0))
    sim = Sim(task)
    sim.run(lambda: task.descending)
    reached = [e.seq for e in sim.events if e.kind == "reached"]
    assert reached == [0, 1, 2, 3, 4, 3, 4, 5]
    # Held 2 s at item 1 (its reference did not move for that long).
    at1 = [t for t, sp in sim.track if sp.pos == pytest.approx((10.0, 0.0, 3.0)) and sp.vel == (0.0, 0.0, 0.0)]
    assert (at1[-1] - at1[0]) * 1e-6 == pytest.approx(2.0, abs=0.05)
    # After DO_CHANGE_SPEED 2 m/s: no faster than that; before it MPC_XY_CRUISE (5 m/s).
    speeds = [math.hypot(sp.vel[0], sp.vel[1]) for _, sp in sim.track]
    assert max(speeds) == pytest.approx(5.0, abs=1e-6)
    t_change = next(t for t, sp in sim.track if sp.pos == pytest.approx((10.0, 0.0, 3.0))) + 2_000_000
    later = [math.hypot(sp.vel[0], sp.vel[1]) for t, sp in sim.track if t > t_change + 20_000]
    assert max(later) <= 2.0 + 1e-9
    # Landing: descends at MPC_LAND_SPEED over the landing point.
    sim.run(lambda: sim.pos[2] < 1.0)
    assert sim.track[-1][1].vel[2] == -NAV_DEFAULTS["MPC_LAND_SPEED"] and sim.pos[:2] == pytest.approx((0.0, 0.0))


def test_mission_completes_and_holds_at_the_last_waypoint() -> None:
    items = [item(0, MAV_CMD_NAV_WAYPOINT, 0.0, 5.0, 2.0)]
    task = MissionTask(P, items, 0, local, (0.0, 0.0, 0.0))
    sim = Sim(task)
    sim.run(lambda: task.done)
    assert [e.kind for e in sim.events] == ["current", "reached", "complete"]
    for _ in range(100):
        sim.t += DT_US
        assert task.reference(sim.t, sim.pos, 0.0).pos == pytest.approx((0.0, 5.0, 2.0))


def test_rtl_climbs_returns_descends_and_lands_at_home() -> None:
    home = (0.0, 0.0, 0.0)
    task = RtlTask(P, home)
    sim = Sim(task, pos=(20.0, 0.0, 2.0))
    phases = []
    sim.run(lambda: (phases.append(task.phase) or task.phase == "land") and sim.pos[2] < 0.5, max_s=100.0)
    order = [p for i, p in enumerate(phases) if i == 0 or phases[i - 1] != p]
    assert order == ["climb", "return", "descend", "land"]
    zs = [sp.pos[2] for _, sp in sim.track]
    assert max(zs) == pytest.approx(10.0)  # RTL_RETURN_ALT above home
    top = [sp.pos for _, sp in sim.track if sp.pos[2] == pytest.approx(10.0)]
    assert top[0][0] == pytest.approx(20.0) and top[-1][0] == pytest.approx(0.0)  # climbed, then returned
    assert sim.pos[:2] == pytest.approx((0.0, 0.0)) and task.descending
    # Above RTL_RETURN_ALT already: no climb.
    high = RtlTask(P, home)
    high.enter(0, (5.0, 5.0, 20.0), 0.0)
    assert high._leg is not None and high._leg.end == (5.0, 5.0, 20.0)


def test_goto_flies_to_its_target_and_holds() -> None:
    task = GotoTask(P, (3.0, -4.0, 2.0), math.radians(30.0), speed_mps=1.0)
    sim = Sim(task, pos=(0.0, 0.0, 2.0))
    sim.run(lambda: task.done)
    assert sim.pos == pytest.approx((3.0, -4.0, 2.0))
    assert max(math.hypot(sp.vel[0], sp.vel[1]) for _, sp in sim.track) <= 1.0 + 1e-9
    assert sim.track[-1][1].yaw_rad == pytest.approx(math.radians(30.0))
    assert sim.track[-1][0] - sim.t == 0 and (sim.t - 1_000_000) * 1e-6 >= 5.0  # 5 m at 1 m/s at least


def test_rtl_item_in_a_mission_hands_over_to_rtl() -> None:
    items = [item(0, MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 3.0), item(1, MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    task = MissionTask(P, items, 0, local, (0.0, 0.0, 0.0))
    sim = Sim(task)
    sim.run(lambda: task.descending and sim.pos[2] < 0.5)
    assert sim.pos[:2] == pytest.approx((0.0, 0.0)) and max(sp.pos[2] for _, sp in sim.track) == pytest.approx(10.0)


def test_geo_frame_round_trip_and_bad_homes() -> None:
    g = GeoFrame()
    assert g.origin == DEFAULT_HOME
    lat, lon, alt = g.to_geodetic((100.0, 200.0, 10.0))
    assert lat > DEFAULT_HOME[0] and lon > DEFAULT_HOME[1] and alt == pytest.approx(498.0, abs=0.01)
    assert g.to_local(lat, lon, alt) == pytest.approx((100.0, 200.0, 10.0), abs=1e-6)
    # 1e-5 deg of latitude is ~1.11 m at 47 deg north.
    assert g.to_local(DEFAULT_HOME[0] + 1e-5, DEFAULT_HOME[1], 488.0)[1] == pytest.approx(1.112, abs=0.002)
    assert parse_home("10,20,30") == (10.0, 20.0, 30.0)
    for bad, what in (("91,0,0", "latitude"), ("0,181,0", "longitude"), ("0,0,nan", "altitude"),
                      ("1,2", "LAT,LON,ALT"), ("a,b,c", "numbers")):
        with pytest.raises(GeoError, match=what):
            parse_home(bad)


def test_battery_drains_with_thrust_and_sags_with_current() -> None:
    p = dict(BATTERY_DEFAULTS, BAT1_CAPACITY=100.0)  # 100 mAh: minutes, not half an hour
    b = Battery(p)
    b.update(0, 0.0)
    v_idle = b.voltage_v
    assert v_idle == pytest.approx(4 * 4.2 - 0.5 * 0.02) and b.level == OK
    b.update(1_000_000, 1.0)  # hover: BAT_I_HOVER + idle
    assert b.current_a == pytest.approx(9.5) and b.voltage_v < v_idle - 0.15
    assert b.used_mah == pytest.approx(9.5 / 3.6)
    t = 1_000_000
    while b.level == OK:
        t += 100_000
        b.update(t, 1.0)
    assert b.level == LOW and b.remaining == pytest.approx(0.15, abs=0.01)
    while b.level == LOW:
        t += 100_000
        b.update(t, 1.0)
    assert b.level == CRITICAL
    # Critical at 7 % left: 93 % of 100 mAh at 9.5 A from t = 0, 35.2 s (to the 0.1 s step).
    assert t * 1e-6 == pytest.approx(0.93 * 100.0 * 3.6 / 9.5, abs=0.11)


def test_takeoff_ramps_at_its_speed_and_is_done_at_its_altitude() -> None:
    from fc.navigator import TakeoffTask

    task = TakeoffTask(dict(NAV_DEFAULTS, MPC_TKO_SPEED=1.5), lambda z_now: z_now + 3.0)
    sim = Sim(task, pos=(1.0, 2.0, 0.5))
    sim.run(lambda: task.done)
    assert task.target_z == 3.5 and sim.pos == pytest.approx((1.0, 2.0, 3.5))
    assert (sim.t - 1_000_000) * 1e-6 == pytest.approx(3.0 / 1.5, abs=0.02)  # 3 m at MPC_TKO_SPEED
    assert {sp.vel[2] for _, sp in sim.track[:-1]} == {1.5}


def test_land_descends_at_its_speed_leashed_to_the_vehicle() -> None:
    from fc.navigator import LandTask

    task = LandTask(NAV_DEFAULTS)
    task.enter(0, (1.0, 1.0, 3.0), 0.0)
    sp = None
    for k in range(1, 301):  # 3 s; the vehicle does not move (blocked): the reference stops 1 m below it
        sp = task.reference(k * DT_US, (1.0, 1.0, 3.0), 0.0)
    assert sp is not None and sp.pos == pytest.approx((1.0, 1.0, 2.0)) and sp.vel[2] == -NAV_DEFAULTS["MPC_LAND_SPEED"]
    assert task.descending
