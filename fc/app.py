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
- telemetry in simulated time: HEARTBEAT 1 Hz (and at once on arm/mode changes), ATTITUDE + LOCAL_POSITION_NED
  at 50 Hz on the GCS link and 100 Hz on the API link.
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
from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

from fc.commander import (
    MAV_CMD_DO_SET_MODE,
    MAV_RESULT_ACCEPTED,
    MAV_SEVERITY_CRITICAL,
    MAV_SEVERITY_INFO,
    MAV_SEVERITY_WARNING,
    Commander,
    Outcome,
    Readiness,
    decode_custom_mode,
)
from fc.config import ConfigError, FcConfig, load_config
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.log import FcLog
from fc.mavlink.gcs import Command, GcsLink, ModeRequest, PositionTarget
from fc.mavlink.link import RECV_BYTES, Address, parse_hostport, resolve
from fc.mavlink.plant import REPEAT, RESTART, ZERO_CONTROLS, PlantLink, classify
from fc.mavlink.telemetry import time_boot_ms
from fc.scheduler import Divider
from fc.setpoint import SetpointStore
from sitl_common import frames, plantlink
from sitl_common.plantlink import PlantState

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

GCS_TELEMETRY_HZ = 50
API_TELEMETRY_HZ = 100
HEARTBEAT_HZ = 1
CASE_T0_HZ = 1
CASE_T0_NAME = "CASE_T0"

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


