"""The flight-controller process (``sitl-fc``, ``python -m fc``): the cascade flown over MAVLink, PX4 conventions.

One thread, one poll loop over the plant socket, the GCS and API sockets and a signal wake-up socket. The wall
clock is read only for liveness and I/O pacing (plant link lost, HEARTBEAT to peers that are not talking yet,
freshness of a GCS's setpoint stream, STATUSTEXT rate limiting, and a bounded busy-poll of at most ``SPIN_S``
after a reply while the plant answers that fast, as simlink does); everything the vehicle does runs on the
simulated time of the plant's states (docs/sitl.md):

- a state with a new ``t`` runs one tick at ``t`` and is answered with HIL_ACTUATOR_CONTROLS(t), sent before the
  tick's telemetry and logging so simlink integrates while fc finishes; a repeated ``t`` gets the cached reply
  bytes; an older ``t`` is stale, unless far older (simlink restarted: disarm, new time base);
- armed: the arm tick is ``t_arm``, the observers are reset at the measured state, the cascade runs on case
  time ``t - t_arm``, ``CASE_T0`` (``t_arm`` in ms) goes to the GCS links on arming and at 1 Hz;
  disarmed: zero controls, the cascade does not run;
- telemetry in simulated time, per link (``fc.mavlink.telemetry``: PX4-like default rates, each changeable with
  SET_MESSAGE_INTERVAL), only when due; HEARTBEAT at once on arm/mode changes;
- modes, failsafes and the land detector (``fc.commander``), offboard setpoints and the AUTO modes' references
  (``fc.setpoint``). Failsafe timeouts (``COM_OF_LOSS_T``, ``COM_DL_LOSS_T``) count in simulated time, PX4's
  clock in lockstep, and must also have passed in wall time: a GCS that streams in real time is never declared
  lost because the simulation runs many times faster than real time (at real time both clocks agree).
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import select
import signal
import socket
import sys
import time
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from fc.battery import CRITICAL, EMERGENCY, LOW, Battery
from fc.commander import (
    ACTION_DISARM,
    ACTION_HOLD,
    ACTION_LAND,
    ACTION_POSITION,
    ACTION_RTL,
    LAND,
    LANDED,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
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
from fc.config import ConfigError, FcConfig, load_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.geo import DEFAULT_HOME, GeoError, GeoFrame, parse_home
from fc.log import FcLog
from fc.mavlink import telemetry as tm
from fc.mavlink.gcs import (
    MSG_ID_PING,
    AttitudeTargetRequest,
    Command,
    FtpRequest,
    GcsLink,
    GlobalTarget,
    MissionRequest,
    ModeRequest,
    ParamRequest,
    PeerHeartbeat,
    PositionTarget,
    SetupSigning,
    TimeRequest,
)
from fc.mavlink.link import RECV_BYTES, Address, parse_hostport, resolve
from fc.mavlink.plant import REPEAT, RESTART, ZERO_CONTROLS, PlantLink, classify
from fc.mavlink.signing import SigningKeyError, VehicleSigning, key_from_file, key_from_passphrase
from fc.mavlink.telemetry import API_RATES_HZ, CAPABILITIES, GCS_RATES_HZ, Streams, time_boot_ms
from fc.mission import MissionServer
from fc.mission_link import MissionLink
from fc.navigator import TakeoffTask, Task
from fc.params import (
    FAILSAFE_PARAMS,
    MAV_CMD_PREFLIGHT_STORAGE,
    MSG_ID_PARAM_REQUEST_LIST,
    MSG_ID_PARAM_REQUEST_READ,
    ParamError,
    ParamServer,
    ParamStore,
    ftp_nak,
    storage_command,
)
from fc.scheduler import Divider
from fc.setpoint import (
    AttitudeTarget,
    Fence,
    SetpointError,
    SetpointStore,
    attitude_from_target,
)
from sitl_common import cpus, frames, plantlink
from sitl_common.plantlink import PlantState

#: Where the GCS and API links bind unless ``--listen`` says otherwise: reachable from this machine only.
LOOPBACK = "127.0.0.1"
#: No state for this long (wall) means the plant link is lost.
LINK_TIMEOUT_S = 1.0
#: HEARTBEAT period (wall) to simlink before its first state / while the link is down, and to the GCS links
#: while the plant link is down (in simulated time otherwise).
WALL_HEARTBEAT_S = 1.0
#: Housekeeping period (wall): liveness checks; also the poll timeout.
HOUSEKEEPING_S = 0.1
#: The same setpoint refusal goes out at most this often (wall); the others are counted.
REFUSAL_REPEAT_S = 1.0
#: Tracebacks printed for unexpected errors while handling a datagram (then only counted).
MAX_TRACEBACKS = 5

#: After a reply, while the plant answers faster than this (wall), wait for its next state without sleeping.
SPIN_S = 0.0005
#: While the plant keeps its next state queued, up to this many plant datagrams are read in a row without a poll
#: (~1.5 us each); then one poll serves every socket: a GCS datagram waits at most this many exchanges.
PLANT_BURST = 4

CASE_T0_HZ = 1
CASE_T0_NAME = "CASE_T0"
#: Failsafe checks and the AUTO modes' progress run at this rate (simulated time).
FAILSAFE_HZ = 50
MAV_TYPE_GCS = 6
#: The commander's parameters (fc.params.FAILSAFE_PARAMS: names and defaults live there, in one table) and what
#: each supported COM_OBL_RC_ACT / NAV_DLL_ACT value does (the table refuses the others; NAV_DLL_ACT 0: report only).
FAILSAFE_NAMES: tuple[str, ...] = tuple(d.name for d in FAILSAFE_PARAMS)
OBL_ACTIONS = {0: ACTION_POSITION, 3: ACTION_RTL, 4: ACTION_LAND, 5: ACTION_HOLD, 7: ACTION_DISARM}
DLL_ACTIONS = {1: ACTION_HOLD, 2: ACTION_RTL, 3: ACTION_LAND, 6: ACTION_DISARM}

_ZERO3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Options:
    """Where to bind and send; what to log."""

    sim: Address
    gcs_bind: Address
    gcs_remote: Address | None
    api_bind: Address
    api_remote: Address | None
    system_id: int
    log_path: Path | None = None
    quiet: bool = False
    params_path: Path | None = None  # --params: loaded at start; MAV_CMD_PREFLIGHT_STORAGE 0 re-reads it
    params_save: Path | None = None  # --params-save: MAV_CMD_PREFLIGHT_STORAGE 1 writes it (0 reads it once it exists)
    cpu: int | None = None  # --cpu: this process runs on that CPU (main pins it), its log writer on the others
    signing_key: bytes | None = field(default=None, repr=False)  # --signing-key / --signing-passphrase
    setup_signing: bool = True  # SETUP_SIGNING accepted (from this machine, signed with the key if there is one)
    home: tuple[float, float, float] = DEFAULT_HOME  # --home: the local frame's geodetic origin (fc.geo)


class FlightController:
    """The process's state and loop. ``run`` until ``stop`` (safe from a signal handler); then ``close``."""

    def __init__(self, config: FcConfig, opts: Options, *, err: TextIO = sys.stderr,
                 wall_clock: Callable[[], float] = time.monotonic, params: ParamStore | None = None) -> None:
        self.opts = opts
        self._err = err
        self._wall = wall_clock
        self.cascade = Cascade(config)
        self.param_store = params if params is not None else ParamStore(config)  # fc.params: every tunable
        self.param_server = ParamServer(self.param_store)
        self.commander = Commander()
        self.setpoints = SetpointStore()
        self.geo = GeoFrame(opts.home)
        self.missions = MissionServer()  # fc.mission: beside the parameter server
        self.nav_task: Task | None = None  # fc.navigator: AUTO.MISSION, AUTO.RTL, AUTO.LOITER at a goto target
        self._mission_io = MissionLink(self)
        sysid = opts.system_id
        self.plant = PlantLink(opts.sim, sysid)
        opened: list[PlantLink | GcsLink] = [self.plant]
        # MAVLink 2 signing of the GCS and API links (fc.mavlink.signing): link ids 0 and 1.
        self.signing = VehicleSigning(opts.signing_key) if opts.signing_key is not None else None
        sign = self.signing
        try:
            self.gcs = GcsLink("gcs", opts.gcs_bind, opts.gcs_remote, sysid, sign.link(0) if sign else None)
            opened.append(self.gcs)
            self.api = GcsLink("api", opts.api_bind, opts.api_remote, sysid, sign.link(1) if sign else None)
            opened.append(self.api)
            log_cpus = None if opts.cpu is None else cpus.others(opts.cpu)
            self.log = (FcLog(opts.log_path, cpus=log_cpus, arm_length_m=config.model.arm_length_m, home=opts.home)
                        if opts.log_path is not None else None)
        except OSError:
            for item in opened:
                item.close()
            raise
        self.links = (self.gcs, self.api)
        self.setup_signing_refused = 0
        # Time base (simulated) and the lockstep cache.
        self._last_t: int | None = None  # the last state answered (the lockstep cache's key)
        self._t_now = 0  # simulated time of the tick being run / last run (0 before the first state)
        self._reply = b""
        self._t_arm: int | None = None
        self._hold: Setpoint | None = None
        self._sp = Setpoint(_ZERO3)
        self._controls: tuple[float, float, float, float] = ZERO_CONTROLS
        self._ticked = False
        # Telemetry (per link) and the commander's periodic checks, simulated time.
        self.streams = {"gcs": Streams(GCS_RATES_HZ), "api": Streams(API_RATES_HZ)}
        self._case_div = Divider(CASE_T0_HZ)
        self._fs_div = Divider(FAILSAFE_HZ)
        self._sim_dividers = (self._case_div, self._fs_div)
        self._due_us = 0  # the earliest time anything periodic is due: nothing to check before it
        # The vehicle: latest state, home, land detector, the AUTO modes' references, offboard attitude target.
        self._st: PlantState | None = None
        self._odo: Any = None
        self._home: tuple[float, float, float] | None = None
        self._gps: plantlink.GpsReport | None = None  # the last HIL_GPS from simlink (None: it sends none)
        self.land = LandDetector()
        self._g = config.model.gravity_mps2
        self._landed_since: int | None = None
        self._att_target: AttitudeTarget | None = None
        self._attitude_offboard = False  # the latest offboard setpoint was SET_ATTITUDE_TARGET
        # Commander outcomes (outcome, command, event) of a tick, applied after the reply.
        self._pending: list[tuple[Outcome, int, str | None]] = []
        self._p = {d.name: float(d.default) for d in FAILSAFE_PARAMS}  # the commander's (refreshed at housekeeping)
        self._read_params()
        self.battery = Battery(self._p)
        self._bat_level_seen = 1
        # GCS liveness (simulated and wall time of the last GCS HEARTBEAT; None before the first).
        self._gcs_hb_us: int | None = None
        self._gcs_hb_wall = 0.0
        self._gcs_lost = False
        self._plant_lost_armed = False
        self.setpoint_attitude_refused = 0
        # Wall-clock liveness.
        self._plant_up = False
        self._ever_up = False
        self._last_state_wall = 0.0
        self._next_wall_hb = 0.0
        self._next_housekeeping = 0.0
        self._refusals: dict[str, float] = {}
        self.refusals_suppressed = 0
        self.internal_errors = 0
        self.plant_early_reads = 0  # plant datagrams read without a poll (run: PLANT_BURST)
        self._warned_foreign = False
        self._stop = False
        self._spin_until = 0.0
        self._replied_wall = -1.0
        self._fast_plant = False
        # SIM_OF_WAIT: the plant state held until the setpoint stream covers its time, and since when (wall).
        self._held: Any = None
        self._held_since = 0.0
        self._wait_suspended = False
        self.held_states = 0

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def describe(self) -> str:
        sim = self.opts.sim
        return (f"fc: plant udp://{sim[0]}:{sim[1]} gcs {self.gcs.udp.describe()} "
                f"api {self.api.udp.describe()}" + ("; MAVLink 2 signing on" if self.signing is not None else ""))

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        if self.log is not None:
            self._log_event("counters", **self.stats())  # what arrived and what was dropped, as the exit line
            self.log.close()
        self.plant.close()
        for link in self.links:
            link.close()

    def stats(self) -> dict[str, int]:
        """Every counter (the exit line prints these; ``plant_*`` from the plant port's parser, ``gcs_*`` and
        ``api_*`` from each GCS link's: what was received, what was dropped and why)."""
        p = self.plant
        pp = p.parser
        out = {
            "states": p.states, "repeats": p.repeats, "stale": p.stale, "restarts": p.restarts,
            "bad_state": p.bad_state, "foreign": p.foreign, "plant_garbage_bytes": pp.garbage_bytes,
            "plant_bad_crc": pp.bad_crc, "plant_truncated": pp.truncated, "plant_unknown_id": pp.unknown_id,
        }
        for link in self.links:
            for key, value in link.counters().items():
                out[f"{link.name}_{key}"] = value
        out.update({
            "not_for_us": self.gcs.not_for_us + self.api.not_for_us,
            "setpoints": self.setpoints.accepted, "setpoints_refused": self.setpoints.refused,
            "attitude_setpoints_refused": self.setpoint_attitude_refused,
            "setpoint_refusals_suppressed": self.refusals_suppressed, "internal_errors": self.internal_errors,
            "setup_signing_refused": self.setup_signing_refused, "held_states": self.held_states,
            "plant_early_reads": self.plant_early_reads,
        })
        return out

    def exposure_warning(self) -> str | None:
        """The warning for GCS/API links reachable from beyond this machine without signing (None if not)."""
        if self.signing is not None:
            return None
        exposed = [f"{link.name} {link.udp.local[0]}:{link.udp.local[1]}" for link in self.links
                   if not is_loopback(link.udp.local)]
        if not exposed:
            return None
        return ("WARNING: " + ", ".join(exposed) + " open beyond this machine without signing: anyone who "
                "reaches them can fly the vehicle (--signing-key)")

    def warn_exposed(self) -> None:
        if self.exposure_warning() is not None:
            self._statustext(MAV_SEVERITY_CRITICAL, "links open to the network unsigned")

    def run(self, wake: socket.socket | None = None) -> None:
        """Serve until :meth:`stop`. ``wake`` (readable on a signal) interrupts the wait at once."""
        plant_fd = self.plant.sock.fileno()
        gcs_fd = self.gcs.udp.sock.fileno()
        api_fd = self.api.udp.sock.fileno()
        fds = [plant_fd, gcs_fd, api_fd] + ([wake.fileno()] if wake is not None else [])
        wait = _waiter(fds)
        wall = self._wall
        read_plant = self._read_plant
        now = wall()
        self._housekeeping(now)
        spin_yield = getattr(os, "sched_yield", None)
        recv_plant = self.plant.sock.recvfrom
        on_plant = self._on_plant_datagram
        unpolled = 0  # plant datagrams read since the last poll of every socket
        while not self._stop:
            if unpolled and unpolled < PLANT_BURST:
                # The plant was the one ready: its next state is normally queued already (the reply woke simlink,
                # which ran and answered): read it without a poll. Every PLANT_BURST datagrams, and whenever the
                # plant socket is empty, the poll below serves every socket (the GCS links' latency bound).
                try:
                    data, addr = recv_plant(RECV_BYTES)
                except OSError:  # nothing queued (BlockingIOError) or an error: the poll below tells
                    unpolled = 0
                else:
                    unpolled += 1
                    self.plant_early_reads += 1
                    try:
                        on_plant(data, addr)
                    except Exception:  # a bug must not take the vehicle down with it: report, count, go on
                        self._internal_error()
                    now = wall()
                    if now >= self._next_housekeeping:
                        self._housekeeping(now)
                    continue
            unpolled = 0
            timeout = self._next_housekeeping - now
            if self.param_server.streaming:  # a PARAM_REQUEST_LIST answer goes out in wall-paced bursts
                timeout = min(timeout, self.param_server.pump(now))
            events = None
            if self._spin_until > now and spin_yield is not None:
                # The plant has been answering within the spin window: poll without sleeping for a moment, its next
                # state normally comes sooner than a blocked process is woken. Bounded; yields the core.
                events = wait(0.0)
                while not events and wall() < self._spin_until:
                    spin_yield()
                    events = wait(0.0)
                self._spin_until = 0.0
            if not events:
                events = wait(timeout if timeout > 0.0 else 0.0)
            for fd, _ in events:
                try:
                    if fd == plant_fd:
                        unpolled = 1
                        read_plant()
                    elif fd == gcs_fd:
                        self._read_gcs(self.gcs)
                    elif fd == api_fd:
                        self._read_gcs(self.api)
                    elif wake is not None:
                        _drain(wake)
                except Exception:  # a bug must not take the vehicle down with it: report, count, go on
                    self._internal_error()
            now = wall()
            if now >= self._next_housekeeping:
                self._housekeeping(now)

    # ---- plant link ----------------------------------------------------------------------------------------
    def _read_plant(self) -> None:
        try:
            data, addr = self.plant.sock.recvfrom(RECV_BYTES)
        except OSError:
            return
        self._on_plant_datagram(data, addr)

    def _on_plant_datagram(self, data: bytes, addr: Address) -> None:
        plant = self.plant
        if addr != plant.sim:
            plant.foreign += 1
            if not self._warned_foreign:
                self._warned_foreign = True
                self._say(f"fc: ignoring plant-port datagrams from {addr[0]}:{addr[1]} "
                          f"(simlink is {plant.sim[0]}:{plant.sim[1]})")
            return
        fast = plant.reader.read(data)  # simlink's plain state datagram (fc.mavlink.fastplant); else the parser
        if fast is not None:
            self._on_state(fast[0], fast[1])
            return
        for frame in plant.parser.feed(data):
            if frame.msg_id == plantlink.ID_STATE:
                self._on_state(frame)
            elif frame.msg_id == plantlink.ID_GPS:  # the world's GPS receiver (a few Hz): GPS_RAW_INT reports it
                self._gps = plantlink.decode_gps(frame)

    def _on_state(self, frame: Any, decoded: PlantState | None = None) -> None:
        """A state frame (ODOMETRY); ``decoded``: its ``plantlink.decode_state``, if already made."""
        plant = self.plant
        t = frame.fields.time_usec
        last = self._last_t
        if last is not None and t <= last:
            kind = classify(t, last)
            if kind == REPEAT:
                plant.repeats += 1
                plant.send(self._reply)
                self._state_seen()
                return
            if kind != RESTART:
                plant.stale += 1
                return
            self._restart(t)
        if self._of_wait and self._t_arm is not None and not self._wait_suspended and self._stream_behind(t):
            # SIM_OF_WAIT: the script's samples do not reach t yet; answer when they do (or when it is done),
            # unless it has been silent for COM_OF_LOSS_T of wall time (then the failsafes take over as usual).
            self._state_seen()
            now = self._wall()
            if self._held is None:
                self._held_since = now
                self.held_states += 1
            if now - self._held_since < self._p["COM_OF_LOSS_T"]:
                self._held = frame
                return
            self._held = None
            self._wait_suspended = True  # until the next sample: a dead script must not make every tick wait
        try:
            st = decoded if decoded is not None else plantlink.decode_state(frame)
        except (ValueError, ZeroDivisionError, OverflowError):
            plant.bad_state += 1
            return
        if not math.isfinite(sum(st.pos) + sum(st.vel) + sum(st.att) + sum(st.euler_rates)):
            plant.bad_state += 1
            return
        self._state_seen()
        plant.states += 1
        self._t_now = t
        self._st = st
        self._odo = frame.fields
        if self._home is None:
            self._home = st.pos  # PX4: home where the position first became valid, then at each arming
        armed = self._tick(t, st)
        reply = plant.controls(t, self._controls, armed)
        self._reply = reply
        self._last_t = t
        plant.send(reply)
        self._after_tick(t, st, frame.fields, armed)
        now = self._wall()
        self._spin_until = now + SPIN_S if self._fast_plant else 0.0
        self._replied_wall = now

    def _stream_behind(self, t: int) -> bool:
        """Armed in OFFBOARD on a position stream whose newest sample is not stamped after ``t``."""
        cmd = self.commander
        if not cmd.armed or not cmd.offboard or self._attitude_offboard:
            return False
        newest = self.setpoints.newest
        return newest is None or newest.stamp_us <= t

    def _release_held(self) -> None:
        """Answer the held state if nothing holds it any more (a sample arrived, SIM_OF_WAIT 0, a mode change)."""
        frame = self._held
        if frame is not None and not (self._of_wait and self._stream_behind(frame.fields.time_usec)):
            self._held = None
            self._on_state(frame)

    def _state_seen(self) -> None:
        now = self._last_state_wall = self._wall()
        # Pinned to one CPU (--cpu, shared with simlink in sitl up), a busy-poll would only keep simlink off it.
        self._fast_plant = now - self._replied_wall < SPIN_S and self.opts.cpu is None
        if not self._plant_up:
            self._plant_up = True
            if self._ever_up:
                self._notify(MAV_SEVERITY_INFO, "plant link restored", "plant_link_restored")
                if self._plant_lost_armed and self.commander.armed:
                    # The vehicle was armed with nothing to fly it: take no chances, land it (the land detector
                    # then disarms). In lockstep the plant waited, so its state is consistent with ours.
                    out = self.commander.trigger_failsafe("plant link was lost", ACTION_LAND, self._t_now)
                    self._pending.append((out, MAV_CMD_DO_SET_MODE, "failsafe"))
            self._plant_lost_armed = False
            self._ever_up = True

    def _restart(self, t: int) -> None:
        """simlink restarted (its time went far back): disarm, forget the time base and the setpoints."""
        self.plant.restarts += 1
        last = self._last_t
        self._last_t = None
        self._t_now = t
        self._reply = b""
        self._t_arm = None
        self._hold = None
        self.setpoints.clear()
        self._att_target = None
        self._gps = None  # the new simlink may have no receiver
        for div in self._sim_dividers:
            div.reset()
        for streams in self.streams.values():
            streams.reset()
        self._due_us = 0
        self._gcs_hb_us = None if self._gcs_hb_us is None else t
        out = self.commander.disarm(reason="plant restarted")
        self._notify(MAV_SEVERITY_CRITICAL, "plant restarted: new time base", "plant_restarted",
                     t_us=t, last_t_us=last)
        if out.changed:
            self._log_event("disarm", reason="plant restarted")
            self._send_heartbeat()

    def _tick(self, t: int, st: PlantState) -> bool:
        """The controller at simulated time ``t``; sets ``self._controls``; returns the armed flag."""
        if not self.commander.armed:
            self._t_arm = None
            self._controls = ZERO_CONTROLS
            self._ticked = True
            return False
        meas = Measurement(st.pos, st.vel, st.att, st.euler_rates)
        cascade = self.cascade
        t_arm = self._t_arm
        if t_arm is None:
            t_arm = self._t_arm = t
            cascade.reset(meas)
            self._hold = None
            self._home = meas.pos
            self.land.reset()
            self._landed_since = None
            self._case_div.reset()
            self._due_us = 0
            self._on_arm_tick(t)
        hold = self._hold
        if hold is None:
            hold = self._hold = Setpoint(meas.pos, yaw_rad=meas.att[2])
        case_t = t - t_arm
        if case_t >= cascade.next_tick_us():
            sp = self._reference(t, t_arm, meas, hold)
            self._sp = sp
            land = self.land
            if land.on_ground:  # on the ground (or touching it): the support's reaction is no disturbance
                cascade.reset_observers(meas)
            self._controls = cascade.update(case_t, meas, sp)
            before = land.state
            task = self.nav_task
            descending = self.commander.mode == LAND or (task is not None and task.descending)
            if land.update(t, cascade.thrust_mps2, self._g, meas.vel, descending=descending) == LANDED \
                    and before != LANDED:
                self._landed_since = t
            self._ticked = True
        else:
            self._ticked = False
        return True

    def _reference(self, t: int, t_arm: int, meas: Measurement, hold: Setpoint) -> Setpoint:
        """The setpoint of the mode in force at this cascade tick (sets or clears the attitude override)."""
        cmd = self.commander
        cascade = self.cascade
        if cmd.offboard:
            if self._attitude_offboard and self._att_target is not None:
                a = self._att_target
                cascade.attitude_override = (a.thrust_mps2, a.att[0], a.att[1])
                return Setpoint(meas.pos, meas.vel, yaw_rad=a.att[2])
            cascade.attitude_override = None
            sp = self.setpoints.setpoint_at(t, t_arm, hold.yaw_rad, meas_pos=meas.pos, meas_vel=meas.vel,
                                            meas_yaw=meas.att[2], horizon_us=self._offboard_horizon_us,
                                            fence=self._fence())
            return sp or hold
        cascade.attitude_override = None
        task = self.nav_task  # fc.navigator: the task of the AUTO mode in force (None: hold)
        if task is None:
            return hold
        sp = task.reference(t, meas.pos, meas.att[2])
        if task.events:
            self._mission_io.events(task)
        return sp

    def _takeoff_target(self, z_now: float) -> float:
        """NAV_TAKEOFF param7 (altitude AMSL, as PX4; 0 or NaN: not given) or MIS_TAKEOFF_ALT above home."""
        alt = self.commander.takeoff_altitude
        if alt is None or alt == 0.0:
            home_z = self._home[2] if self._home is not None else z_now
            return home_z + self._p["MIS_TAKEOFF_ALT"]
        return float(alt) - self.geo.origin[2]

    def _fence(self) -> Fence | None:
        p = self._p
        if self._home is None or (p["GF_MAX_HOR_DIST"] <= 0.0 and p["GF_MAX_VER_DIST"] <= 0.0):
            return None
        return Fence(self._home, p["GF_MAX_HOR_DIST"], p["GF_MAX_VER_DIST"])

    def _after_tick(self, t: int, st: PlantState, odo: Any, armed: bool) -> None:
        """What can wait until the reply is on its way: log, pending mode changes, checks, telemetry."""
        log = self.log
        if log is not None and self._ticked:
            self._log_tick(log, t, st, armed)
        if self._pending:
            pending, self._pending = self._pending, []
            for out, command, event in pending:
                self._apply(out, command=command, event=event)
        if t < self._due_us:
            return
        if armed and self._case_div.due(t):
            self._send_case_t0()
        if self._fs_div.due(t):
            self._checks(t, st)
        due_us = min(d.next_us or 0 for d in self._sim_dividers if d is not self._case_div or armed)
        for link in self.links:
            streams = self.streams[link.name]
            due = streams.due(t)
            if due and link.udp.dests:
                link.send(b"".join([self._stream_frame(link, msg_id, t, st, odo) for msg_id in due]))
            due_us = min(due_us, streams.next_us)
        self._due_us = due_us

    def _stream_frame(self, link: GcsLink, msg_id: int, t: int, st: PlantState, odo: Any) -> bytes:
        """One telemetry message for ``link`` at ``t`` (or b"" if there is nothing to send)."""
        ob = link.outbox
        ms = time_boot_ms(t)
        if msg_id == tm.ATTITUDE:
            return ob.attitude(ms, frames.euler_enu_to_ned(st.att), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
        if msg_id == tm.LOCAL_POSITION_NED:
            return ob.local_position_ned(ms, (odo.x, odo.y, odo.z), (odo.vx, odo.vy, odo.vz))
        if msg_id == tm.HEARTBEAT:
            cmd = self.commander
            return ob.heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode, system_status=cmd.system_status)
        if msg_id == tm.ATTITUDE_QUATERNION:
            q = odo.q
            return ob.attitude_quaternion(ms, (q[0], q[1], q[2], q[3]), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
        if msg_id == tm.DEBUG_VECT:
            d = self.cascade.disturbance_estimates
            return (ob.debug_vect(tm.ESO_DXYZ, t, frames.enu_to_ned((d[0], d[1], d[2])))
                    + ob.debug_vect(tm.ESO_DRPY, t, (d[3], -d[4], -d[5])))
        if msg_id == tm.POSITION_TARGET_LOCAL_NED:
            sp = self._sp
            return ob.position_target_local_ned(ms, frames.enu_to_ned(sp.pos), frames.enu_to_ned(sp.vel),
                                                frames.enu_to_ned(sp.acc), frames.yaw_enu_to_ned(sp.yaw_rad),
                                                frames.yaw_rate_ned_to_enu(sp.yaw_rate_radps))
        if msg_id == tm.ATTITUDE_TARGET:
            c = self.cascade
            roll, pitch, yaw = frames.euler_enu_to_ned(c.att_ref)
            thrust = c.u_clip[0] / c.config.limits.thrust_max_mps2
            return ob.attitude_target(ms, frames.quat_from_euler(roll, pitch, yaw), thrust)
        if msg_id == tm.SYS_STATUS:
            healthy = self._plant_up and self._st is not None
            errors = sum(x.malformed for x in self.links)
            b = self.battery
            return ob.sys_status(healthy=healthy, prearm_ok=healthy and not self.commander.armed,
                                 armed=self.commander.armed, errors_comm=errors,
                                 battery=(b.voltage_v, b.current_a, b.remaining))
        if msg_id == tm.EXTENDED_SYS_STATE:
            return ob.extended_sys_state(self._landed_state())
        if msg_id == tm.HOME_POSITION:
            home = self._home
            return b"" if home is None else ob.home_position(t, frames.enu_to_ned(home), self.geo.to_geodetic(home))
        if msg_id == tm.GLOBAL_POSITION_INT:
            home_z = self._home[2] if self._home is not None else 0.0
            return ob.global_position_int(ms, self.geo.to_geodetic(st.pos), st.pos[2] - home_z,
                                          (odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]))
        if msg_id == tm.GPS_RAW_INT:
            if self._gps is not None:  # simlink's receiver (HIL_GPS); without one, a fix made of the state
                return ob.gps_raw_int_report(t, self._gps)
            return ob.gps_raw_int(t, self.geo.to_geodetic(st.pos), (odo.vx, odo.vy, odo.vz))
        if msg_id == tm.GPS_GLOBAL_ORIGIN:
            return ob.gps_global_origin(t, self.geo.origin)
        if msg_id == tm.VFR_HUD:
            c = self.cascade
            throttle = c.u_clip[0] / c.config.limits.thrust_max_mps2 if self.commander.armed else 0.0
            return ob.vfr_hud((odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]), throttle,
                              self.geo.origin[2] + st.pos[2])
        if msg_id == tm.BATTERY_STATUS:
            b = self.battery
            return ob.battery_status(voltage_v=b.voltage_v, current_a=b.current_a, used_mah=b.used_mah,
                                     remaining=b.remaining, n_cells=int(self._p["BAT1_N_CELLS"]),
                                     charge_state=b.level)
        if msg_id == tm.MISSION_CURRENT:
            m = self.missions.mission_current()
            return ob.message(m.name, m.fields)
        if msg_id == tm.ESTIMATOR_STATUS:
            return ob.estimator_status(t, self._st is not None)
        if msg_id == tm.SYSTEM_TIME:
            return ob.system_time(int(time.time() * 1e6), ms)
        if msg_id == tm.AUTOPILOT_VERSION:
            return ob.autopilot_version(CAPABILITIES, link.system_id)
        return b""

    def _landed_state(self) -> int:
        cmd = self.commander
        if not cmd.armed or self.land.state == LANDED:
            return MAV_LANDED_STATE_ON_GROUND
        if cmd.mode == TAKEOFF:
            return MAV_LANDED_STATE_TAKEOFF
        if cmd.mode == LAND:
            return MAV_LANDED_STATE_LANDING
        return MAV_LANDED_STATE_IN_AIR

    def _checks(self, t: int, st: PlantState) -> None:
        """The commander's periodic work (FAILSAFE_HZ, simulated time): failsafes, takeoff done, auto-disarm."""
        cmd = self.commander
        p = self._p
        now = self._wall()
        # GCS link: lost after COM_DL_LOSS_T without a GCS HEARTBEAT, on both clocks (module docstring).
        if self._gcs_hb_us is not None and not self._gcs_lost:
            loss = p["COM_DL_LOSS_T"]
            if (t - self._gcs_hb_us) * 1e-6 > loss and now - self._gcs_hb_wall > loss:
                self._gcs_lost = True
                action = DLL_ACTIONS.get(int(p["NAV_DLL_ACT"]))
                if cmd.armed and action is not None:
                    out = cmd.trigger_failsafe("GCS link lost", action, t)
                    self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")
                else:
                    self._notify(MAV_SEVERITY_CRITICAL, "GCS link lost", "gcs_link_lost")
        self._battery_check(t)
        if not cmd.armed:
            return
        # Offboard setpoints: lost after COM_OF_LOSS_T, on both clocks; back while the failsafe still holds.
        loss = p["COM_OF_LOSS_T"]
        age_us, age_wall = self._offboard_age(t, now)
        lost = age_us * 1e-6 > loss and age_wall > loss
        if cmd.offboard and lost:
            action = OBL_ACTIONS[int(p["COM_OBL_RC_ACT"])]  # the table admits no other value
            out = cmd.trigger_failsafe("offboard setpoints lost", action, t)
            self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")
        elif cmd.failsafe == "offboard setpoints lost" and not lost:
            out2 = cmd.clear_failsafe("offboard setpoints lost")
            if out2 is not None:
                self.setpoints.restart_references()
                self._apply(out2, command=MAV_CMD_DO_SET_MODE, event="failsafe_cleared")
        step = cmd.failsafe_step(t, round(p["COM_FAIL_ACT_T"] * 1e6))
        if step is not None:
            self._apply(step, command=MAV_CMD_DO_SET_MODE, event="failsafe")
        # AUTO.TAKEOFF done: at the altitude, hold there.
        task = self.nav_task
        if cmd.mode == TAKEOFF and isinstance(task, TakeoffTask) and task.done:
            self._apply(cmd.takeoff_complete(), command=MAV_CMD_DO_SET_MODE)
            self._hold = Setpoint((st.pos[0], st.pos[1], task.target_z), yaw_rad=self._sp.yaw_rad)
        # Landed: disarm after COM_DISARM_LAND (negative: never, as in PX4).
        since = self._landed_since
        delay = p["COM_DISARM_LAND"]
        if since is not None and delay >= 0.0 and self.land.state == LANDED and (t - since) * 1e-6 >= delay:
            self._apply(cmd.disarm(reason="landed"), command=MAV_CMD_COMPONENT_ARM_DISARM)

    def _battery_check(self, t: int) -> None:
        """The battery model at FAILSAFE_HZ, and COM_LOW_BAT_ACT as PX4: a warning at each new level; then
        2 Land: at critical, hold COM_FAIL_ACT_T and land; 3 Return: at critical, hold and return (AUTO.RTL),
        at emergency land at once; 0 Warning: warnings only."""
        cmd = self.commander
        bat = self.battery
        bat.update(t, self.cascade.thrust_mps2 / self._g if cmd.armed else 0.0)
        level = bat.level
        if level <= self._bat_level_seen:
            return
        self._bat_level_seen = level
        names = {LOW: "low", CRITICAL: "critical", EMERGENCY: "emergency"}
        text = f"battery {names.get(level, '?')}: {bat.remaining * 100.0:.0f}% left"
        act = int(self._p["COM_LOW_BAT_ACT"])
        if not cmd.armed or level == LOW or act == 0:
            self._notify(MAV_SEVERITY_CRITICAL if level > LOW else MAV_SEVERITY_WARNING, text, "battery")
            return
        if level == EMERGENCY and cmd.mode != LAND and (act == 3 or cmd.failsafe is not None):
            self._notify(MAV_SEVERITY_CRITICAL, text + ": landing", "battery")
            self._apply(cmd.land(), command=MAV_CMD_DO_SET_MODE, event="failsafe")
            return
        out = cmd.trigger_failsafe(text, ACTION_RTL if act == 3 else ACTION_LAND, t)
        self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe")

    def _offboard_age(self, t: int, now: float) -> tuple[int, float]:
        """Simulated (us) and wall (s) time since the latest accepted offboard setpoint of either kind."""
        s = self.setpoints.newest
        age_us, age_wall = (math.inf, math.inf) if s is None else (t - s.received_us, now - s.received_wall_s)
        a = self._att_target
        if a is not None:
            age_us = min(age_us, t - a.received_us)
            age_wall = min(age_wall, now - a.received_wall_s)
        return age_us, age_wall  # type: ignore[return-value]

    def _log_tick(self, log: FcLog, t: int, st: PlantState, armed: bool) -> None:
        c = self.cascade
        if armed:  # the cascade ran this tick: its arrays hold the measurement, setpoint, controls and observers
            log.tick_record(t, t - (self._t_arm or 0), c.tick_record())
            return
        sp = self._sp
        log.tick((
            t, -1, 0, *st.pos, *st.vel, *st.att, *st.euler_rates,
            *sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps, *ZERO_CONTROLS, *ZERO_CONTROLS,
            *c.observer_states,
        ))

    def _on_arm_tick(self, t: int) -> None:
        self._log_event("arm_tick", t_arm_us=t, mode=self.commander.mode_name)
        self._say(f"fc: armed, t_arm = {t} us ({self.commander.mode_name})")

    def _send_case_t0(self) -> None:
        t_arm = self._t_arm
        if t_arm is None:
            return
        for link in self.links:
            link.send(link.outbox.named_value_int(time_boot_ms(self._now_us()), CASE_T0_NAME, t_arm // 1000))

    # ---- GCS links -----------------------------------------------------------------------------------------
    def _read_gcs(self, link: GcsLink) -> None:
        peers = len(link.udp.peers)
        requests = link.read()
        if len(link.udp.peers) != peers:
            self.warn_exposed()  # a new peer: tell it too
        for req in requests:
            if isinstance(req, PositionTarget):
                self._on_position_target(req)
            elif isinstance(req, Command):
                self._on_command(link, req)
            elif isinstance(req, ModeRequest):
                self._on_mode_request(link, req)
            elif isinstance(req, ParamRequest):
                self._on_param(link, req)
            elif isinstance(req, FtpRequest):  # no FTP server: NAK, so clients fall back to PARAM_* at once
                link.udp.sendto(ftp_nak(link.outbox.encoder, req.payload, req.src_system, req.src_component),
                                req.addr)
            elif isinstance(req, PeerHeartbeat):
                if req.mav_type == MAV_TYPE_GCS:
                    self._on_gcs_heartbeat()
            elif isinstance(req, AttitudeTargetRequest):
                self._on_attitude_target(req)
            elif isinstance(req, TimeRequest):
                self._on_time_request(link, req)
            elif isinstance(req, SetupSigning):
                self._on_setup_signing(req)
            elif isinstance(req, MissionRequest):
                self._mission_io.on_request(link, req)
            elif isinstance(req, GlobalTarget):
                self._mission_io.on_global_target(req)
        if self._held is not None:
            self._release_held()

    def _on_setup_signing(self, req: SetupSigning) -> None:
        """SETUP_SIGNING, as ArduPilot and PX4 handle it (the new key on every link at once; an all-zero key with
        time stamp 0 turns signing off), accepted only from this machine (the references trust their USB link
        for it) and, on a signed vehicle, only signed with the current key; refusals in a STATUSTEXT."""
        reason = None
        if not req.verified:
            reason = "SETUP_SIGNING refused: not signed with our key"
        elif not self.opts.setup_signing:
            reason = "SETUP_SIGNING refused: disabled on this vehicle"
        elif not is_loopback(req.addr):
            reason = "SETUP_SIGNING refused: only from this machine"
        elif len(req.secret_key) != 32:
            reason = "SETUP_SIGNING refused: key is not 32 bytes"
        if reason is not None:
            self.setup_signing_refused += 1
            self._refusal(reason)
            return
        if not any(req.secret_key) and req.initial_timestamp == 0:
            self.signing = None
            for link in self.links:
                link.set_signing(None)
            self._notify(MAV_SEVERITY_WARNING, "signing disabled (SETUP_SIGNING)", "signing")
            self.warn_exposed()
            return
        if self.signing is None:
            self.signing = VehicleSigning(req.secret_key)
            for i, link in enumerate(self.links):
                link.set_signing(self.signing.link(i))
        self.signing.set_key(req.secret_key, req.initial_timestamp)
        self._notify(MAV_SEVERITY_INFO, "signing key set (SETUP_SIGNING)", "signing")  # never the key itself

    def _readiness(self) -> Readiness:
        store = self.setpoints
        now_us, now = self._now_us(), self._wall()
        a = self._att_target
        fresh = store.fresh(now_us, now) or (a is not None and (now_us - a.received_us <= 500_000
                                                                or now - a.received_wall_s <= 0.5))
        return Readiness(
            plant_ok=self._plant_up,
            setpoint_fresh=fresh,
            has_setpoint=store.has_setpoint or a is not None,
            state_valid=self._st is not None,
            has_mission=bool(self.missions.items),
        )

    def _on_command(self, link: GcsLink, req: Command) -> None:
        if req.command == MAV_CMD_PREFLIGHT_STORAGE:
            self._on_param_storage(link, req)
            return
        if req.command in (MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE,
                           MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            self._on_telemetry_command(link, req)
            return
        if self._mission_io.on_command(link, req):
            return
        out = self.commander.command(req.command, req.params, self._readiness())
        link.send(link.outbox.command_ack(req.command, out.result, req.src_system, req.src_component))
        self._apply(out, command=req.command)

    def _on_telemetry_command(self, link: GcsLink, req: Command) -> None:
        """SET_MESSAGE_INTERVAL (this link's stream), REQUEST_MESSAGE, REQUEST_AUTOPILOT_CAPABILITIES: the ACK,
        then the message (as PX4)."""
        streams = self.streams[link.name]
        p = req.params
        msg_id = round(p[0]) if math.isfinite(p[0]) and 0 <= p[0] < 1 << 24 else -1
        reply = b""
        text = None
        if req.command == MAV_CMD_SET_MESSAGE_INTERVAL:
            interval = p[1] if len(p) > 1 and math.isfinite(p[1]) else math.nan
            if interval != interval:
                result, text = MAV_RESULT_DENIED, "SET_MESSAGE_INTERVAL: interval is not a number"
            elif streams.set_interval(msg_id, -1 if interval < 0 else round(interval)):
                result = MAV_RESULT_ACCEPTED
                self._due_us = 0
            else:
                result, text = MAV_RESULT_UNSUPPORTED, f"SET_MESSAGE_INTERVAL: no stream of message {msg_id}"
        else:
            if req.command == MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES:
                msg_id = tm.AUTOPILOT_VERSION
            st, odo = self._st, self._odo
            if msg_id == tm.AUTOPILOT_VERSION or (st is not None and streams.streamable(msg_id)):
                reply = self._stream_frame(link, msg_id, self._t_now, st, odo)  # type: ignore[arg-type]
            if reply:
                result = MAV_RESULT_ACCEPTED
            elif streams.streamable(msg_id):
                result, text = MAV_RESULT_TEMPORARILY_REJECTED, f"message {msg_id} not available yet"
            else:
                result, text = MAV_RESULT_UNSUPPORTED, f"REQUEST_MESSAGE: message {msg_id} not supported"
        link.send(link.outbox.command_ack(req.command, result, req.src_system, req.src_component))
        if reply:
            link.send(reply)
        if text:
            self._refusal(text, command=req.command)

    def _on_gcs_heartbeat(self) -> None:
        self._gcs_hb_us = self._t_now
        self._gcs_hb_wall = self._wall()
        if self._gcs_lost:
            self._gcs_lost = False
            out = self.commander.clear_failsafe("GCS link lost")
            if out is not None:
                self._apply(out, command=MAV_CMD_DO_SET_MODE, event="failsafe_cleared")
            else:
                self._notify(MAV_SEVERITY_INFO, "GCS link regained", "gcs_link_regained")

    def _on_attitude_target(self, req: AttitudeTargetRequest) -> None:
        lim = self.cascade.config.limits
        try:
            target = attitude_from_target(type_mask=req.type_mask, q=req.q, thrust=req.thrust,
                                          thrust_max_mps2=lim.thrust_max_mps2, tilt_max_rad=lim.tilt_max_rad,
                                          now_us=self._now_us(), now_wall_s=self._wall())
        except SetpointError as exc:
            self.setpoint_attitude_refused += 1
            self._refusal(str(exc))
            return
        self._att_target = target
        self._attitude_offboard = True

    def _on_time_request(self, link: GcsLink, req: TimeRequest) -> None:
        """TIMESYNC requests (tc1 = 0) get tc1 = our time in ns (simulated, PX4's clock in lockstep); PING
        requests (target 0) are echoed to their sender."""
        if req.msg_id == MSG_ID_PING:
            if req.target_system == 0:
                link.udp.sendto(link.outbox.ping(req.a, req.b, req.src_system, req.src_component), req.addr)
        elif req.a == 0:
            link.udp.sendto(link.outbox.timesync(self._t_now * 1000, req.b), req.addr)

    def _on_mode_request(self, link: GcsLink, req: ModeRequest) -> None:
        main, sub = decode_custom_mode(req.custom_mode)
        out = self.commander.set_mode(req.base_mode, main, sub, self._readiness())
        link.send(link.outbox.command_ack(MAV_CMD_DO_SET_MODE, out.result, req.src_system, req.src_component))
        self._apply(out, command=MAV_CMD_DO_SET_MODE)

    def _apply(self, out: Outcome, *, command: int, event: str | None = None) -> None:
        """Act on the commander's answer: refusal text, or a change (heartbeat now, event, new hold point).
        An accepted answer that changes nothing but has a text (a failsafe notice) is announced."""
        if out.result != MAV_RESULT_ACCEPTED:
            if out.text:  # one STATUSTEXT per refused command (commands are few; setpoint streams are not)
                self._notify(MAV_SEVERITY_WARNING, out.text, "refused", command=command, result=out.result)
            return
        if not out.changed:
            if out.text and event is not None:
                self._notify(out.severity, out.text, event)
            return
        cmd = self.commander
        # Arming: t_arm is the next tick. A mode change: hold where the vehicle is at the next tick.
        self._hold = None
        self._mission_io.mode_changed()
        if cmd.offboard and command == MAV_CMD_DO_SET_MODE:
            self.setpoints.restart_references()
        if not cmd.armed:
            self._t_arm = None
        if event is None:
            event = "mode" if command != MAV_CMD_COMPONENT_ARM_DISARM else ("arm" if cmd.armed else "disarm")
        self._log_event(event, mode=cmd.mode_name, armed=cmd.armed, text=out.text or "")
        self._send_heartbeat()
        if out.text:
            self._statustext(out.severity, out.text)
        self._say(f"fc: {out.text}")

    def _on_position_target(self, req: PositionTarget) -> None:
        st = self._st
        reason = self.setpoints.submit(self._now_us(), self._wall(), att_enu=st.att if st is not None else _ZERO3,
                                       fence=self._fence(), **req.fields)
        if reason is not None:
            self._refusal(reason)
        else:
            self._attitude_offboard = False
            self._wait_suspended = False

    # ---- parameters (fc.params) ----------------------------------------------------------------------------
    def _on_param(self, link: GcsLink, req: ParamRequest) -> None:
        server = self.param_server
        if req.msg_id == MSG_ID_PARAM_REQUEST_LIST:
            server.request_list(link)
            return
        if req.msg_id == MSG_ID_PARAM_REQUEST_READ:
            out = server.read(link, req.param_id, req.param_index)
        else:
            out = server.set(self.links, req.param_id, req.param_value, req.param_type)
        if out.text:
            self._refusal(out.text, param=req.param_id)
        if out.changed:
            self._params_changed(out.changed)

    def _on_param_storage(self, link: GcsLink, req: Command) -> None:
        opts = self.opts
        out = storage_command(self.param_store, req.params[0], load_path=opts.params_path,
                              save_path=opts.params_save)
        link.send(link.outbox.command_ack(req.command, out.result, req.src_system, req.src_component))
        if out.text:
            ok = out.result == MAV_RESULT_ACCEPTED
            self._notify(MAV_SEVERITY_INFO if ok else MAV_SEVERITY_WARNING, out.text, "param_storage")
        if out.changed:
            self._params_changed(out.changed)
            indexes = [i for i in map(self.param_store.index_of, out.changed) if i is not None]
            for each in self.links:  # every GCS learns the new values
                self.param_server.queue(each, indexes)

    def _params_changed(self, names: Sequence[str]) -> None:
        """Accepted parameter changes: the cascade reads the new configuration at its next tick."""
        store = self.param_store
        if any(store.definition(n).path is not None for n in names):
            self.cascade.configure(store.to_config())
        values = [store.get(n) for n in names]
        self._read_params()  # the commander's parameters too, at once (SIM_OF_WAIT must act on this tick)
        self._log_event("param", names=list(names), values=values)
        self._say("fc: param " + ", ".join(f"{n}={v:g}" for n, v in zip(names, values)))

    # ---- wall-clock housekeeping ---------------------------------------------------------------------------
    def _housekeeping(self, now: float) -> None:
        self._next_housekeeping = now + HOUSEKEEPING_S
        self._mission_io.pump(now)
        if self.signing is not None:
            self.signing.advance()
        self._read_params()
        if self._held is not None and now - self._held_since >= self._p["COM_OF_LOSS_T"]:
            frame, self._held = self._held, None
            self._wait_suspended = True  # the script has been silent too long: stop waiting until it streams again
            self._on_state(frame)
        if self._plant_up and now - self._last_state_wall > LINK_TIMEOUT_S:
            self._plant_up = False
            armed = self.commander.armed
            self._plant_lost_armed = armed
            text = "plant link lost: armed, nothing to fly" if armed else "plant link lost"
            self._notify(MAV_SEVERITY_CRITICAL, text, "plant_link_lost")
        if not self._plant_up and now >= self._next_wall_hb:
            self._next_wall_hb = now + WALL_HEARTBEAT_S
            cmd = self.commander
            self.plant.send_heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode,
                                      system_status=cmd.system_status)
            self._send_heartbeat()

    def _read_params(self) -> None:
        """The commander's parameters from the ParamStore (the table's defaults for names it does not hold)."""
        store = getattr(self, "param_store", None)
        p = self._p
        for name in FAILSAFE_NAMES:
            if store is not None and name in store:
                p[name] = float(store.get(name))
        self._offboard_horizon_us = round(p["COM_OF_LOSS_T"] * 1e6)  # per tick below: computed here, once
        self._of_wait = p["SIM_OF_WAIT"] == 1

    # ---- output helpers ------------------------------------------------------------------------------------
    def _now_us(self) -> int:
        return self._t_now

    def _send_heartbeat(self) -> None:
        cmd = self.commander
        base, custom, status = cmd.base_mode, cmd.custom_mode, cmd.system_status
        for link in self.links:
            link.send(link.outbox.heartbeat(base_mode=base, custom_mode=custom, system_status=status))

    def _statustext(self, severity: int, text: str) -> None:
        for link in self.links:
            link.send(link.outbox.statustext(severity, text))

    def _notify(self, severity: int, text: str, event: str, **detail: Any) -> None:
        self._statustext(severity, text)
        self._log_event(event, text=text, **detail)
        self._say(f"fc: {text}")

    def _refusal(self, text: str, **detail: Any) -> None:
        """A refused setpoint: STATUSTEXT + event, the same text at most once per REFUSAL_REPEAT_S (wall)."""
        now = self._wall()
        last = self._refusals.get(text)
        if last is not None and now - last < REFUSAL_REPEAT_S:
            self.refusals_suppressed += 1
            return
        if len(self._refusals) > 64:
            self._refusals.clear()
        self._refusals[text] = now
        self._statustext(MAV_SEVERITY_WARNING, text)
        self._log_event("refused", text=text, **detail)
        self._say(f"fc: {text}")

    def _log_event(self, event: str, **detail: Any) -> None:
        if self.log is not None:
            self.log.event(self._now_us(), event, **detail)

    def _say(self, line: str) -> None:
        if not self.opts.quiet:
            print(line, file=self._err, flush=True)

    def _internal_error(self) -> None:
        self.internal_errors += 1
        if self.internal_errors <= MAX_TRACEBACKS:
            print("fc: internal error (the loop goes on):", file=self._err)
            traceback.print_exc(file=self._err)
            self._err.flush()


def _waiter(fds: list[int]) -> Callable[[float], list[tuple[int, int]]]:
    """``wait(timeout_s) -> [(fd, events)]`` of readable fds: poll(2) where there is one, select(2) elsewhere."""
    if hasattr(select, "poll"):
        poller = select.poll()
        for fd in fds:
            poller.register(fd, select.POLLIN)
        poll = poller.poll
        ceil = math.ceil

        def wait_poll(timeout_s: float) -> list[tuple[int, int]]:
            return poll(ceil(timeout_s * 1000.0))

        return wait_poll

    def wait_select(timeout_s: float) -> list[tuple[int, int]]:
        return [(fd, 1) for fd in select.select(fds, [], [], timeout_s)[0]]

    return wait_select


def _drain(sock: socket.socket) -> None:
    try:
        while sock.recv(64):
            pass
    except OSError:
        pass


# ---- command line --------------------------------------------------------------------------------------------
def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{text!r}: port must be in 0..65535")
    return port


def _hostport(text: str) -> Address:
    try:
        return parse_hostport(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _bind(text: str) -> tuple[str | None, int]:
    """``PORT`` (on the ``--listen`` host) or ``HOST:PORT``."""
    try:
        host, port = parse_hostport(text, default_host="")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None
    return (host or None, port)


def _bind_address(given: tuple[str | None, int] | None, listen: str, default_port: int) -> Address:
    if given is None:
        return (listen, default_port)
    return (given[0] or listen, given[1])


def is_loopback(addr: Address) -> bool:
    """Only this machine can reach a socket bound to ``addr``."""
    return addr[0].startswith("127.")


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-fc",
        description="The PD+ESO flight controller as a MAVLink SITL process (PX4 ports and conventions).",
    )
    p.add_argument("--config", metavar="FILE", help="fc YAML laid over fc/defaults.yaml")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="offsets every default port, sysid 1+N")
    p.add_argument("--sim", type=_hostport, metavar="HOST:PORT", help="simlink (default 127.0.0.1:4560+N)")
    p.add_argument("--listen", metavar="HOST", default=LOOPBACK,
                   help=f"address the GCS and API links bind (default {LOOPBACK}: this machine only; 0.0.0.0 = every "
                        "interface; beyond loopback without signing fc warns)")
    p.add_argument("--gcs-bind", type=_bind, metavar="[HOST:]PORT",
                   help="GCS link port (default 18570+N; 0 = any), on the --listen host unless given")
    p.add_argument("--gcs-remote", type=_hostport, metavar="HOST:PORT",
                   help="GCS default destination (default 127.0.0.1:14550; port 0 = peers only)")
    p.add_argument("--api-bind", type=_bind, metavar="[HOST:]PORT",
                   help="API link port (default 14580+N; 0 = any), on the --listen host unless given")
    p.add_argument("--api-remote", type=_hostport, metavar="HOST:PORT",
                   help="API default destination (default 127.0.0.1:14540+N; port 0 = peers only)")
    p.add_argument("--system-id", type=int, metavar="ID", help="MAVLink system id (default 1+N)")
    p.add_argument("--log", metavar="PATH.mcap", help="onboard log (MCAP: /fc/tick, /fc/event)")
    p.add_argument("--quiet", action="store_true", help="only the start line (no status lines, no summary)")
    p.add_argument("--params", metavar="FILE.yaml", help="parameter file (NAME: value, fc.params) loaded at start")
    p.add_argument("--params-save", metavar="FILE.yaml",
                   help="where MAV_CMD_PREFLIGHT_STORAGE saves the parameters (none: saving is denied)")
    p.add_argument("--signing-key", metavar="FILE",
                   help="MAVLink 2 signing: the vehicle's secret key, 64 hexadecimal characters in FILE; fc then "
                        "signs what it sends and accepts only frames signed with it (docs/sitl.md)")
    p.add_argument("--signing-passphrase", metavar="TEXT",
                   help="the signing key as the SHA-256 of TEXT (MAVProxy's 'signing setup TEXT'); visible to "
                        "other users in the process list: prefer --signing-key")
    p.add_argument("--no-setup-signing", action="store_true",
                   help="refuse SETUP_SIGNING (default: accepted from this machine, signed if a key is set)")
    p.add_argument("--home", metavar="LAT,LON,ALT",
                   help="geodetic origin of the local frame (deg, deg, m AMSL; default PX4 SITL's "
                        f"{DEFAULT_HOME[0]},{DEFAULT_HOME[1]},{DEFAULT_HOME[2]:g})")
    p.add_argument("--cpu", type=int, metavar="N",
                   help="run on CPU N only, without busy-polling, the log writer on the other CPUs (sitl up puts "
                        "simlink and fc on one CPU: sitl_common/cpus.py)")
    return p


def options_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Options:
    n = args.instance
    if not 0 <= n <= 254:
        parser.error(f"--instance {n}: must be in 0..254")
    sysid = args.system_id if args.system_id is not None else 1 + n
    if not 1 <= sysid <= 255:
        parser.error(f"--system-id {sysid}: must be in 1..255")
    if args.cpu is not None and not cpus.available():
        parser.error("--cpu: this OS does not let a process choose its CPUs")
    if args.cpu is not None and args.cpu not in cpus.allowed():
        parser.error(f"--cpu {args.cpu}: not a CPU this process may use (allowed: {sorted(cpus.allowed())})")
    sim = args.sim or ("127.0.0.1", 4560 + n)
    if sim[1] == 0:
        parser.error("--sim: port 0 is not simlink's address")
    try:
        sim = resolve(*sim)
        gcs_remote = resolve(*(args.gcs_remote or ("127.0.0.1", 14550)))
        api_remote = resolve(*(args.api_remote or ("127.0.0.1", 14540 + n)))
        gcs_bind = resolve(*_bind_address(args.gcs_bind, args.listen, 18570 + n))
        api_bind = resolve(*_bind_address(args.api_bind, args.listen, 14580 + n))
    except OSError as exc:
        parser.error(f"cannot resolve an address: {exc}")
    if args.signing_key and args.signing_passphrase:
        parser.error("--signing-key and --signing-passphrase: give one")
    home = DEFAULT_HOME
    if args.home:
        try:
            home = parse_home(args.home)
        except GeoError as exc:
            parser.error(f"--home: {exc}")
    key = None
    try:
        if args.signing_key:
            key = key_from_file(Path(args.signing_key))
        elif args.signing_passphrase is not None:
            key = key_from_passphrase(args.signing_passphrase)
    except SigningKeyError as exc:
        parser.error(str(exc))
    return Options(
        sim=sim, gcs_bind=gcs_bind, gcs_remote=gcs_remote, api_bind=api_bind, api_remote=api_remote,
        system_id=sysid, log_path=Path(args.log) if args.log else None, quiet=args.quiet,
        params_path=Path(args.params) if args.params else None,
        params_save=Path(args.params_save) if args.params_save else None, cpu=args.cpu,
        signing_key=key, setup_signing=not args.no_setup_signing, home=home,
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    opts = options_from_args(args, parser)
    try:
        config = load_config(args.config)
    except ConfigError as exc:
        print(f"fc: configuration error:\n{exc}", file=sys.stderr)
        return 2
    store = ParamStore(config)
    if opts.params_path is not None:
        try:
            store.load_yaml(opts.params_path)
        except ParamError as exc:
            print(f"fc: parameter error:\n{exc}", file=sys.stderr)
            return 2
    try:
        fc = FlightController(store.to_config(), opts, params=store)
    except OSError as exc:
        print(f"fc: cannot start: {exc}", file=sys.stderr)
        return 1
    if opts.cpu is not None:
        cpus.pin(opts.cpu)  # after the log writer started: it stays on the other CPUs
    wake_r, wake_w = socket.socketpair()
    wake_r.setblocking(False)
    wake_w.setblocking(False)
    previous: dict[int, Any] = {}

    def on_signal(signum: int, _frame: Any) -> None:
        fc.stop()

    # Handlers first: a signal any time after the start line stops the loop and finishes the log.
    old_wakeup = signal.set_wakeup_fd(wake_w.fileno())
    for sig in (signal.SIGINT, signal.SIGTERM):
        previous[sig] = signal.signal(sig, on_signal)
    try:
        print(fc.describe(), flush=True)
        warning = fc.exposure_warning()
        if warning is not None:
            print(f"fc: {warning}", file=sys.stderr, flush=True)
            fc.warn_exposed()  # and a STATUSTEXT (again to each new peer)
        # Everything built so far lives as long as the process: keep it out of the cyclic GC's generations, so
        # a full collection does not walk pymavlink's tables in the middle of a lockstep exchange.
        gc.collect()
        gc.freeze()
        fc.run(wake=wake_r)
    finally:
        fc.close()
        signal.set_wakeup_fd(old_wakeup)
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        wake_r.close()
        wake_w.close()
    if not opts.quiet:
        print("fc: stopped; " + " ".join(f"{k}={v}" for k, v in fc.stats().items()), file=sys.stderr, flush=True)
    return 0
