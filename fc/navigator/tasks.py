"""The navigator's tasks (see ``fc.navigator``): AUTO.TAKEOFF, AUTO.LAND, AUTO.LOITER at a goto target,
AUTO.MISSION, AUTO.RTL. Each: ``enter(t_us, pos, yaw)``, ``reference(t_us, pos, yaw)``
(the setpoint at that simulated time, velocity and acceleration fed forward), ``events`` (drained by the caller),
``descending`` (the land detector's hint) and ``done``.

A leg is a :class:`fc.navigator.trajectory.Leg` (jerk-limited, time-optimal, Ruckig) at ``MPC_XY_CRUISE`` /
``MPC_Z_V_AUTO_UP`` / ``MPC_Z_V_AUTO_DN`` with ``MPC_ACC_HOR`` / ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX`` and
``MPC_JERK_AUTO``. A waypoint is reached when its leg has arrived and the vehicle is within
the acceptance radius (item param2, else ``NAV_ACC_RAD``) horizontally and ``NAV_MC_ALT_RAD`` vertically; it then
holds for the item's hold time (param1). AUTO.TAKEOFF climbs on such a leg at ``MPC_TKO_SPEED``. Landing
(AUTO.LAND, NAV_LAND, the end of RTL) speeds up from rest to ``MPC_LAND_SPEED`` jerk-limited
(:class:`fc.navigator.trajectory.Descent`: ``MPC_ACC_DOWN_MAX``, ``MPC_JERK_AUTO``) and descends on at that speed,
the reference kept at most ``LAND_LEASH_M`` below the vehicle, until the land detector disarms it.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping
from typing import Any, NamedTuple

from fc.control.cascade import Setpoint
from fc.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_JUMP,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_LOITER_TIME,
    MAV_CMD_NAV_RETURN_TO_LAUNCH,
    MAV_CMD_NAV_TAKEOFF,
    MissionItem,
)
from fc.navigator.trajectory import Descent, Leg, leg_limits, speed_change
from fc.params import FAILSAFE_PARAMS
from sitl_common.frames import wrap_pi

Vec3 = tuple[float, float, float]

#: The navigator's parameters: PX4's names; defaults, units and ranges in fc.params (the one table).
NAV_NAMES = ("MPC_XY_CRUISE", "MPC_ACC_HOR", "MPC_Z_V_AUTO_UP", "MPC_Z_V_AUTO_DN", "MPC_ACC_UP_MAX",
             "MPC_ACC_DOWN_MAX", "MPC_JERK_AUTO", "NAV_ACC_RAD", "NAV_MC_ALT_RAD", "RTL_RETURN_ALT", "RTL_DESCEND_ALT",
             "MPC_LAND_SPEED", "MIS_TAKEOFF_ALT", "MPC_TKO_SPEED", "MPC_LAND_ALT1", "MPC_LAND_ALT2", "RTL_CONE_ANG",
             "RTL_MIN_DIST")
NAV_DEFAULTS: dict[str, float] = {d.name: float(d.default) for d in FAILSAFE_PARAMS if d.name in NAV_NAMES}
LAND_LEASH_M = 1.0
#: A takeoff is complete within this of its altitude (once its reference got there).
TAKEOFF_DONE_M = 0.1


def gradual(x: float, x_low: float, x_high: float, y_low: float, y_high: float) -> float:
    """PX4's ``math::gradual``: ``y_low`` below ``x_low``, ``y_high`` above ``x_high``, linear between."""
    if x <= x_low:
        return y_low
    if x >= x_high:
        return y_high
    return y_low + (x - x_low) / (x_high - x_low) * (y_high - y_low)