class FlightController:
    """The process's state and loop. ``run`` until ``stop`` (safe from a signal handler); then ``close``."""

    def __init__(self, config: FcConfig, opts: Options, *, err: TextIO = sys.stderr,
                 wall_clock: Callable[[], float] = time.monotonic) -> None:
        self.opts = opts
        self._err = err
        self._wall = wall_clock
        self.cascade = Cascade(config)
        self.commander = Commander()
        self.setpoints = SetpointStore()
        sysid = opts.system_id
        self.plant = PlantLink(opts.sim, sysid)
        opened: list[PlantLink | GcsLink] = [self.plant]
        try:
            self.gcs = GcsLink("gcs", opts.gcs_bind, opts.gcs_remote, sysid)
            opened.append(self.gcs)
            self.api = GcsLink("api", opts.api_bind, opts.api_remote, sysid)
            opened.append(self.api)
            self.log = FcLog(opts.log_path) if opts.log_path is not None else None
        except OSError:
            for item in opened:
                item.close()
            raise
        self.links = (self.gcs, self.api)
        # Time base (simulated) and the lockstep cache.
        self._last_t: int | None = None  # the last state answered (the lockstep cache's key)
        self._t_now = 0  # simulated time of the tick being run / last run (0 before the first state)
        self._reply = b""
        self._t_arm: int | None = None
        self._hold: Setpoint | None = None
        self._sp = Setpoint(_ZERO3)
        self._controls: tuple[float, float, float, float] = ZERO_CONTROLS
        self._ticked = False
        # Telemetry dividers, simulated time.
        self._hb_div = Divider(HEARTBEAT_HZ)
        self._gcs_div = Divider(GCS_TELEMETRY_HZ)
        self._api_div = Divider(API_TELEMETRY_HZ)
        self._case_div = Divider(CASE_T0_HZ)
        self._sim_dividers = (self._hb_div, self._gcs_div, self._api_div, self._case_div)
        self._due_us = 0  # the earliest next_us of the dividers: nothing to check before it
        # Wall-clock liveness.
        self._plant_up = False
        self._ever_up = False
        self._last_state_wall = 0.0
        self._next_wall_hb = 0.0
        self._next_housekeeping = 0.0
        self._refusals: dict[str, float] = {}
        self.refusals_suppressed = 0
        self.internal_errors = 0
        self._warned_foreign = False
        self._stop = False
        self._spin_until = 0.0
        self._replied_wall = -1.0
        self._fast_plant = False

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def describe(self) -> str:
        sim = self.opts.sim
        return (f"fc: plant udp://{sim[0]}:{sim[1]} gcs {self.gcs.udp.describe()} "
                f"api {self.api.udp.describe()}")

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        if self.log is not None:
            self.log.close()
        self.plant.close()
        for link in self.links:
            link.close()

    def stats(self) -> dict[str, int]:
        p = self.plant
        return {
            "states": p.states, "repeats": p.repeats, "stale": p.stale, "restarts": p.restarts,
            "bad_state": p.bad_state, "foreign": p.foreign, "plant_garbage_bytes": p.parser.garbage_bytes,
            "gcs_datagrams": self.gcs.datagrams, "gcs_malformed": self.gcs.malformed,
            "api_datagrams": self.api.datagrams, "api_malformed": self.api.malformed,
            "not_for_us": self.gcs.not_for_us + self.api.not_for_us,
            "setpoints": self.setpoints.accepted, "setpoints_refused": self.setpoints.refused,
            "setpoint_refusals_suppressed": self.refusals_suppressed, "internal_errors": self.internal_errors,
        }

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
        while not self._stop:
            timeout = self._next_housekeeping - now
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
        plant = self.plant
        try:
            data, addr = plant.sock.recvfrom(RECV_BYTES)
        except OSError:
            return
        if addr != plant.sim:
            plant.foreign += 1
            if not self._warned_foreign:
                self._warned_foreign = True
                self._say(f"fc: ignoring plant-port datagrams from {addr[0]}:{addr[1]} "
                          f"(simlink is {plant.sim[0]}:{plant.sim[1]})")
            return
        for frame in plant.parser.feed(data):
            if frame.msg_id == plantlink.ID_STATE:
                self._on_state(frame)

    def _on_state(self, frame: Any) -> None:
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
        try:
            st = plantlink.decode_state(frame)
        except (ValueError, ZeroDivisionError, OverflowError):
            plant.bad_state += 1
            return
        if not math.isfinite(sum(st.pos) + sum(st.vel) + sum(st.att) + sum(st.euler_rates)):
            plant.bad_state += 1
            return
        self._state_seen()
        plant.states += 1
        self._t_now = t
        armed = self._tick(t, st)
        reply = plant.controls(t, self._controls, armed)
        self._reply = reply
        self._last_t = t
        plant.send(reply)
        self._after_tick(t, st, frame.fields, armed)
        now = self._wall()
        self._spin_until = now + SPIN_S if self._fast_plant else 0.0
        self._replied_wall = now

    def _state_seen(self) -> None:
        now = self._last_state_wall = self._wall()
        self._fast_plant = now - self._replied_wall < SPIN_S
        if not self._plant_up:
            self._plant_up = True
            if self._ever_up:
                self._notify(MAV_SEVERITY_INFO, "plant link restored", "plant_link_restored")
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
        for div in self._sim_dividers:
            div.reset()
        self._due_us = 0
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
            self._case_div.reset()
            self._due_us = 0
            self._on_arm_tick(t)
        hold = self._hold
        if hold is None:
            hold = self._hold = Setpoint(meas.pos, yaw_rad=meas.att[2])
        case_t = t - t_arm
        if case_t >= cascade.next_tick_us():
            sp = hold
            if self.commander.offboard:
                sp = self.setpoints.setpoint_at(t, t_arm, hold.yaw_rad) or hold
            self._sp = sp
            self._controls = cascade.update(case_t, meas, sp)
            self._ticked = True
        else:
            self._ticked = False
        return True

    def _after_tick(self, t: int, st: PlantState, odo: Any, armed: bool) -> None:
        """What can wait until the reply is on its way: log, CASE_T0, telemetry."""
        log = self.log
        if log is not None and self._ticked:
            self._log_tick(log, t, st, armed)
        if t < self._due_us:
            return
        if armed and self._case_div.due(t):
            self._send_case_t0()
        gcs_due = self._gcs_div.due(t)
        api_due = self._api_div.due(t)
        if gcs_due or api_due:
            ms = time_boot_ms(t)
            att = frames.euler_enu_to_ned(st.att)
            rates = (odo.rollspeed, odo.pitchspeed, odo.yawspeed)
            pos = (odo.x, odo.y, odo.z)
            vel = (odo.vx, odo.vy, odo.vz)
            gcs, api = self.gcs, self.api
            if gcs_due and gcs.udp.dests:
                gcs.send(gcs.outbox.attitude_position(ms, att, rates, pos, vel))
            if api_due and api.udp.dests:
                api.send(api.outbox.attitude_position(ms, att, rates, pos, vel))
        if self._hb_div.due(t):
            self._send_heartbeat()
        self._due_us = min(d.next_us or 0 for d in self._sim_dividers if d is not self._case_div or armed)

    def _log_tick(self, log: FcLog, t: int, st: PlantState, armed: bool) -> None:
        c = self.cascade
        e = c.esos
        sp = self._sp
        if armed:
            case_t = t - (self._t_arm or 0)
            u_raw, u_clip = c.u_raw, c.u_clip
        else:
            case_t = -1
            u_raw = u_clip = ZERO_CONTROLS
        log.tick((
            t, case_t, int(armed), *st.pos, *st.att, *st.vel, *st.euler_rates,
            *sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, *u_raw, *u_clip,
            e[0].z1, e[1].z1, e[2].z1, e[3].z1, e[4].z1, e[5].z1,
            e[0].z2, e[1].z2, e[2].z2, e[3].z2, e[4].z2, e[5].z2,
            e[0].z3, e[1].z3, e[2].z3, e[3].z3, e[4].z3, e[5].z3,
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
        for req in link.read():
            if isinstance(req, PositionTarget):
                self._on_position_target(req)
            elif isinstance(req, Command):
                self._on_command(link, req)
            elif isinstance(req, ModeRequest):
                self._on_mode_request(link, req)

    def _readiness(self) -> Readiness:
        store = self.setpoints
        return Readiness(
            plant_ok=self._plant_up,
            setpoint_fresh=store.fresh(self._now_us(), self._wall()),
            has_setpoint=store.has_setpoint,
        )

    def _on_command(self, link: GcsLink, req: Command) -> None:
        out = self.commander.command(req.command, req.params, self._readiness())
        link.send(link.outbox.command_ack(req.command, out.result, req.src_system, req.src_component))
        self._apply(out, command=req.command)

    def _on_mode_request(self, link: GcsLink, req: ModeRequest) -> None:
        main, sub = decode_custom_mode(req.custom_mode)
        out = self.commander.set_mode(req.base_mode, main, sub, self._readiness())
        link.send(link.outbox.command_ack(MAV_CMD_DO_SET_MODE, out.result, req.src_system, req.src_component))
        self._apply(out, command=MAV_CMD_DO_SET_MODE)

    def _apply(self, out: Outcome, *, command: int) -> None:
        """Act on the commander's answer: refusal text, or a change (heartbeat now, event, new hold point)."""
        if out.result != MAV_RESULT_ACCEPTED:
            if out.text:  # one STATUSTEXT per refused command (commands are few; setpoint streams are not)
                self._notify(MAV_SEVERITY_WARNING, out.text, "refused", command=command, result=out.result)
            return
        if not out.changed:
            return
        cmd = self.commander
        # Arming: t_arm is the next tick. A mode change: hold where the vehicle is at the next tick.
        self._hold = None
        if not cmd.armed:
            self._t_arm = None
        event = "mode" if command == MAV_CMD_DO_SET_MODE else ("arm" if cmd.armed else "disarm")
        self._log_event(event, mode=cmd.mode_name, armed=cmd.armed, text=out.text or "")
        self._send_heartbeat()
        if out.text:
            self._statustext(out.severity, out.text)
        self._say(f"fc: {out.text}")

    def _on_position_target(self, req: PositionTarget) -> None:
        reason = self.setpoints.submit(self._now_us(), self._wall(), **req.fields)
        if reason is not None:
            self._refusal(reason)

    # ---- wall-clock housekeeping ---------------------------------------------------------------------------
    def _housekeeping(self, now: float) -> None:
        self._next_housekeeping = now + HOUSEKEEPING_S
        if self._plant_up and now - self._last_state_wall > LINK_TIMEOUT_S:
            self._plant_up = False
            self._notify(MAV_SEVERITY_CRITICAL, "plant link lost", "plant_link_lost")
        if not self._plant_up and now >= self._next_wall_hb:
            self._next_wall_hb = now + WALL_HEARTBEAT_S
            cmd = self.commander
            self.plant.send_heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode,
                                      system_status=cmd.system_status)
            self._send_heartbeat()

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


def _bind(text: str) -> Address:
    """``PORT`` (on 0.0.0.0) or ``HOST:PORT``."""
    try:
        return parse_hostport(text, default_host="0.0.0.0")
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-fc",
        description="The PD+ESO flight controller as a MAVLink SITL process (PX4 ports and conventions).",
    )
    p.add_argument("--config", metavar="FILE", help="fc YAML laid over fc/defaults.yaml")
    p.add_argument("--instance", type=int, default=0, metavar="N", help="offsets every default port, sysid 1+N")
    p.add_argument("--sim", type=_hostport, metavar="HOST:PORT", help="simlink (default 127.0.0.1:4560+N)")
    p.add_argument("--gcs-bind", type=_bind, metavar="PORT", help="GCS link port (default 18570+N; 0 = any)")
    p.add_argument("--gcs-remote", type=_hostport, metavar="HOST:PORT",
                   help="GCS default destination (default 127.0.0.1:14550; port 0 = peers only)")
    p.add_argument("--api-bind", type=_bind, metavar="PORT", help="API link port (default 14580+N; 0 = any)")
    p.add_argument("--api-remote", type=_hostport, metavar="HOST:PORT",
                   help="API default destination (default 127.0.0.1:14540+N; port 0 = peers only)")
    p.add_argument("--system-id", type=int, metavar="ID", help="MAVLink system id (default 1+N)")
    p.add_argument("--log", metavar="PATH.mcap", help="onboard log (MCAP: /fc/tick, /fc/event)")
    p.add_argument("--quiet", action="store_true", help="only the start line (no status lines, no summary)")
    return p


