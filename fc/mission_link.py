"""The vehicle core's glue between the mission server (``fc.mission``) and the navigator (``fc.navigator``):
mission-protocol requests in, answers out (``fc.vehicle.Messages`` to the requesting link); the mission's state
and where AUTO.MISSION starts (:class:`fc.navigator.modes.MissionStart`) at each mode change, for the navigator,
which makes every mode's task (AUTO.MISSION's too); the navigator's progress
out as MISSION_CURRENT / MISSION_ITEM_REACHED on every link; DO_REPOSITION, DO_SET_MISSION_CURRENT and
SET_POSITION_TARGET_GLOBAL_INT (converted to the local frame, then the offboard setpoint path); a new stored
fence to the breach monitor (``fc.fence``), AUTO.RTL's destination among home and the rally points. No sockets:
links are named, the shell sends.

It talks to the vehicle core through :class:`MissionHost` only (the few things it reads and asks; fc.vehicle's
``Vehicle`` is one).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any, Protocol

from pymavlink.dialects.v20 import common as mavlink

from fc.commander import (
    LOITER,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MISSION,
    ORBIT,
    RTL,
)
from fc.fence import build_geofence, rtl_destination
from fc.mission import (
    GLOBAL_FRAMES,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_RALLY,
    MAX_TARGET_SPEED_MPS,
    MIN_TARGET_SPEED_MPS,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NOT_STARTED,
    RELATIVE_FRAMES,
    TARGET_ALT_LIMIT_M,
    MissionItem,
    Msg,
    item_from_wire,
)
from fc.navigator import MissionTask, Task
from fc.navigator.modes import GotoTarget, MissionStart
from fc.navigator.tasks import ORBIT_YAW_FRONT_TO_CENTER, OrbitTarget
from fc.replies import Ack, Messages

if TYPE_CHECKING:
    from fc.commander import Commander, Outcome, Readiness
    from fc.fence import FenceMonitor
    from fc.geo import GeoFrame
    from fc.mavlink.gcs import Command, GlobalTarget, MissionRequest
    from fc.mission import MissionServer
    from fc.navigator.modes import Navigator
    from fc.replies import Reply
    from sitl_common.plantlink import PlantState

MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_ORBIT = 34
INT32_MAX = 2**31 - 1
#: PX4's orbit limits: MC_ORBIT_RAD_MAX, FlightTaskOrbit's 1 m least radius and 2 m/s^2 largest centripetal
#: acceleration, MPC_XY_VEL_MAX's default (fc has no such parameters: these are PX4's defaults).
ORBIT_RADIUS_MIN_M = 1.0
ORBIT_RADIUS_MAX_M = 1000.0
ORBIT_ACC_MAX_MPS2 = 2.0
ORBIT_SPEED_MAX_MPS = 12.0
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_FRAME_LOCAL_NED = 1

_M = mavlink


class MissionHost(Protocol):
    """What :class:`MissionLink` reads and asks of the vehicle core: its stores and deciders, the state of the
    last tick, and the few actions it takes (replies out, a commander outcome applied, a setpoint submitted)."""

    replies: list[Reply]  # what the core answers (the shell sends it)
    missions: MissionServer
    commander: Commander
    navigator: Navigator
    geofence: FenceMonitor
    geo: GeoFrame
    home: tuple[float, float, float] | None
    wall_s: float

    @property
    def st(self) -> PlantState | None: ...

    def notify(self, severity: int, text: str, event: str, **detail: Any) -> None: ...

    def log_event(self, event: str, **detail: Any) -> None: ...

    def refusal(self, text: str, **detail: Any) -> None: ...

    def apply(self, out: Outcome, *, command: int, event: str | None = None) -> None: ...

    def readiness(self) -> Readiness: ...

    def submit_setpoint(self, fields: dict[str, Any]) -> None: ...

    def takeoff_target(self, z_now: float) -> float: ...


class MissionLink:
    def __init__(self, fc: MissionHost) -> None:
        self.fc = fc
        self._upload_link: str | None = None
        self._goto: GotoTarget | None = None  # a goto waiting for the mode change to AUTO.LOITER
        self._orbit_target: OrbitTarget | None = None  # the last DO_ORBIT (the orbit mode's task; after a failsafe too)

    # ---- protocol --------------------------------------------------------------------------------------
    def _send(self, link: str | None, msgs: list[Msg]) -> None:
        if msgs:
            self.fc.replies.append(Messages(msgs, link))
        self._texts()

    def _broadcast(self, msgs: list[Msg]) -> None:
        self._send(None, msgs)

    def _texts(self) -> None:
        server = self.fc.missions
        if server.texts:
            texts, server.texts = server.texts, []
            for text in texts:
                self.fc.notify(MAV_SEVERITY_WARNING, text, "mission")

    def on_request(self, link: str, req: MissionRequest) -> None:
        server = self.fc.missions
        msg, mid = req.msg, req.msg_id
        partner = (req.src_system, req.src_component)
        now = self.fc.wall_s
        mtype = int(getattr(msg, "mission_type", 0))
        version = server.version
        fence_version = server.versions[MAV_MISSION_TYPE_FENCE]
        rally_version = server.versions[MAV_MISSION_TYPE_RALLY]
        if mid == _M.MAVLINK_MSG_ID_MISSION_COUNT:
            self._upload_link = link
            out = server.count(partner, int(msg.count), mtype, now)
        elif mid in (_M.MAVLINK_MSG_ID_MISSION_ITEM_INT, _M.MAVLINK_MSG_ID_MISSION_ITEM):
            out = server.item(partner, item_from_wire(msg, as_int=mid == _M.MAVLINK_MSG_ID_MISSION_ITEM_INT), mtype,
                              now)
        elif mid == _M.MAVLINK_MSG_ID_MISSION_REQUEST_LIST:
            out = server.request_list(partner, mtype)
        elif mid in (_M.MAVLINK_MSG_ID_MISSION_REQUEST_INT, _M.MAVLINK_MSG_ID_MISSION_REQUEST):
            out = server.request_item(partner, int(msg.seq), mtype,
                                      as_int=mid == _M.MAVLINK_MSG_ID_MISSION_REQUEST_INT)
        elif mid == _M.MAVLINK_MSG_ID_MISSION_CLEAR_ALL:
            out = server.clear(partner, mtype)
        elif mid == _M.MAVLINK_MSG_ID_MISSION_SET_CURRENT:
            out = server.set_current_request(int(msg.seq))
            self._restart_mission_task()
        else:  # MISSION_ACK from the client: the end of a download
            out = []
        self._send(link, out)
        if server.version != version:
            self.fc.log_event("mission", items=len(server.items))
            if self.fc.commander.mode == MISSION:
                self._restart_mission_task()
        if server.versions[MAV_MISSION_TYPE_FENCE] != fence_version:
            self.fc.geofence.load(build_geofence(server.fence, self.fc.geo))
            self.fc.log_event("fence", items=len(server.fence))
        if server.versions[MAV_MISSION_TYPE_RALLY] != rally_version:
            self.fc.log_event("rally", items=len(server.rally))

    def pump(self, now: float) -> None:
        link = self._upload_link
        if link is not None:
            self._send(link, self.fc.missions.pump(now))

    # ---- commands -------------------------------------------------------------------------------------
    def on_command(self, link: str, req: Command) -> bool:

        if req.command == MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = req.params[0]
            ok = math.isfinite(seq) and 0 <= seq < len(self.fc.missions.items)
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
            self.fc.replies.append(Ack(req.command, result, req.src_system, req.src_component, link))
            if ok:
                self._broadcast(self.fc.missions.set_current_request(int(seq)))
                self._restart_mission_task()
            else:
                self.fc.notify(MAV_SEVERITY_WARNING, f"DO_SET_MISSION_CURRENT {seq!r}: no such item", "refused")
            return True
        handler = {MAV_CMD_DO_ORBIT: (self._orbit, "orbit"),
                   MAV_CMD_DO_REPOSITION: (self._reposition, "reposition")}.get(req.command)
        if handler is None:
            return False
        run, event = handler
        result, text = run(req)
        self.fc.replies.append(Ack(req.command, result, req.src_system, req.src_component, link))
        if text:
            self.fc.notify(MAV_SEVERITY_WARNING if result != MAV_RESULT_ACCEPTED else MAV_SEVERITY_INFO, text, event)
        return True

    def _reposition(self, req: Command) -> tuple[int, str | None]:
        """DO_REPOSITION (MAVSDK goto_location): AUTO.LOITER at lat/lon/alt (AMSL, or above home in a relative
        frame), param1 ground speed (m/s, -1 default), param4 yaw (rad, as PX4 and MAVSDK; NaN: keep)."""
        fc = self.fc
        cmd = fc.commander
        st = fc.st
        if not cmd.armed or st is None:
            return MAV_RESULT_DENIED, "Reposition denied: not armed"
        p = req.params
        lat, lon, alt = p[4], p[5], p[6]
        if math.isfinite(alt) and abs(alt) > TARGET_ALT_LIMIT_M:
            return MAV_RESULT_DENIED, f"Reposition denied: altitude beyond +-{TARGET_ALT_LIMIT_M / 1e3:.0f} km"
        if 0.0 < p[0] < MIN_TARGET_SPEED_MPS:
            return MAV_RESULT_DENIED, f"Reposition denied: speed below {MIN_TARGET_SPEED_MPS} m/s"
        if math.isfinite(p[0]) and p[0] > MAX_TARGET_SPEED_MPS:
            return MAV_RESULT_DENIED, f"Reposition denied: speed above {MAX_TARGET_SPEED_MPS:.0f} m/s"
        if req.frame >= 0 and req.frame in GLOBAL_FRAMES:
            lat, lon = lat * 1e-7, lon * 1e-7
        elif req.frame >= 0:
            return MAV_RESULT_DENIED, f"Reposition denied: frame {req.frame} not supported"
        here = st.pos
        if not (math.isfinite(lat) and math.isfinite(lon)) or (lat == 0.0 and lon == 0.0):
            e, n = here[0], here[1]
        elif not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return MAV_RESULT_DENIED, "Reposition denied: latitude/longitude out of range"
        else:
            e, n, _ = fc.geo.to_local(lat, lon, fc.geo.origin[2])
        if not math.isfinite(alt):
            z = here[2]
        elif req.frame in RELATIVE_FRAMES:
            z = (fc.home[2] if fc.home is not None else 0.0) + alt
        else:
            z = alt - fc.geo.origin[2]
        yaw = math.pi / 2.0 - p[3] if math.isfinite(p[3]) else None  # param4: NED yaw in rad, as PX4 reads it
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0.0 else None
        target = GotoTarget((e, n, z), yaw, speed)
        if cmd.mode == LOITER:
            fc.navigator.goto(target)
            return MAV_RESULT_ACCEPTED, None
        self._goto = target
        out = cmd.set_mode(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER[0], LOITER[1], fc.readiness())
        fc.apply(out, command=MAV_CMD_DO_SET_MODE)
        self._goto = None
        if out.result != MAV_RESULT_ACCEPTED:
            return MAV_RESULT_TEMPORARILY_REJECTED, out.text
        if out.changed is False:  # already AUTO.LOITER by another way (no mode change made the task)
            fc.navigator.goto(target)
        return MAV_RESULT_ACCEPTED, None

    def _orbit(self, req: Command) -> tuple[int, str | None]:
        """MAV_CMD_DO_ORBIT as PX4 (FlightTaskOrbit): param1 radius (m, > 0 clockwise, < 0 counter-clockwise;
        NaN: the orbit's, else 1 m), param2 speed (m/s; NaN: the orbit's, else 1 m/s), param3 yaw behaviour
        (ORBIT_YAW_BEHAVIOUR; NaN: the orbit's, else facing the centre), param5/6 the centre (degrees; degE7 in
        COMMAND_INT whatever its frame; NaN / INT32_MAX: the orbit's, else where the vehicle is), param7 its
        altitude (AMSL in any frame, as PX4 reads it; NaN: the orbit's, else the vehicle's). A radius outside
        1..MC_ORBIT_RAD_MAX (1000 m) is DENIED; the speed is clipped to PX4's MPC_XY_VEL_MAX (12 m/s) and
        lowered to sqrt(2 m/s^2 * radius) (PX4's largest centripetal acceleration)."""
        fc = self.fc
        cmd = fc.commander
        st = fc.st
        if not cmd.armed or st is None:
            return MAV_RESULT_DENIED, "Orbit denied: not armed"
        p = req.params
        prev = self._orbit_target if cmd.mode == ORBIT else None
        radius = abs(p[0]) if math.isfinite(p[0]) else (prev.radius_m if prev is not None else ORBIT_RADIUS_MIN_M)
        clockwise = p[0] > 0.0 if math.isfinite(p[0]) else (prev.clockwise if prev is not None else True)
        if not ORBIT_RADIUS_MIN_M <= radius <= ORBIT_RADIUS_MAX_M:
            return MAV_RESULT_DENIED, f"Orbit denied: radius {radius:g} m outside {ORBIT_RADIUS_MIN_M:g}.." \
                                      f"{ORBIT_RADIUS_MAX_M:g} m"
        speed = abs(p[1]) if math.isfinite(p[1]) else (prev.speed_mps if prev is not None else 1.0)
        speed = min(speed, ORBIT_SPEED_MAX_MPS, math.sqrt(ORBIT_ACC_MAX_MPS2 * radius))
        if speed <= 0.0:
            return MAV_RESULT_DENIED, "Orbit denied: speed 0"
        yaw_b = (int(p[2]) if math.isfinite(p[2]) and 0 <= p[2] <= 4
                 else prev.yaw_behaviour if prev is not None else ORBIT_YAW_FRONT_TO_CENTER)
        lat, lon, alt = p[4], p[5], p[6]
        if req.frame >= 0:  # COMMAND_INT: x, y in degE7 whatever the frame (PX4 reads them so)
            unset = lat == INT32_MAX or lon == INT32_MAX
            lat, lon = (math.nan, math.nan) if unset else (lat * 1e-7, lon * 1e-7)
        centre = prev.centre if prev is not None else None
        if math.isfinite(lat) and math.isfinite(lon):
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return MAV_RESULT_DENIED, "Orbit denied: latitude/longitude out of range"
            e, n, _ = fc.geo.to_local(lat, lon, fc.geo.origin[2])
            centre = (e, n)
        z = prev.z if prev is not None else None
        if math.isfinite(alt):
            if abs(alt) > TARGET_ALT_LIMIT_M:
                return MAV_RESULT_DENIED, f"Orbit denied: altitude beyond +-{TARGET_ALT_LIMIT_M / 1e3:.0f} km"
            z = alt - fc.geo.origin[2]  # AMSL in any frame, as PX4's orbit reads it (MAVSDK sends AMSL in a
            # relative frame)
        self._orbit_target = OrbitTarget(centre, z, radius, speed, clockwise, yaw_b)
        if cmd.mode == ORBIT:  # a new orbit while orbiting: its task anew, from where the vehicle is
            fc.navigator.orbit(self._orbit_target)
            return MAV_RESULT_ACCEPTED, None
        out = cmd.orbit()
        fc.apply(out, command=MAV_CMD_DO_ORBIT)
        return out.result, None

    def on_global_target(self, req: GlobalTarget) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT -> the local NED setpoint PX4 makes of it (same type_mask)."""
        fc = self.fc
        m = req.msg
        frame = int(m.coordinate_frame)
        if frame not in (_M.MAV_FRAME_GLOBAL_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _M.MAV_FRAME_GLOBAL,
                         _M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            fc.refusal(f"SET_POSITION_TARGET_GLOBAL_INT: frame {frame} not supported")
            return
        lat, lon = int(m.lat_int) * 1e-7, int(m.lon_int) * 1e-7
        ignore_pos = int(m.type_mask) & 0b111 == 0b111
        if ignore_pos:
            n = e = d = 0.0
        else:
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not math.isfinite(m.alt):
                fc.refusal("SET_POSITION_TARGET_GLOBAL_INT: position out of range")
                return
            e, n, _ = fc.geo.to_local(lat, lon, fc.geo.origin[2])
            if frame in (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                up = (fc.home[2] if fc.home is not None else 0.0) + float(m.alt)
            else:
                up = float(m.alt) - fc.geo.origin[2]
            d = -up
        fields: dict[str, Any] = {
            "coordinate_frame": MAV_FRAME_LOCAL_NED, "type_mask": int(m.type_mask),
            "time_boot_ms": int(m.time_boot_ms), "x": n, "y": e, "z": d, "vx": m.vx, "vy": m.vy, "vz": m.vz,
            "afx": m.afx, "afy": m.afy, "afz": m.afz, "yaw": m.yaw, "yaw_rate": m.yaw_rate,
        }
        fc.submit_setpoint(fields)

    # ---- the navigator --------------------------------------------------------------------------------
    def _to_local(self, item: MissionItem, pos: tuple[float, float, float]) -> tuple[float, float, float]:
        fc = self.fc
        if math.isnan(item.lat_deg) or math.isnan(item.lon_deg) or (item.lat_deg == 0.0 and item.lon_deg == 0.0):
            e, n = pos[0], pos[1]  # "here" (PX4 reads 0, 0 so for takeoff and land)
        else:
            e, n, _ = fc.geo.to_local(item.lat_deg, item.lon_deg, fc.geo.origin[2])
        if not math.isfinite(item.alt_m):
            z = pos[2]
        elif item.relative_alt:
            z = (fc.home[2] if fc.home is not None else 0.0) + item.alt_m
        else:
            z = item.alt_m - fc.geo.origin[2]
        return (e, n, z)

    def _mission_start(self) -> MissionStart:
        """Where AUTO.MISSION starts (a requested current item, else the current one; from 0 after a completed
        mission), the server's state set active."""
        server = self.fc.missions
        seq = server.take_requested_current()
        start = server.current if seq is None else seq
        if server.state == MISSION_STATE_COMPLETE or start >= len(server.items):
            start = 0
        server.current = start
        server.state = MISSION_STATE_ACTIVE
        return MissionStart(server.items, start, self._to_local)

    def _restart_mission_task(self) -> None:
        fc = self.fc
        if fc.commander.mode != MISSION:
            return
        fc.navigator.start_mission(self._mission_start(), home=fc.home if fc.home is not None else (0.0, 0.0, 0.0))

    def mode_changed(self) -> None:
        """The commander changed mode or the armed state: the navigator's task of the new mode (with the mission
        to fly in AUTO.MISSION), the mission's state."""
        fc = self.fc
        cmd = fc.commander
        server = fc.missions
        nav = fc.navigator
        old = nav.task
        if isinstance(old, MissionTask) and not cmd.armed and old.descending:  # landed at the mission's end
            self._broadcast(server.item_reached(old.seq))
            server.state = MISSION_STATE_COMPLETE
            self._broadcast([server.mission_current()])
        mission = self._mission_start() if cmd.armed and cmd.mode == MISSION and not cmd.offboard else None
        home = fc.home if fc.home is not None else (0.0, 0.0, 0.0)
        st = fc.st
        rtl_to = None
        if cmd.armed and cmd.mode == RTL and st is not None and server.rally:  # RTL_TYPE 0, the only one flown
            rtl_to = rtl_destination(st.pos, home, server.rally, fc.geo)
            fc.log_event("rtl_destination", enu=list(rtl_to), rally=rtl_to != home)
        nav.mode_changed(cmd.mode, armed=cmd.armed, offboard=cmd.offboard, goto=self._goto, home=home,
                         takeoff_target=fc.takeoff_target, mission=mission, orbit=self._orbit_target, rtl_to=rtl_to)
        server.in_mission_mode = cmd.mode == MISSION
        if not cmd.armed:
            if server.state == MISSION_STATE_ACTIVE:
                server.state = MISSION_STATE_NOT_STARTED
            return
        self._broadcast([server.mission_current()])

    def events(self, task: Task) -> None:
        if not task.events:
            return
        server = self.fc.missions
        out: list[Msg] = []
        for ev in task.take_events():
            if ev.kind == "reached":
                out += server.item_reached(ev.seq)
            elif ev.kind == "current":
                out += server.set_current(ev.seq)
            elif ev.kind == "complete":
                server.state = MISSION_STATE_COMPLETE
                out.append(server.mission_current())
                self.fc.notify(MAV_SEVERITY_INFO, "Mission finished", "mission_finished")
            elif ev.kind == "landing":
                self.fc.log_event("landing")
        self._broadcast(out)
