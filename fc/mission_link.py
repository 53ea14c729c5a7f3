"""The flight-controller process's glue between the GCS links, the mission server (``fc.mission``) and the
navigator (``fc.navigator``): mission-protocol requests in, answers out on the requesting link; the navigator
task of each mode (AUTO.MISSION, AUTO.RTL, AUTO.LOITER at a goto target); the navigator's progress out as
MISSION_CURRENT / MISSION_ITEM_REACHED on every link; DO_REPOSITION, DO_SET_MISSION_CURRENT and
SET_POSITION_TARGET_GLOBAL_INT (converted to the local frame, then the offboard setpoint path).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, Any

from pymavlink.dialects.v20 import common as mavlink

from fc.commander import (
    LAND,
    LOITER,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    MISSION,
    RTL,
    TAKEOFF,
)
from fc.mission import (
    GLOBAL_FRAMES,
    MISSION_STATE_ACTIVE,
    MISSION_STATE_COMPLETE,
    MISSION_STATE_NOT_STARTED,
    RELATIVE_FRAMES,
    MissionItem,
    Msg,
    item_from_wire,
)
from fc.navigator import GotoTask, LandTask, MissionTask, RtlTask, TakeoffTask, Task

if TYPE_CHECKING:
    from fc.app import FlightController
    from fc.mavlink.gcs import Command, GcsLink, GlobalTarget, MissionRequest

MAV_CMD_DO_REPOSITION = 192
MAV_CMD_DO_SET_MISSION_CURRENT = 224
MAV_FRAME_LOCAL_NED = 1

_M = mavlink


class MissionLink:
    def __init__(self, fc: FlightController) -> None:
        self.fc = fc
        self._upload_link: GcsLink | None = None
        self._goto: GotoTask | None = None  # a goto waiting for the mode change to AUTO.LOITER

    # ---- protocol --------------------------------------------------------------------------------------
    def _send(self, link: GcsLink, msgs: list[Msg]) -> None:
        if msgs:
            ob = link.outbox
            link.send(b"".join(ob.message(m.name, m.fields) for m in msgs))
        self._texts()

    def _broadcast(self, msgs: list[Msg]) -> None:
        for link in self.fc.links:
            self._send(link, msgs)

    def _texts(self) -> None:
        server = self.fc.missions
        if server.texts:
            texts, server.texts = server.texts, []
            for text in texts:
                self.fc._notify(MAV_SEVERITY_WARNING, text, "mission")

    def on_request(self, link: GcsLink, req: MissionRequest) -> None:
        server = self.fc.missions
        msg, mid = req.msg, req.msg_id
        partner = (req.src_system, req.src_component)
        now = self.fc._wall()
        mtype = int(getattr(msg, "mission_type", 0))
        version = server.version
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
            self.fc._log_event("mission", items=len(server.items))
            if self.fc.commander.mode == MISSION:
                self._restart_mission_task()

    def pump(self, now: float) -> None:
        link = self._upload_link
        if link is not None:
            self._send(link, self.fc.missions.pump(now))

    # ---- commands -------------------------------------------------------------------------------------
    def on_command(self, link: GcsLink, req: Command) -> bool:
        if req.command == MAV_CMD_DO_SET_MISSION_CURRENT:
            seq = req.params[0]
            ok = math.isfinite(seq) and 0 <= seq < len(self.fc.missions.items)
            result = MAV_RESULT_ACCEPTED if ok else MAV_RESULT_DENIED
            link.send(link.outbox.command_ack(req.command, result, req.src_system, req.src_component))
            if ok:
                self._broadcast(self.fc.missions.set_current_request(int(seq)))
                self._restart_mission_task()
            else:
                self.fc._notify(MAV_SEVERITY_WARNING, f"DO_SET_MISSION_CURRENT {seq!r}: no such item", "refused")
            return True
        if req.command == MAV_CMD_DO_REPOSITION:
            result, text = self._reposition(req)
            link.send(link.outbox.command_ack(req.command, result, req.src_system, req.src_component))
            if text:
                self.fc._notify(MAV_SEVERITY_WARNING if result != MAV_RESULT_ACCEPTED else MAV_SEVERITY_INFO,
                                text, "reposition")
            return True
        return False

    def _reposition(self, req: Command) -> tuple[int, str | None]:
        """DO_REPOSITION (MAVSDK goto_location): AUTO.LOITER at lat/lon/alt (AMSL, or above home in a relative
        frame), param1 ground speed (m/s, -1 default), param4 yaw (rad, as PX4 and MAVSDK; NaN: keep)."""
        fc = self.fc
        cmd = fc.commander
        st = fc._st
        if not cmd.armed or st is None:
            return MAV_RESULT_DENIED, "Reposition denied: not armed"
        p = req.params
        lat, lon, alt = p[4], p[5], p[6]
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
            z = (fc._home[2] if fc._home is not None else 0.0) + alt
        else:
            z = alt - fc.geo.origin[2]
        yaw = math.pi / 2.0 - p[3] if math.isfinite(p[3]) else None  # param4: NED yaw in rad, as PX4 reads it
        speed = p[0] if math.isfinite(p[0]) and p[0] > 0.0 else None
        task = GotoTask(fc._p, (e, n, z), yaw, speed)
        if cmd.mode == LOITER:
            fc.nav_task = task
            return MAV_RESULT_ACCEPTED, None
        self._goto = task
        out = cmd.set_mode(MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, LOITER[0], LOITER[1], fc._readiness())
        fc._apply(out, command=MAV_CMD_DO_SET_MODE)
        self._goto = None
        if out.result != MAV_RESULT_ACCEPTED:
            return MAV_RESULT_TEMPORARILY_REJECTED, out.text
        fc.nav_task = task
        return MAV_RESULT_ACCEPTED, None

    def on_global_target(self, req: GlobalTarget) -> None:
        """SET_POSITION_TARGET_GLOBAL_INT -> the local NED setpoint PX4 makes of it (same type_mask)."""
        fc = self.fc
        m = req.msg
        frame = int(m.coordinate_frame)
        if frame not in (_M.MAV_FRAME_GLOBAL_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _M.MAV_FRAME_GLOBAL,
                         _M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
            fc._refusal(f"SET_POSITION_TARGET_GLOBAL_INT: frame {frame} not supported")
            return
        lat, lon = int(m.lat_int) * 1e-7, int(m.lon_int) * 1e-7
        ignore_pos = int(m.type_mask) & 0b111 == 0b111
        if ignore_pos:
            n = e = d = 0.0
        else:
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0) or not math.isfinite(m.alt):
                fc._refusal("SET_POSITION_TARGET_GLOBAL_INT: position out of range")
                return
            e, n, _ = fc.geo.to_local(lat, lon, fc.geo.origin[2])
            if frame in (_M.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, _M.MAV_FRAME_GLOBAL_RELATIVE_ALT):
                up = (fc._home[2] if fc._home is not None else 0.0) + float(m.alt)
            else:
                up = float(m.alt) - fc.geo.origin[2]
            d = -up
        fields: dict[str, Any] = {
            "coordinate_frame": MAV_FRAME_LOCAL_NED, "type_mask": int(m.type_mask),
            "time_boot_ms": int(m.time_boot_ms), "x": n, "y": e, "z": d, "vx": m.vx, "vy": m.vy, "vz": m.vz,
            "afx": m.afx, "afy": m.afy, "afz": m.afz, "yaw": m.yaw, "yaw_rate": m.yaw_rate,
        }
        st = fc._st
        reason = fc.setpoints.submit(fc._now_us(), fc._wall(), att_enu=st.att if st is not None else (0.0, 0.0, 0.0),
                                     fence=fc._fence(), **fields)
        if reason is not None:
            fc._refusal(reason)
        else:
            fc._attitude_offboard = False
            fc._wait_suspended = False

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
            z = (fc._home[2] if fc._home is not None else 0.0) + item.alt_m
        else:
            z = item.alt_m - fc.geo.origin[2]
        return (e, n, z)

    def _restart_mission_task(self) -> None:
        fc = self.fc
        if fc.commander.mode != MISSION:
            return
        server = fc.missions
        seq = server.take_requested_current()
        start = server.current if seq is None else seq
        if server.state == MISSION_STATE_COMPLETE or start >= len(server.items):
            start = 0
        server.current = start
        server.state = MISSION_STATE_ACTIVE
        home = fc._home if fc._home is not None else (0.0, 0.0, 0.0)
        fc.nav_task = MissionTask(fc._p, server.items, start, self._to_local, home)

    def mode_changed(self) -> None:
        """The commander changed mode or the armed state: the navigator task of the new mode."""
        fc = self.fc
        cmd = fc.commander
        server = fc.missions
        old = fc.nav_task
        if isinstance(old, MissionTask) and not cmd.armed and old.descending:  # landed at the mission's end
            self._broadcast(server.item_reached(old.seq))
            server.state = MISSION_STATE_COMPLETE
            self._broadcast([server.mission_current()])
        fc.nav_task = None
        server.in_mission_mode = cmd.mode == MISSION
        if not cmd.armed:
            if server.state == MISSION_STATE_ACTIVE:
                server.state = MISSION_STATE_NOT_STARTED
            return
        if cmd.mode == MISSION:
            self._restart_mission_task()
        elif cmd.mode == RTL:
            fc.nav_task = RtlTask(fc._p, fc._home if fc._home is not None else (0.0, 0.0, 0.0))
        elif cmd.mode == LOITER and self._goto is not None:
            fc.nav_task = self._goto
        elif cmd.mode == TAKEOFF:
            fc.nav_task = TakeoffTask(fc._p, fc._takeoff_target)
        elif cmd.mode == LAND:
            fc.nav_task = LandTask(fc._p)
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
                self.fc._notify(MAV_SEVERITY_INFO, "Mission finished", "mission_finished")
            elif ev.kind == "landing":
                self.fc._log_event("landing")
        self._broadcast(out)