def options_from_args(args: argparse.Namespace, parser: argparse.ArgumentParser) -> Options:
    n = args.instance
    if not 0 <= n <= 254:
        parser.error(f"--instance {n}: must be in 0..254")
    sysid = args.system_id if args.system_id is not None else 1 + n
    if not 1 <= sysid <= 255:
        parser.error(f"--system-id {sysid}: must be in 1..255")
    sim = args.sim or ("127.0.0.1", 4560 + n)
    if sim[1] == 0:
        parser.error("--sim: port 0 is not simlink's address")
    try:
        sim = resolve(*sim)
        gcs_remote = resolve(*(args.gcs_remote or ("127.0.0.1", 14550)))
        api_remote = resolve(*(args.api_remote or ("127.0.0.1", 14540 + n)))
        gcs_bind = resolve(*(args.gcs_bind or ("0.0.0.0", 18570 + n)))
        api_bind = resolve(*(args.api_bind or ("0.0.0.0", 14580 + n)))
    except OSError as exc:
        parser.error(f"cannot resolve an address: {exc}")
    return Options(
        sim=sim, gcs_bind=gcs_bind, gcs_remote=gcs_remote, api_bind=api_bind, api_remote=api_remote,
        system_id=sysid, log_path=Path(args.log) if args.log else None, quiet=args.quiet,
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
    try:
        fc = FlightController(config, opts)
    except OSError as exc:
        print(f"fc: cannot start: {exc}", file=sys.stderr)
        return 1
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
