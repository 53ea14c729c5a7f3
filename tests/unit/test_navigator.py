"""The navigator (fc.navigator) on a fake clock with a perfect vehicle (it is where the reference is): legs within
their limits, missions item by item (waypoints, hold, speed change, jumps, land), RTL's phases, goto; and the
geodetic frame (fc.geo) and the battery model (fc.battery)."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest

from fc.battery import (
    BATTERY_DEFAULTS,
    CRITICAL,
    EMERGENCY,
    FAULT_NONE,
    FAULT_OFF,
    FAULT_WRONG,
    LOW,
    OK,
    UNHEALTHY,
    Battery,
)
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


LIM = dict(v_xy=5.0, v_up=3.0, v_down=1.5, a_xy=3.0, a_up=4.0, a_down=3.0, j=4.0)  # PX4's defaults
DT_S = 1e-3


def _sampled(leg: Leg, dt_s: float = DT_S) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The leg's reference every ``dt_s`` (and a second beyond), and its jerk by differences of the acceleration."""
    ts = np.arange(0.0, leg.duration_s + 1.0, dt_s)
    pos, vel, acc = (np.array(x) for x in zip(*(leg.sample(t) for t in ts)))
    return pos, vel, acc, np.diff(acc, axis=0) / dt_s


def _peaks(x: np.ndarray) -> tuple[float, float, float]:
    """(largest horizontal norm, largest upward, largest downward) of an ENU series."""
    up, down = float(max(0.0, np.max(x[:, 2]))), float(max(0.0, -np.min(x[:, 2])))
    return float(np.max(np.hypot(x[:, 0], x[:, 1]))), up, down


@pytest.mark.parametrize("end", [(30.0, 40.0, 0.0), (3.0, -2.0, 8.0), (-6.0, 1.0, -5.0), (0.0, 0.0, 2.0),
                                 (0.4, 0.3, 0.0), (60.0, 0.0, 30.0)])