def landing_descent(z0: float, ground_z: float, p: Mapping[str, float]) -> Descent:
    """The landing's profile from rest at ``z0`` as PX4's FlightTaskAuto schedules its speed by the height above
    ground (here home's, ``ground_z``: no distance sensor): ``MPC_Z_V_AUTO_DN`` above ``MPC_LAND_ALT1``,
    ``MPC_LAND_SPEED`` below ``MPC_LAND_ALT2``, in between linear in height (``gradual``). The speeds are
    reached jerk-limited (``MPC_ACC_DOWN_MAX``, ``MPC_JERK_AUTO``, as every change of speed here): the descent
    starts at the speed of its starting height, and from ``MPC_LAND_ALT1`` (or its start, if lower) slows to
    ``MPC_LAND_SPEED`` evenly by ``MPC_LAND_ALT2`` (the constant deceleration that spends the band, at most
    ``MPC_ACC_DOWN_MAX``: PX4's speed linear in height decelerates between 0.24 and 0.11 m/s^2 at the defaults,
    this at 0.18). From ``MPC_LAND_ALT2`` or below: ``MPC_LAND_SPEED`` throughout."""
    alt1, alt2 = p["MPC_LAND_ALT1"], p["MPC_LAND_ALT2"]
    v_land, a_max, j_max = p["MPC_LAND_SPEED"], p["MPC_ACC_DOWN_MAX"], p["MPC_JERK_AUTO"]
    h0 = z0 - ground_z
    v0 = gradual(h0, alt2, alt1, v_land, p["MPC_Z_V_AUTO_DN"])
    if v0 == v_land:
        return Descent(z0, -v_land, a_max=a_max, j_max=j_max)
    h_slow = min(h0, alt1)  # where the slowing starts (the profile's height when it gets there)
    band = h_slow - alt2
    a_slow = a_max if band <= 0.0 else min(a_max, abs(v0 * v0 - v_land * v_land) / (2.0 * band))
    return Descent(z0, -v0, a_max=a_max, j_max=j_max, then=(ground_z + h_slow, -v_land, a_slow))


def rtl_return_z(pos: Vec3, home: Vec3, p: Mapping[str, float]) -> float:
    """The altitude (local z, m) AUTO.RTL returns at, as PX4 1.14+'s ``RTL::computeReturnAltitude`` for a
    multicopter: ``RTL_RETURN_ALT`` above home, but within ``RTL_MIN_DIST`` of home (horizontally) no higher
    than the ``RTL_CONE_ANG`` cone above home (its half-angle clamped to 1..89 deg) and no lower than twice
    ``NAV_ACC_RAD``; within ``NAV_ACC_RAD``, twice the distance; never below where the vehicle is (it does not
    descend to return). ``RTL_CONE_ANG`` 0: ``RTL_RETURN_ALT`` wherever it is."""
    top = home[2] + p["RTL_RETURN_ALT"]
    cone = p["RTL_CONE_ANG"]
    if cone <= 0.0:
        return max(pos[2], top)
    dist = math.hypot(pos[0] - home[0], pos[1] - home[1])
    acc = p["NAV_ACC_RAD"]
    if dist <= acc:
        z = home[2] + 2.0 * dist
    else:
        z = top
        if dist <= p["RTL_MIN_DIST"]:
            half = math.radians(min(max(cone, 1.0), 89.0))
            z = min(home[2] + dist / math.tan(half), z)
        z = max(z, home[2] + 2.0 * acc)
    return max(z, pos[2])


class Event(NamedTuple):
    kind: str  # "reached" (seq), "current" (seq), "complete", "landing", "rtl"
    seq: int = -1


