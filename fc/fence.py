"""Geofence and rally points as PX4 uses them: the items of mission types 1 (fence) and 2 (rally), stored and
checked as they arrive by ``fc.mission`` (PX4's ``mavlink_mission.cpp``), the stored fence turned into
local-frame areas (:mod:`fc.geofence`), the breach monitor with ``GF_ACTION``, and AUTO.RTL's destination
(``RTL_TYPE`` 0: the closest of home and the rally points, horizontally).

Fence items (QGroundControl's encoding, the MAVLink spec's): MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION /
_EXCLUSION, one item per vertex, param1 the polygon's vertex count (param2 the inclusion group, stored and given
back; PX4 ignores it, and so does fc: inside any one inclusion area is inside), x/y the vertex; a polygon is
``count`` consecutive items of the same command and count. MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION / _EXCLUSION:
param1 the radius (m), x/y the centre. Rally items: MAV_CMD_NAV_RALLY_POINT at x/y/z. Frames: MAV_FRAME_GLOBAL*.

Breach (checked at ``fc.vehicle.FAILSAFE_HZ`` while armed, as PX4's navigator does at its rate): outside the
stored fence (:meth:`fc.geofence.Geofence.inside`) or beyond GF_MAX_HOR_DIST / GF_MAX_VER_DIST of home. On the
transition into a breach: STATUSTEXT "Geofence violation" (critical, PX4's words) and GF_ACTION: 0 none (nothing
is checked), 1 warning (the STATUSTEXT only), 2 hold (AUTO.LOITER where it is), 3 return (hold COM_FAIL_ACT_T,
then AUTO.RTL), 5 land (hold COM_FAIL_ACT_T, then AUTO.LAND); 4 (terminate) is refused by the parameter table.
The failsafe stays until the user changes mode or the vehicle disarms, as PX4's. No predictive breach
(PX4's GF_PREDICT, experimental and off by default, is not implemented).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence

from fc.commander import (
    ACTION_HOLD,
    ACTION_LAND,
    ACTION_RTL,
    MAV_CMD_DO_SET_MODE,
    MAV_SEVERITY_CRITICAL,
    Commander,
)
from fc.geo import GeoFrame
from fc.geofence import Circle, Geofence, Polygon
from fc.mission import (
    INCLUSION_COMMANDS,
    POLYGON_COMMANDS,
    RELATIVE_FRAMES,
    MissionItem,
)
from fc.setpoint import Fence

#: GF_ACTION -> the failsafe action (0 none and 1 warning take none; fc.params refuses 4, terminate).
GF_NONE = 0
GF_WARNING = 1
GF_ACTIONS = {2: ACTION_HOLD, 3: ACTION_RTL, 5: ACTION_LAND}
BREACH_TEXT = "Geofence violation"
BREACH_CAUSE = "geofence violation"

Vec3 = tuple[float, float, float]


def build_geofence(items: Sequence[MissionItem], geo: GeoFrame) -> Geofence:
    """The stored (checked) fence items -> areas in ``geo``'s local frame."""
    areas: list[Polygon | Circle] = []
    alt = geo.origin[2]
    i = 0
    while i < len(items):
        it = items[i]
        inclusion = it.command in INCLUSION_COMMANDS
        if it.command in POLYGON_COMMANDS:
            count = round(it.params[0])
            en = tuple(geo.to_local(v.lat_deg, v.lon_deg, alt)[:2] for v in items[i:i + count])
            areas.append(Polygon(en, inclusion))
            i += count
        else:
            e, n, _ = geo.to_local(it.lat_deg, it.lon_deg, alt)
            areas.append(Circle((e, n), it.params[0], inclusion))
            i += 1
    return Geofence(tuple(areas))


def rally_local(item: MissionItem, geo: GeoFrame, home: Vec3) -> Vec3:
    """A rally point in the local frame (its altitude above home in a relative frame, else AMSL)."""
    e, n, _ = geo.to_local(item.lat_deg, item.lon_deg, geo.origin[2])
    z = home[2] + item.alt_m if item.frame in RELATIVE_FRAMES else item.alt_m - geo.origin[2]
    return (e, n, z)


def max_distance_fence(home: Vec3 | None, params: Mapping[str, float]) -> Fence | None:
    """GF_MAX_HOR_DIST / GF_MAX_VER_DIST around home (None: both 0, off, or no home yet): what the breach check
    and the offboard setpoints (fc.setpoint) are held to beside the stored fence."""
    if home is None or (params["GF_MAX_HOR_DIST"] <= 0.0 and params["GF_MAX_VER_DIST"] <= 0.0):
        return None
    return Fence(home, params["GF_MAX_HOR_DIST"], params["GF_MAX_VER_DIST"])


def rtl_destination(pos: Vec3, home: Vec3, rally: Sequence[MissionItem], geo: GeoFrame) -> Vec3:
    """RTL_TYPE 0 (PX4's ``RTL::findRtlDestination``): the rally point closest to ``pos`` horizontally if it is
    closer than home, else home."""
    best = home
    best_d = math.hypot(pos[0] - home[0], pos[1] - home[1])
    for item in rally:
        p = rally_local(item, geo, home)
        d = math.hypot(pos[0] - p[0], pos[1] - p[1])
        if d < best_d:
            best, best_d = p, d
    return best


class FenceMonitor:
    """Breach detection and GF_ACTION (module docstring); ``geofence`` is the stored fence's areas."""

    def __init__(self, commander: Commander, params: Mapping[str, float], *, apply: Callable[..., None],
                 notify: Callable[..., None], hold: Callable[[], None]) -> None:
        self.cmd = commander
        self.p = params
        self._apply = apply
        self._notify = notify
        self._hold = hold  # hold where the vehicle is (a breach in AUTO.LOITER: a goto's target is dropped)
        self.geofence = Geofence()
        self.breached = False
        self.breaches = 0

    def load(self, geofence: Geofence) -> None:
        """A new stored fence (an upload or a clear): breaches count afresh against it."""
        self.geofence = geofence
        self.breached = False

    def violation(self, pos: Vec3, limits: Fence | None) -> str | None:
        """Why ``pos`` (ENU) is outside the fence, or None."""
        if not self.geofence.empty and not self.geofence.inside(pos[0], pos[1]):
            return "outside the geofence"
        return None if limits is None else limits.violation(pos)

    def check(self, t_us: int, pos: Vec3 | None, limits: Fence | None) -> None:
        """At FAILSAFE_HZ: ``pos`` where the vehicle is, ``limits`` the GF_MAX_* fence around home (or None)."""
        if not self.cmd.armed or pos is None:
            self.breached = False
            return
        action = int(self.p["GF_ACTION"])
        if action == GF_NONE or (self.geofence.empty and limits is None):
            self.breached = False
            return
        reason = self.violation(pos, limits)
        if reason is None:
            self.breached = False
            return
        if self.breached:
            return
        self.breached = True
        self.breaches += 1
        self._notify(MAV_SEVERITY_CRITICAL, BREACH_TEXT, "geofence_breach", reason=reason, action=action,
                     pos_enu=list(pos))
        failsafe = GF_ACTIONS.get(action)
        if failsafe is not None:
            out = self.cmd.trigger_failsafe(BREACH_CAUSE, failsafe, t_us)
            self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")
            if not out.changed and self.cmd.failsafe == BREACH_CAUSE:
                self._hold()


__all__ = ["BREACH_TEXT", "FenceMonitor", "build_geofence", "max_distance_fence", "rtl_destination"]