def test_leg_reference_stays_within_speed_acceleration_and_jerk_limits(end) -> None:
    lim = leg_limits((0.0, 0.0, 0.0), end, **LIM)
    leg = Leg((0.0, 0.0, 0.0), end, v_max=lim.v_max, a_max=lim.a_max, d_max=lim.d_max, j_max=lim.j_max)
    pos, vel, acc, jerk = _sampled(leg)
    tol = 1e-6
    v_h, v_up, v_dn = _peaks(vel)
    assert v_h <= LIM["v_xy"] + tol and v_up <= LIM["v_up"] + tol and v_dn <= LIM["v_down"] + tol
    a_h, a_up, a_dn = _peaks(acc)
    assert a_h <= LIM["a_xy"] + tol and a_up <= LIM["a_up"] + tol and a_dn <= LIM["a_down"] + tol
    j_h, j_up, j_dn = _peaks(jerk)  # differences of a continuous, piecewise-linear acceleration: <= j exactly
    assert max(j_h, j_up, j_dn) <= LIM["j"] + 1e-6, (j_h, j_up, j_dn)
    # Arrives at the waypoint at rest, and stays there.
    assert leg.sample(leg.duration_s) == (end, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert np.max(np.abs(pos[-1] - end)) == 0.0
    before = leg.sample(leg.duration_s - 0.01)
    assert math.dist(before[0], end) < 1e-3 and math.hypot(*before[1]) < 1e-3
    # Continuous: velocity the derivative of position, acceleration that of velocity (fed forward consistently).
    assert np.max(np.abs(np.diff(pos, axis=0) / DT_S - 0.5 * (vel[1:] + vel[:-1]))) < 1e-3
    assert np.max(np.abs(np.diff(vel, axis=0) / DT_S - 0.5 * (acc[1:] + acc[:-1]))) < 1e-3
    # On the line: every reference point is on the segment.
    u = np.array(end) / np.linalg.norm(end)
    s = pos @ u
    assert np.max(np.linalg.norm(pos - np.outer(s, u), axis=1)) < 1e-9 and s.min() >= 0.0


def test_a_long_leg_takes_its_cruise_time_plus_the_jerk_limited_ramps() -> None:
    v, a, j = 5.0, 3.0, 4.0
    leg = Leg((0.0, 0.0, 0.0), (100.0, 0.0, 0.0), v_max=v, a_max=a, j_max=j)
    # Rest to rest reaching v and a: each ramp takes v / a + a / j and covers its half of that at v / 2.
    assert leg.duration_s == pytest.approx(100.0 / v + v / a + a / j, rel=1e-9)
    _, vel, acc, jerk = _sampled(leg)
    assert _peaks(vel)[0] == pytest.approx(v, rel=1e-9) and _peaks(acc)[0] == pytest.approx(a, rel=1e-6)
    assert _peaks(jerk)[0] == pytest.approx(j, rel=1e-3)
    # A climb: speeding up upward at MPC_ACC_UP_MAX, braking at MPC_ACC_DOWN_MAX.
    lim = leg_limits((0.0, 0.0, 0.0), (0.0, 0.0, 60.0), **LIM)
    assert lim == (3.0, 4.0, 3.0, 4.0)
    up = Leg((0.0, 0.0, 0.0), (0.0, 0.0, 60.0), v_max=lim.v_max, a_max=lim.a_max, d_max=lim.d_max, j_max=lim.j_max)
    # Speeding up to 3 m/s cannot reach 4 m/s^2 at 4 m/s^3 (that takes v >= a^2 / j = 4 m/s): a triangle of
    # acceleration, 2 sqrt(v / j) long, peaking at sqrt(v j); braking reaches 3 m/s^2 (v / d + d / j).
    ramp_up, ramp_dn = 2.0 * math.sqrt(3.0 / 4.0), 3.0 / 3.0 + 3.0 / 4.0
    assert up.duration_s == pytest.approx(60.0 / 3.0 + 0.5 * (ramp_up + ramp_dn), rel=1e-9)
    _, _, acc_up, _ = _sampled(up)
    assert _peaks(acc_up)[1:] == pytest.approx((math.sqrt(12.0), 3.0), abs=4.0 * DT_S)  # the peak between samples
    # A descent: the other way round (speeding up downward at MPC_ACC_DOWN_MAX).
    assert leg_limits((0.0, 0.0, 60.0), (0.0, 0.0, 0.0), **LIM) == (1.5, 3.0, 4.0, 4.0)
    # A short leg is slower than its trapezoid (2 sqrt(L / a)): the jerk limit costs time.
    short = Leg((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), v_max=v, a_max=a, j_max=j)
    assert short.duration_s > 2.0 * math.sqrt(1.0 / a) + 0.1
    # Symmetric rest-to-rest with neither v nor a reached: four jerk phases of (L / (2 j))^(1/3) each.
    tiny = Leg((0.0, 0.0, 0.0), (0.01, 0.0, 0.0), v_max=v, a_max=a, j_max=j)
    assert tiny.duration_s == pytest.approx(4.0 * (0.01 / (2.0 * j)) ** (1.0 / 3.0), rel=1e-6)
    for bad in (dict(v_max=0.0), dict(a_max=-1.0), dict(j_max=math.inf), dict(d_max=0.0)):
        with pytest.raises(ValueError, match="positive"):
            Leg((0.0, 0.0, 0.0), (1.0, 0.0, 0.0), **dict(dict(v_max=v, a_max=a, j_max=j), **bad))
    with pytest.raises(ValueError, match="no trajectory"):  # Ruckig's own error, as the documented one
        Leg((0.0, 0.0, 0.0), (0.0, 0.0, 1e15), v_max=v, a_max=a, j_max=j)
    zero = Leg((1.0, 2.0, 3.0), (1.0, 2.0, 3.0), v_max=v, a_max=a, j_max=j)
    assert zero.duration_s == 0.0 and zero.sample(0.5) == ((1.0, 2.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_leg_limits_keep_each_axis_within_its_own() -> None:
    lim = leg_limits((0, 0, 0), (3.0, 4.0, 5.0), v_xy=5.0, v_up=1.0, v_down=1.0, a_xy=3.0, a_up=1.0, a_down=2.0,
                     j=4.0)
    sz = 5.0 / math.sqrt(50.0)
    assert lim.v_max * sz == pytest.approx(1.0) and lim.a_max * sz == pytest.approx(1.0)
    assert lim.d_max * sz == pytest.approx(2.0) and lim.j_max * sz == pytest.approx(4.0)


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
    items = [item(0, MAV_CMD_NAV_TAKEOFF, z=3.0), item(1, MAV_CMD_NAV_WAYPOINT, 20.0, 0.0, 3.0, (2.0, 0, 0, math.nan)),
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
    at1 = [t for t, sp in sim.track if sp.pos == pytest.approx((20.0, 0.0, 3.0)) and sp.vel == (0.0, 0.0, 0.0)]
    assert (at1[-1] - at1[0]) * 1e-6 == pytest.approx(2.0, abs=0.05)
    # After DO_CHANGE_SPEED 2 m/s: no faster than that; before it MPC_XY_CRUISE (5 m/s; the 20 m leg reaches it).
    speeds = [math.hypot(sp.vel[0], sp.vel[1]) for _, sp in sim.track]
    assert max(speeds) == pytest.approx(5.0, abs=1e-6)
    t_change = next(t for t, sp in sim.track if sp.pos == pytest.approx((20.0, 0.0, 3.0))) + 2_000_000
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


@pytest.mark.parametrize("jerk", [1.0, 4.0, 20.0, 80.0])  # PX4's range 1..80, its default 4
def test_mpc_jerk_auto_sets_the_peak_jerk_of_the_reference(jerk: float) -> None:
    task = GotoTask(dict(P, MPC_JERK_AUTO=jerk), (30.0, 0.0, 2.0), None)
    sim = Sim(task, pos=(0.0, 0.0, 2.0))
    sim.run(lambda: task.done)
    t = np.array([t for t, _ in sim.track]) * 1e-6
    acc = np.array([sp.acc[0] for _, sp in sim.track])
    peak = float(np.max(np.abs(np.diff(acc) / np.diff(t))))  # at the navigator's 100 Hz
    # Jerk phases last a / j >= 37 ms (a = 3, j = 80), so some 10 ms differences see the whole jerk.
    assert peak == pytest.approx(jerk, rel=0.01) and peak <= jerk * (1 + 1e-9)
    # The acceleration reaches MPC_ACC_HOR only if the speed allows (v >= a^2 / j), else it peaks at sqrt(v j).
    a_peak = min(NAV_DEFAULTS["MPC_ACC_HOR"], math.sqrt(NAV_DEFAULTS["MPC_XY_CRUISE"] * jerk))
    assert float(np.max(np.abs(acc))) == pytest.approx(a_peak, abs=jerk * DT_US * 1e-6)


@pytest.mark.parametrize(("cone", "top"), [(0, 10.0), (45, 5.0)])
def test_rtl_item_in_a_mission_hands_over_to_rtl(cone: int, top: float) -> None:
    """5 m from home at 3 m: without a cone it climbs to RTL_RETURN_ALT (10 m); with PX4's 45 deg cone (inside
    RTL_MIN_DIST) to 5 m, the cone's height there."""
    items = [item(0, MAV_CMD_NAV_WAYPOINT, 5.0, 0.0, 3.0), item(1, MAV_CMD_NAV_RETURN_TO_LAUNCH)]
    task = MissionTask(dict(P, RTL_CONE_ANG=cone), items, 0, local, (0.0, 0.0, 0.0))
    sim = Sim(task)
    sim.run(lambda: task.descending and sim.pos[2] < 0.5)
    assert sim.pos[:2] == pytest.approx((0.0, 0.0)) and max(sp.pos[2] for _, sp in sim.track) == pytest.approx(top)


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



def test_battery_reading_is_remaining_voltage_and_level_at_every_level_and_fault() -> None:
    b = Battery(dict(BATTERY_DEFAULTS, BAT1_CAPACITY=100.0))
    b.update(0, 0.0)
    t, seen = 0, set()
    while b.remaining > 0.0:
        for fault in (FAULT_NONE, FAULT_WRONG, FAULT_OFF):
            b.fault = fault
            assert b.reading() == (b.remaining, b.voltage_v, b.level)
            seen.add(b.level)
        b.fault = FAULT_NONE
        t += 500_000
        b.update(t, 1.0)
    assert seen == {OK, LOW, CRITICAL, EMERGENCY, UNHEALTHY}

def _sampled_task(task, pos, until, dt_us: int = 1_000, max_s: float = 30.0, move=True):
    """A task's reference every ``dt_us`` (a perfect vehicle at it if ``move``): times s, z, vz, az."""
    t = 1_000_000
    task.enter(t, pos, 0.0)
    out = []
    for _ in range(round(max_s * 1e6 / dt_us)):
        t += dt_us
        sp = task.reference(t, pos, 0.0)
        if move:
            pos = sp.pos
        out.append((t * 1e-6, sp.pos[2], sp.vel[2], sp.acc[2]))
        if until(sp):
            break
    return tuple(np.array(x) for x in zip(*out))


def _assert_within(z, vz, az, dt_s, *, v_max, a_up, a_down, j_max) -> None:
    """The sampled reference stays within its limits, its velocity the integral of its acceleration (no step)."""
    tol = 1e-9
    assert np.max(np.abs(vz)) <= v_max + tol
    assert np.max(az) <= a_up + tol and -np.min(az) <= a_down + tol
    jerk = np.diff(az) / dt_s
    assert np.max(np.abs(jerk)) <= j_max * (1 + 1e-6)
    assert np.max(np.abs(np.diff(vz))) <= max(a_up, a_down) * dt_s + 1e-9  # no velocity step
    assert np.allclose(np.diff(z), (vz[1:] + vz[:-1]) / 2 * dt_s, atol=1e-6)  # the feed-forward is the motion's


@pytest.mark.parametrize("speed", [1.5, 3.0])
def test_takeoff_climbs_jerk_limited_to_mpc_tko_speed_and_is_done_at_its_altitude(speed: float) -> None:
    from fc.navigator import TakeoffTask

    p = dict(NAV_DEFAULTS, MPC_TKO_SPEED=speed)
    task = TakeoffTask(p, lambda z_now: z_now + 10.0)
    t, z, vz, az = _sampled_task(task, (1.0, 2.0, 0.5), lambda sp: task.done)
    assert task.target_z == 10.5 and z[-1] == pytest.approx(10.5)
    _assert_within(z, vz, az, 1e-3, v_max=speed, a_up=p["MPC_ACC_UP_MAX"], a_down=p["MPC_ACC_DOWN_MAX"],
                   j_max=p["MPC_JERK_AUTO"])
    assert vz[0] < 0.01 and az[0] < 0.01  # from rest: no step of velocity or acceleration
    assert np.max(vz) == pytest.approx(speed, abs=1e-9)  # cruises at MPC_TKO_SPEED after the ramp-up
    cruise = np.abs(vz - speed) < 1e-9
    assert (t[cruise][-1] - t[cruise][0]) > 1.0
    # Time-optimal: 10 m at v, ramps of 2 sqrt(v / j) each way while sqrt(v j) stays under the accelerations,
    # else v / (2 a) + a / (2 j) each.
    j = p["MPC_JERK_AUTO"]

    def ramp(a: float) -> float:
        return 2 * math.sqrt(speed / j) if math.sqrt(speed * j) <= a else speed / a + a / j

    expected = 10.0 / speed + ramp(p["MPC_ACC_UP_MAX"]) / 2 + ramp(p["MPC_ACC_DOWN_MAX"]) / 2
    assert t[-1] - 1.0 == pytest.approx(expected, abs=2e-3)


def test_land_speeds_up_jerk_limited_to_mpc_land_speed_and_keeps_descending() -> None:
    from fc.navigator import LandTask

    p = dict(NAV_DEFAULTS, MPC_LAND_SPEED=1.2)
    task = LandTask(p)
    t, z, vz, az = _sampled_task(task, (1.0, 1.0, 3.0), lambda sp: sp.pos[2] < -2.0)
    _assert_within(z, vz, az, 1e-3, v_max=1.2, a_up=p["MPC_ACC_DOWN_MAX"], a_down=p["MPC_ACC_DOWN_MAX"],
                   j_max=p["MPC_JERK_AUTO"])
    assert vz[0] > -0.01 and z[0] == pytest.approx(3.0, abs=1e-4)  # from where it was entered, at rest
    ramp_s = 2 * math.sqrt(1.2 / p["MPC_JERK_AUTO"])  # sqrt(v j) = 2.2 < MPC_ACC_DOWN_MAX: no constant phase
    after = t - 1.0 > ramp_s + 1e-3
    assert np.all(vz[after] == -1.2) and np.all(az[after] == 0.0)
    # Past the ground (z = 0) at MPC_LAND_SPEED: the reference does not stop there, the land detector ends it.
    assert vz[-1] == -1.2 and z[-1] < -2.0


def test_land_descends_at_its_speed_leashed_to_the_vehicle() -> None:
    from fc.navigator import LandTask

    task = LandTask(NAV_DEFAULTS)
    task.enter(0, (1.0, 1.0, 3.0), 0.0)
    sp = None
    for k in range(1, 301):  # 3 s; the vehicle does not move (blocked): the reference stops 1 m below it
        sp = task.reference(k * DT_US, (1.0, 1.0, 3.0), 0.0)
    assert sp is not None and sp.pos == pytest.approx((1.0, 1.0, 2.0)) and sp.vel[2] == -NAV_DEFAULTS["MPC_LAND_SPEED"]
    assert task.descending
    # The vehicle moves on down: the reference goes on from the leash, without a jump.
    zs = [task.reference(k * DT_US, (1.0, 1.0, 3.0 - 0.7 * (k - 300) * DT_US * 1e-6), 0.0).pos[2]
          for k in range(301, 311)]
    assert max(abs(b - a) for a, b in itertools.pairwise([2.0, *zs])) <= 0.7 * DT_US * 1e-6 + 1e-9


def test_navigator_makes_auto_missions_task_like_every_other_modes() -> None:
    from fc.commander import LOITER, MISSION
    from fc.navigator.modes import GotoTarget, HoldTask, MissionStart, Navigator
    from fc.setpoint import SetpointStore

    nav = Navigator(P, SetpointStore())
    items = [item(0, MAV_CMD_NAV_WAYPOINT, 0.0, 5.0, 2.0), item(1, MAV_CMD_NAV_WAYPOINT, 5.0, 5.0, 2.0)]
    kw = dict(armed=True, offboard=False, goto=None, home=(0.0, 0.0, 0.0), takeoff_target=lambda z: z + 2.5)
    nav.mode_changed(MISSION, mission=MissionStart(items, 1, local), **kw)
    task = nav.task
    assert isinstance(task, MissionTask) and task.seq == 1 and task.items is items
    task.enter(0, (0.0, 0.0, 2.0), 0.0)
    assert [(e.kind, e.seq) for e in task.take_events()] == [("current", 1)]
    assert task._leg is not None and task._leg.end == (5.0, 5.0, 2.0)  # flies item 1 first
    nav.mode_changed(MISSION, mission=None, **kw)  # no mission stored: hold
    assert isinstance(nav.task, HoldTask)
    nav.mode_changed(LOITER, **{**kw, "goto": GotoTarget((1.0, 2.0, 3.0), None, 2.0)})
    assert isinstance(nav.task, GotoTask) and nav.task.target == (1.0, 2.0, 3.0) and nav.task._speed == 2.0


@pytest.mark.parametrize(
    "change", [{}, {"BAT1_N_CELLS": 6}, {"BAT1_V_CHARGED": 4.35}, {"BAT1_V_EMPTY": 3.3}, {"BAT1_R_INTERNAL": 0.1},
               {"BAT_I_IDLE": 2.0}, {"BAT_I_HOVER": 20.0}])
def test_battery_voltage_and_current_follow_each_parameter(change: dict[str, float]) -> None:
    """Terminal voltage n (V_empty + (V_charged - V_empty) remaining) - I R with I = I_idle + I_hover T^1.5."""
    p = dict(BATTERY_DEFAULTS, BAT1_CAPACITY=100.0, **change)
    b = Battery(p)
    b.update(0, 0.0)
    b.update(2_000_000, 0.64)  # 2 s at 0.64 of hover thrust: I_hover * 0.512
    current = p["BAT_I_IDLE"] + p["BAT_I_HOVER"] * 0.64 ** 1.5
    remaining = 1.0 - current * 2.0 / 3.6 / 100.0
    ocv = p["BAT1_V_EMPTY"] + (p["BAT1_V_CHARGED"] - p["BAT1_V_EMPTY"]) * remaining
    assert b.current_a == pytest.approx(current, rel=1e-12)
    assert b.remaining == pytest.approx(remaining, rel=1e-12)
    assert b.voltage_v == pytest.approx(p["BAT1_N_CELLS"] * ocv - current * p["BAT1_R_INTERNAL"], rel=1e-12)


@pytest.mark.parametrize("v_up", [1.0, 3.0])
def test_mpc_z_v_auto_up_is_the_climb_speed_of_a_leg(v_up: float) -> None:
    task = GotoTask(dict(P, MPC_Z_V_AUTO_UP=v_up), (0.0, 0.0, 30.0), None)
    sim = Sim(task, pos=(0.0, 0.0, 2.0))
    sim.run(lambda: task.done)
    vz = np.array([sp.vel[2] for _, sp in sim.track])
    assert float(np.max(vz)) == pytest.approx(v_up, rel=1e-6)


@pytest.mark.parametrize(("alt_rad", "arrives"), [(0.8, True), (0.2, False)])
def test_nav_mc_alt_rad_is_the_vertical_acceptance_of_a_target(alt_rad: float, arrives: bool) -> None:
    """A vehicle that stays 0.5 m below the reference: arrived only where NAV_MC_ALT_RAD admits 0.5 m."""
    task = GotoTask(dict(P, NAV_MC_ALT_RAD=alt_rad), (3.0, 0.0, 5.0), None)
    t, pos = 1_000_000, (0.0, 0.0, 4.5)
    task.enter(t, pos, 0.0)
    for _ in range(2000):  # 20 s, the leg takes about 4
        t += DT_US
        sp = task.reference(t, pos, 0.0)
        pos = (sp.pos[0], sp.pos[1], sp.pos[2] - 0.5)
    assert task.done is arrives