class Task:
    """Base: hold ``target`` (ENU) after flying a leg there."""

    descending = False

    def __init__(self, params: Mapping[str, float]) -> None:
        self.p = params
        self.events: list[Event] = []
        self.done = False
        self._leg: Leg | None = None
        self._leg_t0 = 0
        self._yaw = 0.0
        self._speed: float | None = None  # DO_CHANGE_SPEED (m/s), None: MPC_XY_CRUISE
        self._descent: Descent | None = None  # the landing's profile, from its start
        self._descent_t0 = 0
        self._descent_dz = 0.0  # how far the leash has held the profile up (m)

    def take_events(self) -> list[Event]:
        ev, self.events = self.events, []
        return ev

    def _fly_to(self, t_us: int, start: Vec3, target: Vec3) -> None:
        p = self.p
        v_xy = self._speed if self._speed is not None else p["MPC_XY_CRUISE"]
        lim = leg_limits(start, target, v_xy=v_xy, v_up=p["MPC_Z_V_AUTO_UP"], v_down=p["MPC_Z_V_AUTO_DN"],
                         a_xy=p["MPC_ACC_HOR"], a_up=p["MPC_ACC_UP_MAX"], a_down=p["MPC_ACC_DOWN_MAX"],
                         j=p["MPC_JERK_AUTO"])
        self._leg = Leg(start, target, v_max=lim.v_max, a_max=lim.a_max, d_max=lim.d_max, j_max=lim.j_max)
        self._leg_t0 = t_us

    def _leg_sp(self, t_us: int) -> Setpoint:
        leg = self._leg
        assert leg is not None
        pos, vel, acc = leg.sample((t_us - self._leg_t0) * 1e-6)
        return Setpoint(pos, vel, acc, yaw_rad=self._yaw)

    def _arrived(self, t_us: int, pos: Vec3, radius_m: float | None = None) -> bool:
        leg = self._leg
        if leg is None or (t_us - self._leg_t0) * 1e-6 < leg.duration_s:
            return False
        e = leg.end
        r = radius_m if radius_m is not None and radius_m > 0.0 else self.p["NAV_ACC_RAD"]
        return math.hypot(pos[0] - e[0], pos[1] - e[1]) <= r and abs(pos[2] - e[2]) <= self.p["NAV_MC_ALT_RAD"]

    def _land_sp(self, t_us: int, pos: Vec3, xy: tuple[float, float], z0: float | None = None, *,
                 ground_z: float = 0.0) -> Setpoint:
        """Descend above ``xy`` from ``z0`` (None: where the vehicle is) on the jerk-limited landing profile
        (:func:`landing_descent`: PX4's speeds by height above ``ground_z``, home's), with its velocity and
        acceleration fed forward, the reference leashed to the vehicle (at most LAND_LEASH_M below it: on the
        ground it stays there, pushing down, until the land detector fires)."""
        self.descending = True
        d = self._descent
        if d is None:
            d = self._descent = landing_descent(pos[2] if z0 is None else z0, ground_z, self.p)
            self._descent_t0, self._descent_dz = t_us, 0.0
        z, vz, az = d.sample((t_us - self._descent_t0) * 1e-6)
        z += self._descent_dz
        floor = pos[2] - LAND_LEASH_M
        if z < floor:  # the leash: the profile goes on from here
            self._descent_dz += floor - z
            z = floor
        return Setpoint((xy[0], xy[1], z), (0.0, 0.0, vz), (0.0, 0.0, az), yaw_rad=self._yaw)


class TakeoffTask(Task):
    """AUTO.TAKEOFF: straight up from where it was entered to ``target_z(z_now)`` (the process's rule:
    NAV_TAKEOFF's altitude or MIS_TAKEOFF_ALT above home) on a jerk-limited leg (:class:`Leg`) at
    ``MPC_TKO_SPEED`` with ``MPC_ACC_UP_MAX`` / ``MPC_ACC_DOWN_MAX`` and ``MPC_JERK_AUTO`` (PX4's auto modes
    smooth the takeoff with these); ``done`` once the leg has arrived and the vehicle is within
    ``TAKEOFF_DONE_M`` of it."""

    def __init__(self, params: Mapping[str, float], target_z: Callable[[float], float]) -> None:
        super().__init__(params)
        self._target_fn = target_z
        self.target_z = 0.0

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self._yaw = yaw
        self.target_z = self._target_fn(pos[2])
        p = self.p
        start, end = pos, (pos[0], pos[1], self.target_z)
        speed = p["MPC_TKO_SPEED"]
        lim = leg_limits(start, end, v_xy=speed, v_up=speed, v_down=speed, a_xy=p["MPC_ACC_HOR"],
                         a_up=p["MPC_ACC_UP_MAX"], a_down=p["MPC_ACC_DOWN_MAX"], j=p["MPC_JERK_AUTO"])
        self._leg = Leg(start, end, v_max=lim.v_max, a_max=lim.a_max, d_max=lim.d_max, j_max=lim.j_max)
        self._leg_t0 = t_us

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._leg is None:
            self.enter(t_us, pos, yaw)
        leg = self._leg
        assert leg is not None
        if not self.done and (t_us - self._leg_t0) * 1e-6 >= leg.duration_s \
                and abs(pos[2] - self.target_z) < TAKEOFF_DONE_M:
            self.done = True
        return self._leg_sp(t_us)


class LandTask(Task):
    """AUTO.LAND: down at ``MPC_LAND_SPEED`` where it was entered, the reference leashed to the vehicle (at most
    ``LAND_LEASH_M`` below it); the land detector ends it (disarm)."""

    descending = True

    def __init__(self, params: Mapping[str, float], home: Vec3 | None = None) -> None:
        super().__init__(params)
        self._xy: tuple[float, float] | None = None
        self._ground_z = 0.0 if home is None else home[2]  # the landing profile's heights are above home

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self._xy, self._yaw = (pos[0], pos[1]), yaw
        self._descent = None

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._xy is None:
            self.enter(t_us, pos, yaw)
        assert self._xy is not None
        return self._land_sp(t_us, pos, self._xy, ground_z=self._ground_z)


