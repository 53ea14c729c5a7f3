"""The flight-controller process (``sitl-fc``, ``python -m fc``): the shell around the vehicle core.

The vehicle itself (modes, failsafes, navigator, offboard setpoints, the cascade) is ``fc.vehicle.Vehicle``: no
sockets, no clock. This module is the process: the sockets (plant link, GCS and API links, a signal wake-up
socket), one thread and one poll loop over them, the services, argument parsing. The wall clock is read only for
liveness and I/O pacing and handed to the core where its PX4-like double-clock loss checks need it; everything
the vehicle does runs on the simulated time of the plant's states (docs/sitl.md):

- plant-port datagrams go to ``fc.plantside.PlantSide``: the lockstep's end (the compiled exchange,
  ``fc.exchange``, and the core's tick for what it returns on), SIM_OF_WAIT, the plant link's liveness;
- the periodic work on simulated time (CASE_T0, the core's checks, telemetry, status records) is
  ``fc.periodic.Periodic``;
- what the GCS links decode goes to the core (``Vehicle.handle``) or to the process's own services
  (``fc.gcs_service``: parameters, stream requests, TIMESYNC, signing; ``fc.mavlink.log_download``: the
  onboard logs, its answers paced from the poll loop); the core's replies go out through ``fc.outputs``.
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
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TextIO

from fc import exchange as fx
from fc.commander import (
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)
from fc.config import ConfigError, FcConfig, load_config
from fc.control import kernel as ck
from fc.failure_injection import FailureInjection, scenario_windows
from fc.gcs_service import GcsServices
from fc.geo import DEFAULT_HOME, GeoError, parse_home
from fc.log import FcLog
from fc.mavlink.gcs import (
    AttitudeTargetRequest,
    Command,
    GcsLink,
    GlobalTarget,
    MissionRequest,
    ModeRequest,
    PeerHeartbeat,
    PositionTarget,
)
from fc.mavlink.link import Address, parse_hostport, resolve
from fc.mavlink.log_download import LogDownload, LogRequest
from fc.mavlink.plant import PlantLink
from fc.mavlink.signing import SigningKeyError, VehicleSigning, key_from_file, key_from_passphrase
from fc.onboard_logs import log_directory
from fc.outputs import Outputs
from fc.params import (
    MAV_CMD_PREFLIGHT_STORAGE,
    ParamError,
    ParamStore,
)
from fc.periodic import Periodic
from fc.plantside import PlantSide
from fc.plantside import counters as plant_counters
from fc.vehicle import MAV_TYPE_GCS, Vehicle
from sitl_common import cpus, failures, ports
from sitl_common.startup import mark, notice

#: Where the GCS and API links bind unless ``--listen`` says otherwise: reachable from this machine only.
LOOPBACK = "127.0.0.1"
#: Housekeeping period (wall): liveness checks; also the poll timeout.
HOUSEKEEPING_S = 0.1
#: While the plant keeps its next state queued, up to PLANT_BURST plant datagrams are read in a row without a
#: poll (~1.5 us each), then one poll serves every socket: a GCS datagram waits at most this many exchanges.
PLANT_BURST = 4
#: What a GCS link decodes that the vehicle core handles (``Vehicle.handle``); the commands of SHELL_COMMANDS
#: (parameter storage, telemetry streams) stay here.
VEHICLE_REQUESTS = (PositionTarget, Command, ModeRequest, AttitudeTargetRequest, MissionRequest, GlobalTarget)
SHELL_COMMANDS = frozenset((MAV_CMD_PREFLIGHT_STORAGE, MAV_CMD_SET_MESSAGE_INTERVAL, MAV_CMD_REQUEST_MESSAGE,
                            MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES, MAV_CMD_REQUEST_PROTOCOL_VERSION))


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
    failure_windows: tuple[Any, ...] = ()  # --scenario: its world.faults of fc's units (fc.failure_injection)


class FlightController:
    """The process shell around the vehicle core (``fc.vehicle``): sockets, wall clock, poll loop, services.
    ``run`` until ``stop`` (safe from a signal handler); then ``close``."""

    def __init__(self, config: FcConfig, opts: Options, *, err: TextIO = sys.stderr,
                 wall_clock: Callable[[], float] = time.monotonic, params: ParamStore | None = None) -> None:
        self.opts = opts
        self._wall = wall_clock
        self.vehicle = v = Vehicle(config, param_store=params, home=opts.home)
        mark("fc:vehicle")
        self.param_store = v.param_store  # fc.params: every tunable
        sysid = opts.system_id
        self.plant = PlantLink(opts.sim, sysid, record=v.record)
        opened: list[PlantLink | GcsLink] = [self.plant]
        # MAVLink 2 signing of the GCS and API links (fc.mavlink.signing): link ids 0 and 1.
        sign = VehicleSigning(opts.signing_key) if opts.signing_key is not None else None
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
        mark("fc:links")
        self.links = (self.gcs, self.api)
        self.out = Outputs(v, self.links, self.log, wall=wall_clock, quiet=opts.quiet, err=err)
        self.periodic = Periodic(v, self.links, self.out, self.log, wall=wall_clock)
        self.streams = self.periodic.streams
        self.services = GcsServices(v, self.links, self.streams, self.out, signing=sign,
                                    setup_signing=opts.setup_signing, params_path=opts.params_path,
                                    params_save=opts.params_save, reset_due=self.periodic.reset_due,
                                    log_dir=log_directory(opts.log_path))
        self.param_server = self.services.param_server
        self.exposure_warning = self.services.exposure_warning
        self.warn_exposed = self.services.warn_exposed
        # Log download (LOG_REQUEST_*) over the directory of the onboard log.
        self.log_download = LogDownload(directory=log_directory(opts.log_path), active=opts.log_path,
                                        refuse=self.out.refusal,
                                        notify=lambda sev, text: self.out.notify(sev, text, "log_erase"))
        # The services: the GCS requests each answers (by type; the rest go to GcsServices), and those whose
        # answers go out in wall-paced bursts (``streaming``, ``pump(now)`` -> seconds to the next burst).
        self.handlers: dict[type, Callable[[GcsLink, Any], None]] = {LogRequest: self.log_download.handle}
        self.paced: list[Any] = [self.param_server, self.log_download]
        self.plant_side = PlantSide(v, self.plant, self.out, self.periodic, self.log, wall=wall_clock,
                                    may_spin=opts.cpu is None)
        # MAV_CMD_INJECT_FAILURE (fc.failure_injection): the battery and the links here, the sensors in simlink.
        self.failures = FailureInjection(params=v.params, battery=v.battery, links=self.links,
                                         has_gps=lambda: v.gps is not None, plant_up=lambda: v.plant_up,
                                         send_plant=self.plant.send, encoder=self.plant.outbox.encoder,
                                         emit=self.out.emit, schedule=opts.failure_windows)
        self.plant_side.on_command_ack = self.failures.on_plant_ack
        if opts.failure_windows:
            self.periodic.before_checks = lambda t: self.failures.at_case_time(
                None if v.t_arm is None else (t - v.t_arm) * 1e-6)
        mark("fc:loaded:exchange")
        self._next_housekeeping = 0.0
        self.plant_early_reads = 0  # plant datagrams read without a poll (run: PLANT_BURST)
        self._stop = False

    @property
    def fast_exchanges(self) -> int:
        """States the compiled exchange ticked alone (the rest the core ticked)."""
        return self.plant_side.fast_exchanges

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def describe(self) -> str:
        sim = self.opts.sim
        signed = "; MAVLink 2 signing on" if self.services.signing is not None else ""
        return f"fc: plant udp://{sim[0]}:{sim[1]} gcs {self.gcs.udp.describe()} api {self.api.udp.describe()}{signed}"

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        self.log_download.close()
        if self.log is not None:
            self.out.log_event("counters", **self.stats())  # what arrived and what was dropped, as the exit line
            self.log.close()
        self.services.close()
        self.plant.close()
        for link in self.links:
            link.close()

    def stats(self) -> dict[str, int]:
        """Every counter (the exit line prints these; ``plant_*`` from the plant port's parser, ``gcs_*`` and
        ``api_*`` from each GCS link's: what was received, what was dropped and why)."""
        out = plant_counters(self.plant)
        for link in self.links:
            for key, value in link.counters().items():
                out[f"{link.name}_{key}"] = value
        v = self.vehicle
        out.update({
            "not_for_us": self.gcs.not_for_us + self.api.not_for_us,
            "setpoints": v.setpoints.accepted, "setpoints_refused": v.setpoints.refused,
            "attitude_setpoints_refused": v.setpoint_attitude_refused,
            "setpoint_refusals_suppressed": self.out.refusals_suppressed, "internal_errors": self.out.internal_errors,
            "setup_signing_refused": self.services.setup_signing_refused,
            "held_states": self.plant_side.held_states, "plant_early_reads": self.plant_early_reads,
            "fast_exchanges": self.fast_exchanges, **self.services.ftp_counters(), **self.log_download.counters(),
        })
        return out

    def run(self, wake: socket.socket | None = None) -> None:
        """Serve until :meth:`stop`. ``wake`` (readable on a signal) interrupts the wait at once."""
        plant_fd = self.plant.sock.fileno()
        gcs_fd = self.gcs.udp.sock.fileno()
        api_fd = self.api.udp.sock.fileno()
        fds = [plant_fd, gcs_fd, api_fd] + ([wake.fileno()] if wake is not None else [])
        wait = _waiter(fds)
        wall = self._wall
        side = self.plant_side
        read_plant = side.read
        now = wall()
        self._housekeeping(now)
        spin_yield = getattr(os, "sched_yield", None)
        recv_plant = self.plant.sock.recvfrom_into
        buf = side.data
        on_plant = side.received
        unpolled = 0  # plant datagrams read since the last poll of every socket
        while not self._stop:
            if unpolled and unpolled < PLANT_BURST:
                # The plant was the one ready: its next state is normally queued already (the reply woke simlink,
                # which ran and answered): read it without a poll. Every PLANT_BURST datagrams, and whenever the
                # plant socket is empty, the poll below serves every socket (the GCS links' latency bound).
                try:
                    nbytes, addr = recv_plant(buf)
                except OSError:  # nothing queued (BlockingIOError) or an error: the poll below tells
                    unpolled = 0
                else:
                    unpolled += 1
                    self.plant_early_reads += 1
                    try:
                        on_plant(nbytes, addr)
                    except Exception:  # a bug must not take the vehicle down with it: report, count, go on
                        self.out.internal_error()
                    now = wall()
                    if now >= self._next_housekeeping:
                        self._housekeeping(now)
                    continue
            unpolled = 0
            timeout = self._next_housekeeping - now
            for service in self.paced:  # PARAM_REQUEST_LIST's answer, LOG_ENTRY / LOG_DATA: wall-paced bursts
                if service.streaming:
                    timeout = min(timeout, service.pump(now))
            if self.services.ftp_active:  # an FTP burst, or an open session's idle timeout
                timeout = min(timeout, self.services.ftp_pump(now))
            events = None
            if side.spin_until > now and spin_yield is not None:
                # The plant has been answering within the spin window: poll without sleeping for a moment, its next
                # state normally comes sooner than a blocked process is woken. Bounded; yields the core.
                events = wait(0.0)
                while not events and wall() < side.spin_until:
                    spin_yield()
                    events = wait(0.0)
                side.spin_until = 0.0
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
                    self.out.internal_error()
            now = wall()
            if now >= self._next_housekeeping:
                self._housekeeping(now)

    # ---- GCS links -----------------------------------------------------------------------------------------
    def _read_gcs(self, link: GcsLink) -> None:
        peers = len(link.udp.peers)
        requests = link.read()
        if len(link.udp.peers) != peers:
            self.warn_exposed()  # a new peer: tell it too
        v = self.vehicle
        accepted = v.setpoints.accepted
        name = link.name
        handlers = self.handlers
        for req in requests:
            handler = handlers.get(type(req))
            if isinstance(req, Command) and req.command == failures.MAV_CMD_INJECT_FAILURE:
                self.failures.handle(name, req, wall_s=self._wall())
            elif handler is not None:
                handler(link, req)
            elif isinstance(req, VEHICLE_REQUESTS) and not (isinstance(req, Command) and req.command in SHELL_COMMANDS):
                replies = v.handle(req, link=name, wall_s=self._wall())
                if replies:
                    self.out.emit(replies)
            elif isinstance(req, PeerHeartbeat):
                if req.mav_type == MAV_TYPE_GCS:
                    self.out.emit(v.gcs_heartbeat(wall_s=self._wall()))
            else:  # parameters, telemetry requests, time, signing, FTP
                self.services.handle(link, req)
        side = self.plant_side
        if v.setpoints.accepted != accepted:
            side.streaming_again()  # SIM_OF_WAIT: the script streams again
        if side.held is not None:
            side.release_held()

    # ---- wall-clock housekeeping ---------------------------------------------------------------------------
    def _housekeeping(self, now: float) -> None:
        self._next_housekeeping = now + HOUSEKEEPING_S
        v = self.vehicle
        replies = v.housekeeping(wall_s=now)  # the mission upload's retries; the commander's parameters
        if replies:
            self.out.emit(replies)
        self.failures.poll(now)  # forwarded failures simlink has not answered yet
        signing = self.services.signing
        if signing is not None:
            signing.advance()
        self.plant_side.housekeeping(now)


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
    p.add_argument("--log", metavar="PATH.mcap", help="onboard log (MCAP: /fc/tick, /fc/event); the *.mcap files "
                   "of its directory are served by log download (LOG_REQUEST_LIST)")
    p.add_argument("--quiet", action="store_true", help="only the start line (no status lines, no summary)")
    p.add_argument("--params", metavar="FILE.yaml", help="parameter file (NAME: value, fc.params) loaded at start")
    p.add_argument("--scenario", metavar="FILE.yaml",
                   help="the scenario simlink flies: fc applies its world.faults of fc's units (battery, "
                        "mavlink_signal) at their case times")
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
    sim = args.sim or ("127.0.0.1", ports.PLANT_BASE + n)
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
    try:
        windows = scenario_windows(args.scenario) if args.scenario else ()
    except ConfigError as exc:
        parser.error(f"--scenario: {exc}")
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
        signing_key=key, setup_signing=not args.no_setup_signing, home=home, failure_windows=windows,
    )


def warm_up() -> None:
    """Load the compiled kernels (numba cache; a cold one compiles, announced): what fc's first vehicle loads
    (the zygote loads it through this too)."""
    notice("fc", fx, ck)
    ck.warm_up()
    fx.warm_up()


def main(argv: Sequence[str] | None = None) -> int:
    gc.freeze()  # the modules just imported live as long as the process (the collection before run skips them)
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
    mark("fc:config")
    warm_up()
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
        mark("fc:ready")
        warning = fc.exposure_warning()
        if warning is not None:
            print(f"fc: {warning}", file=sys.stderr, flush=True)
            fc.warn_exposed()  # and a STATUSTEXT (again to each new peer)
        # Everything built so far lives as long as the process: keep it out of the cyclic GC's generations, so
        # a full collection does not walk pymavlink's tables in the middle of a lockstep exchange.
        gc.collect()
        gc.freeze()
        mark("fc:run")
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
