"""The vehicle core: the flight controller without sockets and without a clock.

Time comes in as arguments: the simulated time ``t_us`` of each plant state, and the wall time ``wall_s`` where
PX4-like double-clock loss checks and the mission upload's retries need it. The process shell (``fc.app``) feeds
it and sends what it answers:

- ``on_state(t_us, state, odo)`` at each new plant state: the answer (HIL_ACTUATOR_CONTROLS and the ``/fc/tick``
  record) framed by ``fc.exchange`` in the vehicle's arena (the cascade runs armed, zero controls disarmed);
  then, once the reply is on its way, ``after_state(t_us, wall_s=...)``: commander outcomes of the tick, the
  failsafe monitor and the navigator's progress at FAILSAFE_HZ;
- ``handle(request, link=..., wall_s=...) -> replies`` for what a GCS link decoded (``fc.mavlink.gcs``: commands,
  mode requests, offboard setpoints, GCS HEARTBEATs, the mission protocol);
- ``status()``: the snapshot (:class:`Status`: mode, armed, failsafe, landed state, task, setpoint, home,
  battery, mission, estimates), the one read interface: telemetry (``fc.mavlink.assembly``), the onboard log's
  ``/fc/status`` records, the Foxglove output derived from them and tests read it.

Replies are typed (:class:`Ack`, :class:`Text`, :class:`Heartbeat`, :class:`LogEvent`, :class:`Say`,
:class:`Refusal`, :class:`Messages`); the shell encodes them per link. Everything the core produced between two
calls is in ``replies`` (``take_replies()`` drains it).

Pieces: ``Commander`` (modes, arming; ``fc.commander``), ``FailsafeMonitor`` (``fc.failsafe``), ``Navigator``
(one task per mode; ``fc.navigator``), ``SetpointStore`` (offboard samples and the attitude target;
``fc.setpoint``), ``MissionServer`` with its glue (``fc.mission``, ``fc.mission_link``), the land detector, the
battery model and the cascade (``fc.control``).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from fc.battery import Battery
from fc.commander import (
    LAND,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_RESULT_ACCEPTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    TAKEOFF,
    Commander,
    LandDetector,
    Outcome,
    Readiness,
    decode_custom_mode,
)
from fc.config import FcConfig
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.exchange import CORE_TICK, LANDED_NOW, cascade_of, exchange, new_arena, record_of
from fc.failsafe import FailsafeMonitor
from fc.fence import FenceMonitor, max_distance_fence
from fc.geo import DEFAULT_HOME, GeoFrame
from fc.mavlink.gcs import AttitudeTargetRequest, Command, GlobalTarget, MissionRequest, ModeRequest, PositionTarget
from fc.mavlink.plant import ZERO_CONTROLS
from fc.mission import MissionServer
from fc.mission_link import MissionLink
from fc.navigator import TakeoffTask
from fc.navigator.modes import Navigator
from fc.params import FAILSAFE_PARAMS, ParamStore
from fc.replies import HEARTBEAT, Ack, Heartbeat, LogEvent, Messages, Refusal, Reply, Say, Text
from fc.scheduler import Divider
from fc.setpoint import MAV_FRAME_BODY_NED, SetpointError, SetpointStore, attitude_from_target, local_ned_values
from fc.state import field, odometry, views
from fc.status import Status, snapshot
from sitl_common import plantlink
from sitl_common.plantlink import PlantState

#: Failsafe checks and the AUTO modes' progress run at this rate (simulated time).
FAILSAFE_HZ = 50
#: The commander's parameters (fc.params.FAILSAFE_PARAMS: names and defaults live there, in one table).
FAILSAFE_NAMES: tuple[str, ...] = tuple(d.name for d in FAILSAFE_PARAMS)
MAV_TYPE_GCS = 6

_ZERO3 = (0.0, 0.0, 0.0)
_new_setpoint = tuple.__new__  # Setpoint from its five fields in order (its keyword __new__ costs more)
_NO_REPLIES: tuple[Reply, ...] = ()

__all__ = ["HEARTBEAT", "Ack", "Heartbeat", "LogEvent", "Messages", "Refusal", "Reply", "Say", "Status", "Text",
           "Vehicle"]


class Vehicle:
    """The core (module docstring). ``param_store`` holds every tunable; ``home`` the geodetic origin."""

    t_now = field("t_now")  # simulated time of the state being handled / last handled (0 before the first)
    t_arm = field("t_arm", optional=True)
    armed = field("armed")  # the armed flag of the last tick (what the reply says)
    ticked = field("ticked")  # the cascade ran at the last state
    offboard_horizon_us = field("horizon_us")
    of_wait = field("of_wait")

    @property
    def sp(self) -> Setpoint:
        """The setpoint flown at the last tick."""
        r = self.views["sp"][0].tolist()
        return _new_setpoint(Setpoint, ((r[0], r[1], r[2]), (r[3], r[4], r[5]), (r[6], r[7], r[8]), r[9], r[10]))

    @sp.setter
    def sp(self, sp: Setpoint) -> None:
        self.views["sp"][0] = (*sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps)

    @property
    def controls(self) -> tuple[float, float, float, float]:
        """The controls of the last tick: the cascade's, zero disarmed."""
        return self.cascade.controls if self.armed else ZERO_CONTROLS

    def __init__(self, config: FcConfig, *, param_store: ParamStore | None = None,
                 home: tuple[float, float, float] = DEFAULT_HOME) -> None:
        #: The per-exchange state (``fc.state``): the core's objects below are views of it, fc.exchange runs on it.
        self.arena = new_arena()  # fc.exchange's one array: the record, its byte buffers, the cascade's arrays
        self.record = r = record_of(self.arena)
        self.views = v = views(r)
        self._kept = v["kept"]
        self.cascade = Cascade(config, record=r, arrays=cascade_of(self.arena))
        self.param_store = param_store if param_store is not None else ParamStore(config)
        self.commander = Commander(record=r)
        self.setpoints = SetpointStore(record=r)
        self.geo = GeoFrame(home)
        self.missions = MissionServer()  # fc.mission: beside the parameter server
        self.replies: list[Reply] = []
        self._p = {d.name: float(d.default) for d in FAILSAFE_PARAMS}  # the commander's (refreshed at housekeeping)
        self.read_params()
        self.navigator = Navigator(self._p, self.setpoints, record=r)
        self.land = LandDetector(record=r)
        self._g = r["hover_mps2"] = config.model.gravity_mps2
        self.battery = Battery(self._p)
        # Commander outcomes (outcome, command, event) of a tick, applied after the reply.
        self.pending: list[tuple[Outcome, int, str | None]] = []
        self.failsafe = FailsafeMonitor(self.commander, self.setpoints, self.battery, self.land, self.cascade,
                                        self._p, gravity_mps2=self._g, apply=self.apply, notify=self.notify,
                                        defer=self._defer)
        self.geofence = FenceMonitor(self.commander, self._p, apply=self.apply, notify=self.notify,
                                     hold=self.navigator.hold_here)
        self._mission_io = MissionLink(self)
        self.fs_div = Divider(FAILSAFE_HZ)
        # Time base (simulated) and the tick's results.
        self.t_now = 0
        self.t_arm = None
        self.sp = Setpoint(_ZERO3)
        self.armed = False
        self.ticked = False
        self._st: PlantState | None = None
        self._odo: Any = None  # the state's raw fields (the plant link's odometry: quaternion, body rates)
        self.home: tuple[float, float, float] | None = None
        self.gps: plantlink.GpsReport | None = None  # the last HIL_GPS from simlink (None: it sends none)
        self.plant_up = False  # set by the shell (wall-clock liveness of the plant link)
        self.wall_s = 0.0  # the wall time of the call being handled
        self.setpoint_attitude_refused = 0

    # ---- parameters ------------------------------------------------------------------------------------------
    def read_params(self) -> None:
        """The commander's parameters from the ParamStore (the table's defaults for names it does not hold)."""
        store = self.param_store
        p = self._p
        for name in FAILSAFE_NAMES:
            if name in store:
                p[name] = float(store.get(name))
        self.offboard_horizon_us = round(p["COM_OF_LOSS_T"] * 1e6)  # per tick: computed here, once
        self.of_wait = p["SIM_OF_WAIT"] == 1

    @property
    def params(self) -> dict[str, float]:
        return self._p

    def params_changed(self, names: Sequence[str]) -> None:
        """Accepted parameter changes: the cascade reads the new configuration at its next tick."""
        store = self.param_store
        if any(store.definition(n).path is not None for n in names):
            self.cascade.configure(store.to_config())
        values = [store.get(n) for n in names]
        self.read_params()  # the commander's parameters too, at once (SIM_OF_WAIT must act on this tick)
        self.log_event("param", names=list(names), values=values)
        self.say("fc: param " + ", ".join(f"{n}={v:g}" for n, v in zip(names, values)))

    # ---- plant states ----------------------------------------------------------------------------------------
    @property
    def st(self) -> PlantState | None:
        """The plant state of ``t_now`` (paper frame)."""
        if self._kept[0]:
            self._decode_kept()
        return self._st

    @property
    def odo(self) -> Any:
        """The raw fields of ``st``'s ODOMETRY (quaternion, NED, FRD body rates)."""
        if self._kept[0]:
            self._decode_kept()
        return self._odo

    def _decode_kept(self) -> None:
        """The state fc.exchange took last (``kept``): its measurement and ODOMETRY fields, from the record."""
        v = self.views
        v["kept"][0] = False
        m = v["meas"][0].tolist()
        odo = self._odo = odometry(v)
        self._st = tuple.__new__(PlantState, (odo.time_usec, (m[0], m[1], m[2]), (m[3], m[4], m[5]),
                                              (m[6], m[7], m[8]), (m[9], m[10], m[11])))

    def on_state(self, t: int, st: PlantState, odo: Any = None) -> int:
        """The controller at simulated time ``t``: the answer ``fc.exchange`` frames in the arena (its return
        value: ``t << 12 | reply length << 4 | flags``; ``controls``: the controls it sends, ``armed``: the flag)."""
        self.t_now = t
        self.views["kept"][0] = False
        self._st = st
        self._odo = odo
        if self.home is None:
            self.home = st.pos  # PX4: home where the position first became valid, then at each arming
        self.armed = armed = self.commander.armed
        if not armed:
            self.t_arm = None
            return exchange(self.arena, CORE_TICK)  # zero controls
        meas = Measurement(st.pos, st.vel, st.att, st.euler_rates)
        cascade = self.cascade
        nav = self.navigator
        t_arm = self.t_arm
        if t_arm is None:
            t_arm = self.t_arm = t
            cascade.reset(meas)
            nav.reset()
            self.home = meas.pos
            self.land.reset()
            self.failsafe.landed_since = None
            self._on_arm_tick(t)
        if nav.fresh:
            nav.enter_state(t, meas.pos, meas.att[2])
        self.ticked = ticking = t - t_arm >= cascade.next_tick_us()
        if ticking:
            sp = nav.reference(t, t_arm, meas, offboard=self.commander.offboard, horizon_us=self.offboard_horizon_us,
                               fence=max_distance_fence(self.home, self._p))
            cascade.attitude_override = nav.attitude_override
            task = nav.task
            if task.events:
                self._mission_io.events(task)
            self.sp = sp
            if self.land.on_ground:  # on the ground (or touching it): the support's reaction is no disturbance
                cascade.reset_observers(meas)
            self.views["descending"][0] = self.commander.mode == LAND or task.descending
            cascade.load(meas, sp)
        # The due loops, the cascade, the land detector, the reply and the log record: fc.exchange's own answer.
        ret = exchange(self.arena, CORE_TICK)
        if ret & LANDED_NOW:
            self.failsafe.landed_since = t
        return ret

    def after_state(self, t: int, *, wall_s: float) -> None:
        """After the reply: the tick's pending outcomes (:meth:`apply_pending`) and the periodic checks if due."""
        if self.pending:
            self.apply_pending()
        if self.fs_div.due(t):
            self.checks(t, wall_s=wall_s)

    def _defer(self, item: tuple[Outcome, int, str | None]) -> None:
        """A commander outcome of a check, applied after the next state's reply (the core's tick)."""
        self.pending.append(item)
        self.views["pending"][0] = True

    def apply_pending(self) -> None:
        pending, self.pending[:] = list(self.pending), []
        self.views["pending"][0] = False
        for out, command, event in pending:
            self.apply(out, command=command, event=event)

    def checks(self, t: int, *, wall_s: float) -> None:
        """The commander's periodic work (FAILSAFE_HZ, simulated time): failsafes, takeoff done, auto-disarm."""
        self.wall_s = wall_s
        cmd = self.commander
        self.failsafe.position_checks(t, gps=self.gps, odometry=self.odo)
        if not self.failsafe.check(t, wall_s):
            self.geofence.breached = False  # a new arming counts a breach afresh
            return
        st = self.st
        self.geofence.check(t, None if st is None else st.pos, max_distance_fence(self.home, self._p))
        # AUTO.TAKEOFF done: at the altitude, hold there.
        task = self.navigator.task
        if cmd.mode == TAKEOFF and isinstance(task, TakeoffTask) and task.done and st is not None:
            self.apply(cmd.takeoff_complete(), command=MAV_CMD_DO_SET_MODE)
            self.navigator.hold_at(Setpoint((st.pos[0], st.pos[1], task.target_z), yaw_rad=self.sp.yaw_rad))
        self.failsafe.check_landed(t)

    def restart(self, t: int, last_t: int | None) -> None:
        """The plant restarted (its time went far back): disarm, forget the time base and the setpoints."""
        self.t_now = t
        self.t_arm = None
        self.navigator.reset()
        self.setpoints.clear()
        self.gps = None  # the new simlink may have no receiver
        self.fs_div.reset()
        self.failsafe.new_time_base(t)
        out = self.commander.disarm(reason="plant restarted")
        self.notify(MAV_SEVERITY_CRITICAL, "plant restarted: new time base", "plant_restarted",
                     t_us=t, last_t_us=last_t)
        if out.changed:
            self.log_event("disarm", reason="plant restarted")
            self.replies.append(HEARTBEAT)

    def plant_link(self, up: bool, *, first: bool = False) -> None:
        """The shell's wall-clock liveness of the plant link changed (``first``: the first state ever)."""
        self.plant_up = up
        if up:
            self.failsafe.plant_link_restored(self.t_now, first=first)
        else:
            self.failsafe.plant_link_lost()

    def stream_behind(self, t: int) -> bool:
        """Armed in OFFBOARD on a position stream whose newest sample is not stamped after ``t`` (SIM_OF_WAIT)."""
        cmd = self.commander
        if not cmd.armed or not cmd.offboard or self.setpoints.attitude_active:
            return False
        newest = self.setpoints.newest
        return newest is None or newest.stamp_us <= t

    # ---- requests --------------------------------------------------------------------------------------------
    def handle(self, req: object, *, link: str, wall_s: float) -> Sequence[Reply]:
        """One decoded GCS request (``fc.mavlink.gcs``) arrived on ``link`` at ``wall_s``: the replies."""
        self.wall_s = wall_s
        if isinstance(req, PositionTarget):
            self._submit_values(req.values)
        elif isinstance(req, Command):
            self._on_command(link, req)
        elif isinstance(req, ModeRequest):
            main, sub = decode_custom_mode(req.custom_mode)
            out = self.commander.set_mode(req.base_mode, main, sub, self.readiness())
            self.replies.append(Ack(MAV_CMD_DO_SET_MODE, out.result, req.src_system, req.src_component, link))
            self.apply(out, command=MAV_CMD_DO_SET_MODE)
        elif isinstance(req, AttitudeTargetRequest):
            self._on_attitude_target(req)
        elif isinstance(req, MissionRequest):
            self._mission_io.on_request(link, req)
        elif isinstance(req, GlobalTarget):
            self._mission_io.on_global_target(req)
        else:
            raise TypeError(f"not a vehicle request: {type(req).__name__}")
        return self.take_replies()

    def gcs_heartbeat(self, *, wall_s: float) -> Sequence[Reply]:
        """A GCS's HEARTBEAT (MAV_TYPE_GCS) arrived: the link is alive (the GCS-loss failsafe clears)."""
        self.wall_s = wall_s
        self.failsafe.gcs_heartbeat(self.t_now, wall_s)
        return self.take_replies()

    def housekeeping(self, *, wall_s: float) -> Sequence[Reply]:
        """Wall-paced work: the mission upload's retries; the commander's parameters re-read."""
        self.wall_s = wall_s
        self._mission_io.pump(wall_s)
        self.read_params()
        return self.take_replies()

    def take_replies(self) -> Sequence[Reply]:
        """What the core produced since the last call (and forgets it)."""
        out = self.replies
        if not out:
            return _NO_REPLIES
        self.replies = []
        return out

    def _on_command(self, link: str, req: Command) -> None:
        if self._mission_io.on_command(link, req):
            return
        out = self.commander.command(req.command, req.params, self.readiness())
        self.replies.append(Ack(req.command, out.result, req.src_system, req.src_component, link))
        self.apply(out, command=req.command)

    def submit_setpoint(self, fields: dict[str, Any]) -> None:
        """One SET_POSITION_TARGET_LOCAL_NED (by field name): into the store, or refused."""
        self._submit_values(local_ned_values(fields))

    def _submit_values(self, values: tuple[Any, ...]) -> None:
        """:meth:`submit_setpoint` of the fields in ``fc.setpoint.LOCAL_NED_FIELDS`` order."""
        att = _ZERO3
        if values[0] == MAV_FRAME_BODY_NED:  # coordinate_frame: only a body-frame sample reads the attitude
            st = self.st
            if st is not None:
                att = st.att
        fence = max_distance_fence(self.home, self._p)
        reason = self.setpoints.submit_values(self.t_now, self.wall_s, values, att, fence)
        if reason is not None:
            self.refusal(reason)

    def _on_attitude_target(self, req: AttitudeTargetRequest) -> None:
        lim = self.cascade.config.limits
        try:
            target = attitude_from_target(type_mask=req.type_mask, q=req.q, thrust=req.thrust,
                                          thrust_max_mps2=lim.thrust_max_mps2, tilt_max_rad=lim.tilt_max_rad,
                                          now_us=self.t_now, now_wall_s=self.wall_s)
        except SetpointError as exc:
            self.setpoint_attitude_refused += 1
            self.refusal(str(exc))
            return
        self.setpoints.submit_attitude(target)

    def readiness(self) -> Readiness:
        store, fs = self.setpoints, self.failsafe
        return Readiness(plant_ok=self.plant_up, setpoint_fresh=store.fresh_any(self.t_now, self.wall_s),
                         has_setpoint=store.has_any, state_valid=self.st is not None,
                         has_mission=bool(self.missions.items), local_position_valid=not fs.odometry_lost,
                         global_position_valid=not fs.global_lost)

    def apply(self, out: Outcome, *, command: int, event: str | None = None) -> None:
        """Act on the commander's answer: refusal text, or a change (heartbeat now, event, the new mode's task).
        An accepted answer that changes nothing but has a text (a failsafe notice) is announced."""
        if out.result != MAV_RESULT_ACCEPTED:
            if out.text:  # one STATUSTEXT per refused command (commands are few; setpoint streams are not)
                self.notify(MAV_SEVERITY_WARNING, out.text, "refused", command=command, result=out.result)
            return
        if not out.changed:
            if out.text and event is not None:
                self.notify(out.severity, out.text, event)
            return
        cmd = self.commander
        # Arming: t_arm is the next tick. A mode change: the new mode's task, entered at the next state.
        self._mission_io.mode_changed()
        if cmd.offboard and command == MAV_CMD_DO_SET_MODE:
            self.setpoints.restart_references()
        if not cmd.armed:
            self.t_arm = None
        if event is None:
            event = "mode" if command != MAV_CMD_COMPONENT_ARM_DISARM else ("arm" if cmd.armed else "disarm")
        self.log_event(event, mode=cmd.mode_name, armed=cmd.armed, text=out.text or "")
        self.replies.append(HEARTBEAT)
        if out.text:
            self.replies.append(Text(out.severity, out.text))
        self.say(f"fc: {out.text}")

    # ---- what the navigator and the outputs read --------------------------------------------------------------
    def takeoff_target(self, z_now: float) -> float:
        """The takeoff altitude (local, m) as PX4's navigator sets it (``Takeoff::set_takeoff_position``): NAV_TAKEOFF
        param7 (AMSL) if given, raised to home + MIS_TAKEOFF_ALT if below it ("Using minimum takeoff altitude",
        critical when more than 0.1 m below); not given (NaN, or AUTO.TAKEOFF by a mode change): home +
        MIS_TAKEOFF_ALT, with the same text as information. Without a home, from ``z_now``."""
        min_alt = self._p["MIS_TAKEOFF_ALT"]
        floor = (self.home[2] if self.home is not None else z_now) + min_alt
        alt = self.commander.takeoff_altitude
        text = f"Using minimum takeoff altitude: {min_alt:.2f} m"
        if alt is None:
            self.notify(MAV_SEVERITY_INFO, text, "takeoff_altitude", requested=None, target_z=floor)
            return floor
        z = float(alt) - self.geo.origin[2]
        if z < floor - 0.1:
            self.notify(MAV_SEVERITY_CRITICAL, text, "takeoff_altitude", requested=float(alt), target_z=floor)
        return max(z, floor)

    def status(self, *, sensors: bool = True) -> Status:
        """The snapshot (:class:`Status`) at the last state handled (``fc.status.snapshot``); ``sensors`` False:
        without SYS_STATUS's sensor masks."""
        return snapshot(self, with_sensors=sensors)

    # ---- output helpers -----------------------------------------------------------------------------------
    def _on_arm_tick(self, t: int) -> None:
        self.log_event("arm_tick", t_arm_us=t, mode=self.commander.mode_name)
        self.say(f"fc: armed, t_arm = {t} us ({self.commander.mode_name})")

    def notify(self, severity: int, text: str, event: str, **detail: Any) -> None:
        replies = self.replies
        replies.append(Text(severity, text))
        replies.append(LogEvent(self.t_now, event, {"text": text, **detail}))
        replies.append(Say(f"fc: {text}"))

    def refusal(self, text: str, **detail: Any) -> None:
        self.replies.append(Refusal(text, detail))

    def log_event(self, event: str, **detail: Any) -> None:
        self.replies.append(LogEvent(self.t_now, event, detail))

    def say(self, line: str) -> None:
        self.replies.append(Say(line))