class GotoTask(Task):
    """AUTO.LOITER at a target (DO_REPOSITION, SET_POSITION_TARGET_GLOBAL_INT): a leg there, then hold it."""

    def __init__(self, params: Mapping[str, float], target: Vec3, yaw_rad: float | None,
                 speed_mps: float | None = None) -> None:
        super().__init__(params)
        self.target = target
        self._target_yaw = yaw_rad
        if speed_mps is not None and speed_mps > 0.0:
            self._speed = speed_mps

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self._yaw = yaw if self._target_yaw is None else self._target_yaw
        self._fly_to(t_us, pos, self.target)

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._leg is None:
            self.enter(t_us, pos, yaw)
        if not self.done and self._arrived(t_us, pos):
            self.done = True
        return self._leg_sp(t_us)


class RtlTask(Task):
    """AUTO.RTL: climb to the return altitude (:func:`rtl_return_z`: ``RTL_RETURN_ALT`` above home, lower near
    home by PX4's cone; never down), fly home at that altitude, descend to ``RTL_DESCEND_ALT``, land (the land
    detector disarms). ``home`` is the destination (home, or the rally point ``fc.fence.rtl_destination``
    chose: the cone and the altitudes are above it, as PX4's); ``ground_z`` the ground the landing profile's
    heights count from (home's, as PX4's height above the local origin without a distance sensor)."""

    def __init__(self, params: Mapping[str, float], home: Vec3, *, ground_z: float | None = None) -> None:
        super().__init__(params)
        self.home = home
        self.ground_z = home[2] if ground_z is None else ground_z
        self.phase = "climb"

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self._yaw = yaw
        self.phase = "climb"
        self._fly_to(t_us, pos, (pos[0], pos[1], rtl_return_z(pos, self.home, self.p)))

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._leg is None:
            self.enter(t_us, pos, yaw)
        leg = self._leg
        assert leg is not None
        if self.phase == "land":
            return self._land_sp(t_us, pos, (self.home[0], self.home[1]), leg.end[2], ground_z=self.ground_z)
        if self._arrived(t_us, pos, radius_m=1.0):
            end = leg.end
            if self.phase == "climb":
                self.phase = "return"
                self._fly_to(t_us, end, (self.home[0], self.home[1], end[2]))
            elif self.phase == "return":
                self.phase = "descend"
                z = min(end[2], self.home[2] + self.p["RTL_DESCEND_ALT"])
                self._fly_to(t_us, end, (end[0], end[1], z))
            else:
                self.phase = "land"
                self.events.append(Event("landing"))
                return self._land_sp(t_us, pos, (self.home[0], self.home[1]), end[2], ground_z=self.ground_z)
        return self._leg_sp(t_us)


class MissionTask(Task):
    """AUTO.MISSION over ``items`` from ``start_seq``; ``to_local(item) -> ENU`` places an item (None: here)."""

    def __init__(self, params: Mapping[str, float], items: list[MissionItem], start_seq: int,
                 to_local: Callable[[MissionItem, Vec3], Vec3], home: Vec3) -> None:
        super().__init__(params)
        self.items = items
        self.seq = start_seq
        self._to_local = to_local
        self.home = home
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> jumps taken
        self._hold_until: int | None = None
        self._sub: RtlTask | None = None
        self._landing = False
        self._hold_sp: Setpoint | None = None

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        self._yaw = yaw
        self.events.append(Event("current", self.seq))
        self._start_item(t_us, pos)

    def _start_item(self, t_us: int, pos: Vec3) -> None:
        """Run the DO items at ``seq``, then start the leg of the NAV item there (or complete)."""
        guard = 0
        while self.seq < len(self.items):
            guard += 1
            if guard > 10 * len(self.items) + 10:  # a jump loop with nothing to fly: stop
                break
            it = self.items[self.seq]
            if it.command == MAV_CMD_DO_CHANGE_SPEED:
                speed = it.params[1]
                if math.isfinite(speed) and speed > 0.0:
                    self._speed = speed
                self._next(reached=True)
                continue
            if it.command == MAV_CMD_DO_JUMP:
                target, repeat = int(it.params[0]), int(it.params[1])
                taken = self._jumps.get(it.seq, 0)
                if repeat < 0 or taken < repeat:
                    self._jumps[it.seq] = taken + 1
                    self.events.append(Event("reached", it.seq))
                    self.seq = target
                    self.events.append(Event("current", self.seq))
                else:
                    self._next(reached=True)
                continue
            if it.command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
                self._sub = RtlTask(self.p, self.home)
                self._sub._speed = self._speed
                self._sub.enter(t_us, pos, self._yaw)
                return
            target = self._to_local(it, pos)
            if it.command == MAV_CMD_NAV_TAKEOFF:
                target = (pos[0], pos[1], target[2])
            elif it.command == MAV_CMD_NAV_LAND:
                target = (target[0], target[1], pos[2])  # over the landing point first, then descend
            if math.isfinite(it.params[3]) and it.command != MAV_CMD_NAV_TAKEOFF:
                self._yaw = math.radians(90.0 - it.params[3])  # param4: yaw, deg clockwise from north (ENU yaw)
            self._fly_to(t_us, self._leg.end if self._leg is not None else pos, target)
            self._hold_sp = None
            self._hold_until = None
            return
        self._complete()

    def _next(self, *, reached: bool) -> None:
        if reached:
            self.events.append(Event("reached", self.seq))
        self.seq += 1
        if self.seq < len(self.items):
            self.events.append(Event("current", self.seq))

    def _complete(self) -> None:
        if not self.done:
            self.done = True
            self.events.append(Event("complete"))

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._leg is None and self._sub is None and not self.done:
            self.enter(t_us, pos, yaw)
        if self._sub is not None:
            sp = self._sub.reference(t_us, pos, yaw)
            self.descending = self._sub.descending
            for ev in self._sub.take_events():
                self.events.append(ev)
            return sp
        if self.done:
            if self._hold_sp is None:
                self._hold_sp = Setpoint(pos, yaw_rad=self._yaw) if self._leg is None else self._leg_sp(t_us)
            return self._hold_sp
        it = self.items[self.seq]
        if self._landing:
            end = self._leg.end if self._leg else pos
            return self._land_sp(t_us, pos, (end[0], end[1]), end[2], ground_z=self.home[2])
        radius = it.params[1] if it.command == 16 and math.isfinite(it.params[1]) else None
        if self._hold_until is None and self._arrived(t_us, pos, radius):
            if it.command == MAV_CMD_NAV_LAND:
                self._landing = True
                self.events.append(Event("landing"))
                end = self._leg.end  # type: ignore[union-attr]
                return self._land_sp(t_us, pos, (end[0], end[1]), end[2], ground_z=self.home[2])
            hold = it.params[0] if it.command in (16, MAV_CMD_NAV_LOITER_TIME) and math.isfinite(it.params[0]) \
                else 0.0
            self._hold_until = t_us + round(max(0.0, hold) * 1e6)
        if self._hold_until is not None and t_us >= self._hold_until:
            sp = self._leg_sp(t_us)
            self._next(reached=True)
            self._start_item(t_us, pos)
            return sp if self.done else self._leg_sp(t_us)
        return self._leg_sp(t_us)


# ORBIT_YAW_BEHAVIOUR (MAV_CMD_DO_ORBIT param3).
ORBIT_YAW_FRONT_TO_CENTER = 0
ORBIT_YAW_INITIAL_HEADING = 1
ORBIT_YAW_UNCONTROLLED = 2
ORBIT_YAW_FRONT_TANGENT = 3
ORBIT_YAW_RC_CONTROLLED = 4


class OrbitTarget(NamedTuple):
    """A DO_ORBIT as the task flies it: centre (ENU east, north; None: where the vehicle is when it starts), the
    altitude (local z; None: the vehicle's), radius (m, > 0), speed (m/s, > 0), clockwise seen from above, the
    ORBIT_YAW_BEHAVIOUR."""

    centre: tuple[float, float] | None
    z: float | None
    radius_m: float
    speed_mps: float
    clockwise: bool
    yaw_behaviour: int


class OrbitTask(Task):
    """PX4's orbit (FlightTaskOrbit) as a reference the paper's position loop can fly: a leg (jerk-limited, as
    every leg) to the nearest point of the circle at the orbit's altitude (PX4's perpendicular approach), then
    round the circle, the speed along it brought from rest to ``speed_mps`` jerk-limited (``MPC_ACC_HOR``,
    ``MPC_JERK_AUTO``) and held, with the circle's tangential and centripetal acceleration fed forward. Yaw:
    facing the centre (PX4's default) or along the tangent, with the orbit's rate fed forward; the heading at the
    start for HOLD_INITIAL_HEADING, and for UNCONTROLLED and RC_CONTROLLED too (fc has no RC and always flies a
    yaw reference). ``done`` never: the orbit goes on until another mode."""

    def __init__(self, params: Mapping[str, float], target: OrbitTarget) -> None:
        super().__init__(params)
        self.target = target
        self.centre = (0.0, 0.0)
        self.z = 0.0
        self._theta0 = 0.0
        self._initial_yaw = 0.0
        self._speed_traj: Any = None
        self._circle_t0: int | None = None

    def enter(self, t_us: int, pos: Vec3, yaw: float) -> None:
        tgt = self.target
        self._initial_yaw = yaw
        self.centre = tgt.centre if tgt.centre is not None else (pos[0], pos[1])
        self.z = tgt.z if tgt.z is not None else pos[2]
        dx, dy = pos[0] - self.centre[0], pos[1] - self.centre[1]
        # The nearest point of the circle; from the centre itself, the one ahead of the vehicle.
        self._theta0 = math.atan2(dy, dx) if math.hypot(dx, dy) > 1e-6 else yaw
        start = self._circle_point(self._theta0)
        self._yaw = wrap_pi(self._circle_yaw(self._theta0))  # the approach turns to the orbit's heading
        self._fly_to(t_us, pos, (start[0], start[1], self.z))
        self._circle_t0 = None

    def _circle_point(self, theta: float) -> tuple[float, float]:
        r = self.target.radius_m
        return self.centre[0] + r * math.cos(theta), self.centre[1] + r * math.sin(theta)

    def _circle_yaw(self, theta: float) -> float:
        b = self.target.yaw_behaviour
        if b == ORBIT_YAW_FRONT_TO_CENTER:
            return theta + math.pi
        if b == ORBIT_YAW_FRONT_TANGENT:
            return theta - math.pi / 2.0 if self.target.clockwise else theta + math.pi / 2.0
        return self._initial_yaw

    def reference(self, t_us: int, pos: Vec3, yaw: float) -> Setpoint:
        if self._leg is None:
            self.enter(t_us, pos, yaw)
        leg = self._leg
        assert leg is not None
        if self._circle_t0 is None:
            if (t_us - self._leg_t0) * 1e-6 < leg.duration_s:
                return self._leg_sp(t_us)
            self._circle_t0 = t_us  # the leg is done: round the circle from its end
            p = self.p
            self._speed_traj = speed_change(0.0, 0.0, self.target.speed_mps, p["MPC_ACC_HOR"], p["MPC_JERK_AUTO"])
        tau = (t_us - self._circle_t0) * 1e-6
        traj = self._speed_traj
        ramp = float(traj.duration)
        v_set = self.target.speed_mps
        if tau >= ramp:
            s_end = float(traj.at_time(ramp)[0][0])
            s, sd, sdd = s_end + v_set * (tau - ramp), v_set, 0.0
        else:
            ps, vs, as_ = traj.at_time(tau)
            s, sd, sdd = ps[0], vs[0], as_[0]
        r = self.target.radius_m
        sign = -1.0 if self.target.clockwise else 1.0  # ENU: counter-clockwise is the positive angle
        theta = self._theta0 + sign * s / r
        c, sn = math.cos(theta), math.sin(theta)
        x, y = self._circle_point(theta)
        w = sign * sd / r  # angular rate, rad/s
        vel = (-sn * sign * sd, c * sign * sd, 0.0)
        acc = (-sn * sign * sdd - c * sd * sd / r, c * sign * sdd - sn * sd * sd / r, 0.0)
        b = self.target.yaw_behaviour
        turning = b in (ORBIT_YAW_FRONT_TO_CENTER, ORBIT_YAW_FRONT_TANGENT)
        return Setpoint((x, y, self.z), vel, acc, yaw_rad=wrap_pi(self._circle_yaw(theta)),
                        yaw_rate_radps=w if turning else 0.0)
