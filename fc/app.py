"""The flight-controller process (``sitl-fc``, ``python -m fc``): the shell around the vehicle core.

The vehicle itself (modes, failsafes, navigator, offboard setpoints, the cascade) is ``fc.vehicle.Vehicle``: no
sockets, no clock. This module is the process: the sockets (plant link, GCS and API links, a signal wake-up
socket), one thread and one poll loop over them, the wall clock, the lockstep cache and argument parsing. The wall
clock is read only for liveness and I/O pacing (plant link lost, HEARTBEAT to peers that are not talking yet,
freshness of a GCS's setpoint stream, STATUSTEXT rate limiting, and a bounded busy-poll of at most ``SPIN_S``
after a reply while the plant answers that fast, as simlink does) and handed to the core where its PX4-like
double-clock loss checks need it; everything the vehicle does runs on the simulated time of the plant's states
(docs/sitl.md):

- a state with a new ``t`` is given to the core (``Vehicle.on_state``) and answered with HIL_ACTUATOR_CONTROLS(t),
  sent before the core's replies, the log, the periodic checks and telemetry so simlink integrates while fc
  finishes; a repeated ``t`` gets the cached reply bytes; an older ``t`` is stale, unless far older (simlink
  restarted: the core disarms, new time base);
- in the steady states (disarmed, a hold, an OFFBOARD position stream; airborne) the exchange kernel
  (``fc.exchange``) takes the state instead, from the datagram to the reply and the log record in one compiled
  call with the very functions the core runs; the shell brings the core up to date (``_fx_sync``) before any
  general work and loads the kernel afresh after it (``_fx_load``), and everything the kernel does not take goes
  the general way;
- SIM_OF_WAIT: armed in OFFBOARD, a state the script's samples do not reach yet is held until they do;
- ``CASE_T0`` (``t_arm`` in ms) goes to the GCS links on arming and at 1 Hz; telemetry in simulated time, per
  link (``fc.mavlink.telemetry`` schedules, ``fc.mavlink.assembly`` builds each message from the core's state),
  only when due; HEARTBEAT at once on arm/mode changes;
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
from functools import partial
from pathlib import Path
from typing import Any, TextIO

from fc import exchange as fx
from fc.commander import (
    AIRBORNE,
    LAND,
    MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES,
    MAV_CMD_REQUEST_MESSAGE,
    MAV_CMD_REQUEST_PROTOCOL_VERSION,
    MAV_CMD_SET_MESSAGE_INTERVAL,
)
from fc.config import ConfigError, FcConfig, load_config
from fc.control import kernel as ck
from fc.control.cascade import Setpoint
from fc.gcs_service import GcsServices
from fc.geo import DEFAULT_HOME, GeoError, parse_home
from fc.log import FcLog
from fc.mavlink.assembly import stream_frames
from fc.mavlink.fastplant import odometry_fields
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
from fc.mavlink.link import RECV_BYTES, Address, parse_hostport, resolve
from fc.mavlink.log_download import LogDownload, LogRequest
from fc.mavlink.plant import REPEAT, RESTART, ZERO_CONTROLS, PlantLink, classify
from fc.mavlink.signing import SigningKeyError, VehicleSigning, key_from_file, key_from_passphrase
from fc.mavlink.telemetry import API_RATES_HZ, GCS_RATES_HZ, Streams, time_boot_ms
from fc.navigator.modes import HoldTask, OffboardTask
from fc.onboard_logs import log_directory
from fc.outputs import STATUS_CHECK_HZ, Outputs, StatusRecords
from fc.params import (
    MAV_CMD_PREFLIGHT_STORAGE,
    ParamError,
    ParamStore,
)
from fc.scheduler import Divider
from fc.vehicle import MAV_TYPE_GCS, Vehicle
from sitl_common import cpus, plantlink, ports
from sitl_common.plantlink import PlantState
from sitl_common.startup import mark, notice

#: Where the GCS and API links bind unless ``--listen`` says otherwise: reachable from this machine only.
LOOPBACK = "127.0.0.1"
#: No state for this long (wall) means the plant link is lost.
LINK_TIMEOUT_S = 1.0
#: HEARTBEAT period (wall) to simlink before its first state / while the link is down, and to the GCS links
#: while the plant link is down (in simulated time otherwise).
WALL_HEARTBEAT_S = 1.0
#: Housekeeping period (wall): liveness checks; also the poll timeout.
HOUSEKEEPING_S = 0.1

#: After a reply, while the plant answers faster than this (wall), wait for its next state without sleeping
#: (SPIN_S); while the plant keeps its next state queued, up to PLANT_BURST plant datagrams are read in a row
#: without a poll (~1.5 us each), then one poll serves every socket: a GCS datagram waits at most this many
#: exchanges.
SPIN_S = 0.0005
PLANT_BURST = 4

CASE_T0_HZ = 1
CASE_T0_NAME = "CASE_T0"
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


class FlightController:
    """The process shell around the vehicle core (``fc.vehicle``): sockets, wall clock, poll loop, lockstep cache.
    ``run`` until ``stop`` (safe from a signal handler); then ``close``."""

    def __init__(self, config: FcConfig, opts: Options, *, err: TextIO = sys.stderr,
                 wall_clock: Callable[[], float] = time.monotonic, params: ParamStore | None = None,
                 fast_path: bool = True) -> None:
        """``fast_path``: take the steady exchanges through the compiled kernel (``fc.exchange``), and build a due
        time's telemetry once for the unsigned links (``assembly.stream_frames``); False: every exchange takes
        the general path and every link's frames are built (the reference the tests hold the fast path to)."""
        self.opts = opts
        self._wall = wall_clock
        self.vehicle = v = Vehicle(config, param_store=params, home=opts.home)
        mark("fc:vehicle")
        self.param_store = v.param_store  # fc.params: every tunable
        sysid = opts.system_id
        self.plant = PlantLink(opts.sim, sysid)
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
        # The lockstep cache: the last state answered and its reply bytes.
        self._last_t: int | None = None
        self._reply = b""
        # Telemetry (per link) and CASE_T0, simulated time; the core's failsafe divider beside them.
        self.streams = {"gcs": Streams(GCS_RATES_HZ), "api": Streams(API_RATES_HZ)}
        self.services = GcsServices(v, self.links, self.streams, self.out, signing=sign,
                                    setup_signing=opts.setup_signing, params_path=opts.params_path,
                                    params_save=opts.params_save, reset_due=self._reset_due,
                                    log_dir=log_directory(opts.log_path))
        self.param_server = self.services.param_server
        self.exposure_warning = self.services.exposure_warning
        self.warn_exposed = self.services.warn_exposed
        # Log download (LOG_REQUEST_*) over the directory of the onboard log.
        self.log_download = LogDownload(directory=log_directory(opts.log_path), active=opts.log_path,
                                        refuse=self.out.refusal,
                                        notify=lambda sev, text: self.out.notify(sev, text, "log_erase"))
        self._case_div = Divider(CASE_T0_HZ)
        # The onboard log's /fc/status records: the snapshot looked at STATUS_CHECK_HZ (simulated time).
        self._status_div = Divider(STATUS_CHECK_HZ)
        self._status_log = StatusRecords()
        self._due_us = 0  # the earliest time anything periodic is due: nothing to check before it
        # Wall-clock liveness.
        self._plant_up = False
        self._ever_up = False
        self._last_state_wall = 0.0
        self._next_wall_hb = 0.0
        self._next_housekeeping = 0.0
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
        self._v_on_state = v.on_state  # the general path: bound once
        # The exchange kernel (fc.exchange): its arrays, whether its fi holds the core's current state (loaded at
        # the next datagram after any general work), and whether it took exchanges the core has not caught up
        # with yet (_fx_sync brings the core, the cascade's dividers, the land detector and the counters there).
        self.fast_path = fast_path and sys.byteorder == "little"  # the kernel writes native floats
        if self.fast_path:
            fx.warm_up()
            mark("fc:verified:exchange")
        b = self._fx = fx.Buffers()
        assert fx.U8_DATA_BYTES == RECV_BYTES
        self._fx_data = b.u8[fx.U8_DATA:fx.U8_DATA + RECV_BYTES]  # every plant datagram is received into this
        self._fx_c = v.cascade.arrays
        self._fx_cascade = v.cascade  # the arrays above are this cascade's
        self._fx_views = [memoryview(b.u8)[fx.U8_OUT:fx.U8_OUT + k] for k in range(fx.OUT_SIZE + 1)]
        self._fx_record = memoryview(b.u8)[fx.U8_LOG:fx.U8_LOG + fx.LOG_RECORD_BYTES]
        self._fx_kernel = fx.exchange
        self._fx_u8, self._fx_fi, self._fx_f64 = b.u8, b.fi, b.f64
        self._may_spin = opts.cpu is None  # pinned to one CPU (--cpu, shared with simlink), no busy-poll
        if self.log is not None:
            b.fi[fx.FI_LOG_CHANNEL] = self.log.tick_channel
        self._fx_ready = False
        self._fx_dirty = False
        self._fx_mode = fx.MODE_OFF
        self._fast_synced = 0  # exchanges the kernel took up to the last _fx_sync (fast_exchanges)
        self._log_packed = self.log.tick_packed if self.log is not None else None
        b.fi[fx.FI_SYSID] = sysid
        b.fi[fx.FI_COMPID] = self.plant.outbox.encoder.component_id

    @property
    def fast_exchanges(self) -> int:
        """Exchanges the kernel took (the rest took the general path)."""
        return self._fast_synced + int(self._fx_fi[fx.FI_COUNT])

    # ---- lifecycle -----------------------------------------------------------------------------------------
    def describe(self) -> str:
        sim = self.opts.sim
        signed = "; MAVLink 2 signing on" if self.services.signing is not None else ""
        return f"fc: plant udp://{sim[0]}:{sim[1]} gcs {self.gcs.udp.describe()} api {self.api.udp.describe()}{signed}"

    def _reset_due(self) -> None:
        self._due_us = 0  # a stream's interval changed: look again at the next state

    def stop(self) -> None:
        self._stop = True

    def close(self) -> None:
        self._fx_leave()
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
        self._fx_leave()
        p = self.plant
        pp = p.parser
        out = {
            "states": p.states, "repeats": p.repeats, "stale": p.stale, "restarts": p.restarts,
            "stale_gps": p.stale_gps, "bad_state": p.bad_state, "foreign": p.foreign,
            "plant_garbage_bytes": pp.garbage_bytes,
            "plant_bad_crc": pp.bad_crc, "plant_truncated": pp.truncated, "plant_unknown_id": pp.unknown_id,
        }
        for link in self.links:
            for key, value in link.counters().items():
                out[f"{link.name}_{key}"] = value
        v = self.vehicle
        out.update({
            "not_for_us": self.gcs.not_for_us + self.api.not_for_us,
            "setpoints": v.setpoints.accepted, "setpoints_refused": v.setpoints.refused,
            "attitude_setpoints_refused": v.setpoint_attitude_refused,
            "setpoint_refusals_suppressed": self.out.refusals_suppressed, "internal_errors": self.out.internal_errors,
            "setup_signing_refused": self.services.setup_signing_refused, "held_states": self.held_states,
            "plant_early_reads": self.plant_early_reads, "fast_exchanges": self.fast_exchanges,
            **self.services.ftp_counters(),
            **self.log_download.counters(),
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
        read_plant = self._read_plant
        now = wall()
        self._housekeeping(now)
        spin_yield = getattr(os, "sched_yield", None)
        recv_plant = self.plant.sock.recvfrom_into
        buf = self._fx_data
        on_plant = self._on_plant_received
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
            if self.param_server.streaming:  # a PARAM_REQUEST_LIST answer goes out in wall-paced bursts
                timeout = min(timeout, self.param_server.pump(now))
            if self.services.ftp_active:  # an FTP burst, or an open session's idle timeout
                timeout = min(timeout, self.services.ftp_pump(now))
            if self.log_download.streaming:  # LOG_ENTRY / LOG_DATA: wall-paced bursts too
                timeout = min(timeout, self.log_download.pump(now))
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
                    self.out.internal_error()
            now = wall()
            if now >= self._next_housekeeping:
                self._housekeeping(now)

    # ---- plant link ----------------------------------------------------------------------------------------
    def _read_plant(self) -> None:
        try:
            nbytes, addr = self.plant.sock.recvfrom_into(self._fx_data)
        except OSError:
            return
        self._on_plant_received(nbytes, addr)

    def _on_plant_received(self, nbytes: int, addr: Address) -> None:
        """A plant-port datagram of ``nbytes`` in ``_fx_data``: the exchange kernel's if it takes it (then what
        the general path does around ``Vehicle.on_state`` for it, here), else the general path's."""
        if addr == self.plant.sim and self.fast_path:
            if not self._fx_ready:
                self._fx_load()
            if self._fx_mode:
                try:
                    ret = self._fx_kernel(self._fx_u8, nbytes, self._fx_c)
                except ArithmeticError:  # the frame conversion divided by zero: the general path counts it
                    ret = -1
                if ret >= 0:
                    self._fx_dirty = True  # (fast_exchanges: the kernel's count, added up at _fx_sync)
                    now = self._last_state_wall = self._wall()  # _state_seen (the link is up, or the kernel is off)
                    self.plant.send(self._fx_views[(ret >> 4) & 0xFF])
                    if ret & 2 and self._log_packed is not None:  # fx.LOGGED: the record, packed for the log's pipe
                        self._log_packed(self._fx_record)
                    if ret & 12:  # fx.LANDED_NOW, fx.DUE
                        self._fx_events(ret)
                    if self._may_spin:  # (pinned, --cpu: _fast_plant stays False, _spin_until 0)
                        self._fast_plant = now - self._replied_wall < SPIN_S
                        now = self._wall()
                        self._spin_until = now + SPIN_S if self._fast_plant else 0.0
                        self._replied_wall = now
                    return
        self._on_plant_datagram(self._fx_data[:nbytes].tobytes(), addr)

    def _fx_events(self, ret: int) -> None:
        """The kernel's exchange ``ret`` said the land detector landed, or periodic work is due."""
        t = ret >> 12
        if ret & fx.LANDED_NOW:
            self.vehicle.failsafe.landed_since = t
        if ret & fx.DUE:
            armed = bool(ret & fx.ARMED)
            fs_next = self.vehicle.fs_div.next_us
            checks = fs_next is None or t >= fs_next
            if not checks and not self._core_read_at(t, armed):
                # Only the schedules of links nothing is sent to are due: they advance, the core is not read.
                self._periodic(t, armed)
                self._fx_fi[fx.FI_DUE] = self._due_us
                return
            mode = self._fx_mode
            self._fx_leave()
            # Telemetry, CASE_T0 and the status records only read the core; the checks (FAILSAFE_HZ) may change
            # what the kernel holds (a mode, a task, arming): then the key and the eligibility tell.
            key = self._fx_key() if checks else None
            self._periodic(t, armed)
            if not checks or (key == self._fx_key() and self._fx_eligible() == mode):
                # Nothing the kernel holds changed: on with it, the next due time set.
                fi = self._fx_fi
                fi[fx.FI_MODE] = mode
                fi[fx.FI_DUE] = self._due_us
                self._fx_ready = True

    def _core_read_at(self, t: int, armed: bool) -> bool:
        """Whether :meth:`_periodic` at ``t`` reads the core, the core's checks aside: CASE_T0, the log's status
        record or a stream due on a link with somewhere to send it."""
        nxt = self._case_div.next_us
        if armed and (nxt is None or t >= nxt):
            return True
        if self.log is not None:
            nxt = self._status_div.next_us
            if nxt is None or t >= nxt:
                return True
        streams = self.streams
        for link in self.links:  # noqa: SIM110 - a loop: no generator at every due time
            if link.udp.dests and t >= streams[link.name].next_us:
                return True
        return False

    def _fx_leave(self) -> None:
        """Before any general work: the core up to date with the exchanges the kernel took, and the kernel's
        state to be loaded afresh at the next datagram."""
        self._fx_ready = False
        self._fx.fi[fx.FI_MODE] = fx.MODE_OFF
        if self._fx_dirty:
            self._fx_sync()

    def _fx_sync(self) -> None:
        """The core, the cascade's dividers, the land detector, the setpoint store, the lockstep cache and the
        counters as the general path would have left them after the exchanges the kernel took."""
        self._fx_dirty = False
        b = self._fx
        fi_arr = b.fi
        fi = self._fx_sync_clock()
        count = fi[fx.FI_COUNT]
        fi_arr[fx.FI_COUNT] = 0
        self._fast_synced += count
        plant = self.plant
        plant.states += count
        plant.parser.frames += 2 * count
        self._last_t = fi[fx.FI_LAST_T]
        self._reply = b.u8[fx.U8_OUT:fx.U8_OUT + fi[fx.FI_REPLY_LEN]].tobytes()
        plant.outbox.encoder.seq = fi[fx.FI_SEQ]
        v = self.vehicle
        mode = self._fx_mode
        if mode < fx.MODE_HOLD:
            return
        c = v.cascade
        v.ticked = fi[fx.FI_TICKED] != 0
        c.pos_div.next_us = fi[fx.FI_POS_NEXT]
        c.att_div.next_us = fi[fx.FI_ATT_NEXT]
        c.obs_div.next_us = fi[fx.FI_OBS_NEXT]
        controls = tuple(c._s[fx.ck.S_CTRL:fx.ck.S_CTRL + 4].tolist())
        c.controls = v.controls = controls  # type: ignore[assignment]
        land = v.land
        land.state = fi[fx.FI_LAND_STATE]
        since = fi[fx.FI_LAND_SINCE]
        land._since_us = None if since < 0 else since
        if mode == fx.MODE_OFFBOARD:
            self._fx_sync_store(fi)
            if fi[fx.FI_SP_SET]:
                fi_arr[fx.FI_SP_SET] = 0
                r = b.f64[fx.FF_SP:fx.FF_SP + 11].tolist()
                v.sp = Setpoint((r[0], r[1], r[2]), (r[3], r[4], r[5]), (r[6], r[7], r[8]), r[9], r[10])

    def _fx_intake(self, requests: list[Any], name: str) -> bool:
        """A datagram of one setpoint (SET_POSITION_TARGET_LOCAL_NED) while the kernel flies the OFFBOARD stream:
        the core's clock and state and the setpoint store brought to where the kernel has them (``_fx_sync``'s
        parts that ``Vehicle.handle`` reads; the rest waits for the next full sync), the request handled as on the
        general path, and if the sample was refused or only joined the end of the store's queue, the kernel's
        slots, newest stamp and queue length updated and on it goes. Anything else (a sample for now, out of
        order, the queue full, a slot the kernel cannot fly) leaves the kernel (``_fx_leave``) to be loaded
        afresh at the next datagram, as after any general work. False: not such a datagram, nothing done."""
        if len(requests) != 1 or type(requests[0]) is not PositionTarget:
            return False
        fi = self._fx_fi
        v = self.vehicle
        store = v.setpoints
        reloaded = False
        if self._fx_dirty:
            reloaded = fi[fx.FI_BASE] != 0  # the store's queue promoted: the slots are loaded from it
            self._fx_sync_store(self._fx_sync_clock())
        pending = store._pending
        queued = len(pending)
        latest = store.latest
        accepted = store.accepted
        replies = v.handle(requests[0], link=name, wall_s=self._wall())
        if replies:
            self.out.emit(replies)
        if store.accepted != accepted:
            newest = store.newest
            if store.latest is not latest or len(pending) != queued + 1 or pending[-1] is not newest:
                self._fx_leave()  # a sample for now, out of order, the queue full
                return True
            fi[fx.FI_NEWEST] = newest.stamp_us
            if queued < fx.NSLOT - 1:
                self._fx_load_slots()  # the sample is one of the slots'
                reloaded = True
            else:
                fi[fx.FI_PENDING] = queued + 1
        if reloaded and not _flyable(store.latest, pending[:fx.NSLOT - 1]):
            self._fx_leave()
        return True

    def _fx_sync_clock(self) -> list[int]:
        """The core's clock and (lazily) its state at the kernel's last exchange; returns ``fi`` as a list."""
        b = self._fx
        fi = b.fi.tolist()
        t = fi[fx.FI_LAST_T]
        self.vehicle.state_from(t, partial(_state_kept, t, b.f64[fx.FF_MEAS:fx.FF_MEAS + 12].tolist(),
                                           b.u8[fx.U8_KEEP:fx.U8_KEEP + fi[fx.FI_KEEP_LEN]].tobytes()))
        return fi

    def _fx_sync_store(self, fi: list[int]) -> None:
        """The setpoint store as the kernel left it (OFFBOARD): the queued samples it promoted (the slots then
        reloaded from the store), its last setpoint time. ``fi``: the kernel's fi as a list."""
        store = self.vehicle.setpoints
        promoted = fi[fx.FI_BASE]
        if promoted:
            pending = store._pending
            for _ in range(promoted):
                store.latest = pending.pop(0)
            # The slots from the new latest on are the store's samples still: moved down, the rest loaded.
            b = self._fx
            keep = fi[fx.FI_NSLOT] - promoted
            o = fx.FI_SLOT
            b.fi[o:o + 3 * keep] = b.fi[o + 3 * promoted:o + 3 * (promoted + keep)]
            o = fx.FF_SLOT
            b.f64[o:o + 11 * keep] = b.f64[o + 11 * promoted:o + 11 * (promoted + keep)]
            self._fx_load_slots(keep)
        last = fi[fx.FI_SP_LAST_T]
        store._last_t = None if last < 0 else last

    def _fx_key(self) -> tuple[Any, ...]:
        """What the kernel's loaded state depends on besides the counters and times it keeps itself."""
        v = self.vehicle
        cmd = v.commander
        c = v.cascade
        store = v.setpoints
        return (cmd.armed, cmd.mode, cmd.offboard, v.navigator.task, v.navigator.fresh, v.sp, v.t_arm,
                c.attitude_override, c.pos_div, c.att_div, c.obs_div, v.land.state, v.land._since_us,
                self.plant.outbox.encoder.seq, self._last_t, self._plant_up, self._held, store.latest,
                len(store._pending), store.newest, store.attitude_active, store._last_t, v.of_wait,
                self._wait_suspended, v.offboard_horizon_us)

    def _fx_eligible(self) -> int:
        """Which exchanges the kernel may take in the core's present state: MODE_DISARMED (disarmed, the first
        disarmed state handled), MODE_HOLD (armed in a hold that was entered and ticked, airborne, no
        attitude target), else MODE_OFF. Whatever else could make an exchange differ is a reason for OFF."""
        v = self.vehicle
        if (self._last_t is None or not self._plant_up or self._held is not None or v.home is None or v.pending
                or v.replies or (v._st is None and v._state_source is None) or v.cascade is not self._fx_cascade
                or self.plant.outbox.encoder.signer is not None):
            return fx.MODE_OFF
        cmd = v.commander
        if not cmd.armed:
            if v.armed or v.t_arm is not None or not v.ticked or v.controls is not ZERO_CONTROLS:
                return fx.MODE_OFF
            return fx.MODE_DISARMED
        if v.t_arm is None or not v.armed:
            return fx.MODE_OFF
        nav = v.navigator
        task = nav.task
        c = v.cascade
        if (nav.fresh or task.events or nav.attitude_override is not None or c.attitude_override is not None
                or not c.started or v.land.state != AIRBORNE or c.pos_div.next_us is None
                or c.att_div.next_us is None or c.obs_div.next_us is None):
            return fx.MODE_OFF
        if not cmd.offboard:
            if type(task) is not HoldTask or task.sp is None or v.sp is not task.sp:
                return fx.MODE_OFF
            return fx.MODE_HOLD
        # OFFBOARD on a position stream (SetpointStore.setpoint_at's common case), no attitude target
        store = v.setpoints
        if (type(task) is not OffboardTask or task.hold is None or store.attitude_active or store.latest is None
                or (v.of_wait and not self._wait_suspended and store.newest is None)):
            return fx.MODE_OFF
        return fx.MODE_OFFBOARD if _flyable(store.latest, store._pending[:fx.NSLOT - 1]) else fx.MODE_OFF

    def _fx_load(self) -> None:
        """The kernel's fi / ff from the core's present state (at the first datagram after general work)."""
        self._fx_ready = True
        mode = self._fx_mode = self._fx_eligible()
        b = self._fx
        fi, ff = b.fi, b.f64
        fi[fx.FI_MODE] = mode
        if mode == fx.MODE_OFF:
            return
        v = self.vehicle
        fi[fx.FI_LAST_T] = self._last_t
        fi[fx.FI_DUE] = self._due_us
        fi[fx.FI_SEQ] = self.plant.outbox.encoder.seq
        fi[fx.FI_COUNT] = 0
        sp = v.sp
        ff[fx.FF_SP:fx.FF_SP + 11] = (*sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps)
        if mode < fx.MODE_HOLD:
            return
        c = v.cascade
        t_arm = v.t_arm
        assert t_arm is not None
        fi[fx.FI_T_ARM] = t_arm
        fi[fx.FI_POS_NEXT] = c.pos_div.next_us
        fi[fx.FI_ATT_NEXT] = c.att_div.next_us
        fi[fx.FI_OBS_NEXT] = c.obs_div.next_us
        fi[fx.FI_POS_PERIOD] = c.pos_div.period_us
        fi[fx.FI_ATT_PERIOD] = c.att_div.period_us
        fi[fx.FI_OBS_PERIOD] = c.obs_div.period_us
        land = v.land
        fi[fx.FI_LAND_STATE] = land.state
        fi[fx.FI_LAND_SINCE] = -1 if land._since_us is None else land._since_us
        fi[fx.FI_DESCENDING] = v.commander.mode == LAND or v.navigator.task.descending
        ff[fx.FF_HOVER] = v._g
        ff[fx.FF_LOW_THRUST] = land.low_thrust
        ff[fx.FF_MAX_VZ] = land.max_vz
        ff[fx.FF_MAX_VXY] = land.max_vxy
        ff[fx.FF_CONTACT_S] = land.contact_s
        ff[fx.FF_LANDED_S] = land.landed_s
        if mode == fx.MODE_OFFBOARD:
            store = v.setpoints
            task = v.navigator.task
            assert isinstance(task, OffboardTask) and task.hold is not None
            ff[fx.FF_HOLD_YAW] = task.hold.yaw_rad
            fi[fx.FI_OF_WAIT] = v.of_wait and not self._wait_suspended
            fi[fx.FI_NEWEST] = store.newest.stamp_us if store.newest is not None else 0
            fi[fx.FI_HORIZON] = v.offboard_horizon_us
            fi[fx.FI_SP_LAST_T] = -1 if store._last_t is None else store._last_t
            fi[fx.FI_SP_SET] = 0
            self._fx_load_slots()

    def _fx_load_slots(self, first: int = 0) -> None:
        """The store's latest sample and the first queued ones into the kernel's slots, from slot ``first`` on
        (the ones before it hold their samples already)."""
        store = self.vehicle.setpoints
        b = self._fx
        fi, ff = b.fi, b.f64
        pending = store._pending
        samples = (store.latest, *pending[:fx.NSLOT - 1])
        fi[fx.FI_NSLOT] = len(samples)
        fi[fx.FI_PENDING] = len(pending)
        fi[fx.FI_BASE] = 0
        for k in range(first, len(samples)):
            sample = samples[k]
            assert sample is not None
            yaw = sample.yaw
            fi[fx.FI_SLOT + 3 * k:fx.FI_SLOT + 3 * k + 3] = (
                sample.stamp_us, sample.received_us,
                (fx.SLOT_HAS_YAW if yaw is not None else 0) | (fx.SLOT_FULL if sample.full else 0))
            ff[fx.FF_SLOT + 11 * k:fx.FF_SLOT + 11 * k + 11] = (
                *sample.pos, *sample.vel, *sample.acc, 0.0 if yaw is None else yaw, sample.yaw_rate or 0.0)

    def _on_plant_datagram(self, data: bytes, addr: Address) -> None:
        self._fx_leave()
        plant = self.plant
        if addr != plant.sim:
            plant.foreign += 1
            if not self._warned_foreign:
                self._warned_foreign = True
                self.out.say(f"fc: ignoring plant-port datagrams from {addr[0]}:{addr[1]} "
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
                gps = plantlink.decode_gps(frame)
                last_gps = self.vehicle.gps
                if last_gps is None or gps.time_usec > last_gps.time_usec:
                    self.vehicle.gps = gps
                else:  # a duplicated or reordered datagram's fix: older than the one reported
                    plant.stale_gps += 1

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
        v = self.vehicle
        if v.of_wait and v.t_arm is not None and not self._wait_suspended and v.stream_behind(t):
            # SIM_OF_WAIT: the script's samples do not reach t yet; answer when they do (or when it is done),
            # unless it has been silent for COM_OF_LOSS_T of wall time (then the failsafes take over as usual).
            self._state_seen()
            now = self._wall()
            if self._held is None:
                self._held_since = now
                self.held_states += 1
            if now - self._held_since < v.params["COM_OF_LOSS_T"]:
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
        odo = frame.fields
        controls = self._v_on_state(t, st, odo)  # the core: the cascade at t (zero controls disarmed)
        armed = v.armed
        reply = plant.controls(t, controls, armed, rotors=v.cascade.rotors)
        self._reply = reply
        self._last_t = t
        plant.send(reply)
        self._after_tick(t, st, odo, armed)
        now = self._wall()
        self._spin_until = now + SPIN_S if self._fast_plant else 0.0
        self._replied_wall = now

    def _release_held(self) -> None:
        """Answer the held state if nothing holds it any more (a sample arrived, SIM_OF_WAIT 0, a mode change)."""
        frame = self._held
        v = self.vehicle
        if frame is not None and not (v.of_wait and v.stream_behind(frame.fields.time_usec)):
            self._held = None
            self._on_state(frame)

    def _state_seen(self) -> None:
        now = self._last_state_wall = self._wall()
        # Pinned to one CPU (--cpu, shared with simlink in sitl up), a busy-poll would only keep simlink off it.
        self._fast_plant = now - self._replied_wall < SPIN_S and self.opts.cpu is None
        if not self._plant_up:
            self._plant_up = True
            v = self.vehicle
            v.plant_link(True, first=not self._ever_up)  # restored while armed: the core lands the vehicle
            self._ever_up = True
            self.out.emit(v.take_replies())

    def _restart(self, t: int) -> None:
        """simlink restarted (its time went far back): a new time base, here and in the core (which disarms)."""
        self.plant.restarts += 1
        last = self._last_t
        self._last_t = None
        self._reply = b""
        self._case_div.reset()
        self._status_div.reset()
        for streams in self.streams.values():
            streams.reset()
        self._due_us = 0
        v = self.vehicle
        v.restart(t, last)
        self.out.emit(v.take_replies())

    def _after_tick(self, t: int, st: PlantState, odo: Any, armed: bool) -> None:
        """What can wait until the reply is on its way: the core's replies, log, pending mode changes, checks,
        telemetry."""
        v = self.vehicle
        if v.replies:
            self.out.emit(v.take_replies())
        if armed and v.t_arm == t:  # the arm tick: CASE_T0 at once
            self._case_div.reset()
            self._due_us = 0
        log = self.log
        if log is not None and v.ticked:
            self._log_tick(log, t, st, armed)
        if v.pending:
            v.apply_pending()
            self.out.emit(v.take_replies())
        if t >= self._due_us:
            self._periodic(t, armed)

    def _periodic(self, t: int, armed: bool) -> None:
        """The periodic part of an exchange, when something is due (``_due_us``): CASE_T0, the core's checks,
        telemetry, the log's status record."""
        v = self.vehicle
        log = self.log
        if armed and self._case_div.due(t):
            self._send_case_t0()
        if v.fs_div.due(t):
            v.checks(t, wall_s=self._wall())
            if v.replies:
                self.out.emit(v.take_replies())
        # The earliest next due time of the simulated-time dividers (CASE_T0 only armed), the links' streams and the
        # status records (None: due at once); plain comparisons, as this runs at every due time.
        due_us = v.fs_div.next_us or 0
        if armed:
            nxt = self._case_div.next_us or 0
            if nxt < due_us:
                due_us = nxt
        links = self.links
        status = None  # one snapshot for every due stream of every link, and for the log's status record
        shared = {} if self.fast_path else None  # the frames of one link re-sequenced for the next (assembly)
        for link in links:
            streams = self.streams[link.name]
            due = streams.due(t)
            if due and link.udp.dests:
                if status is None:
                    status = v.status()
                link.send(stream_frames(status, link, due, links=links, shared=shared))
            if streams.next_us < due_us:
                due_us = streams.next_us
        if log is not None:
            if self._status_div.due(t):
                self._status_log.offer(log, status if status is not None else v.status())
            nxt = self._status_div.next_us or 0
            if nxt < due_us:
                due_us = nxt
        self._due_us = due_us

    def _log_tick(self, log: FcLog, t: int, st: PlantState, armed: bool) -> None:
        v = self.vehicle
        c = v.cascade
        if armed:  # the cascade ran this tick: its arrays hold the measurement, setpoint, controls and observers
            log.tick_record(t, t - (v.t_arm or 0), c.tick_record())
            return
        sp = v.sp
        log.tick((
            t, -1, 0, *st.pos, *st.vel, *st.att, *st.euler_rates,
            *sp.pos, *sp.vel, *sp.acc, sp.yaw_rad, sp.yaw_rate_radps, *ZERO_CONTROLS, *ZERO_CONTROLS,
            *c.observer_states,
        ))

    def _send_case_t0(self) -> None:
        v = self.vehicle
        t_arm = v.t_arm
        if t_arm is None:
            return
        for link in self.links:
            link.send(link.outbox.named_value_int(time_boot_ms(v.t_now), CASE_T0_NAME, t_arm // 1000))

    # ---- GCS links -----------------------------------------------------------------------------------------
    def _read_gcs(self, link: GcsLink) -> None:
        # The link's own parse first (it reads nothing of the core): a datagram of setpoints while the kernel
        # flies the stream is taken without leaving it (_fx_intake); anything else the general way.
        peers = len(link.udp.peers)
        requests = link.read()
        if (self._fx_mode == fx.MODE_OFFBOARD and self._fx_ready and len(link.udp.peers) == peers
                and not self._wait_suspended and self._fx_intake(requests, link.name)):
            return
        self._fx_leave()
        if len(link.udp.peers) != peers:
            self.warn_exposed()  # a new peer: tell it too
        v = self.vehicle
        accepted = v.setpoints.accepted
        name = link.name
        for req in requests:
            if isinstance(req, VEHICLE_REQUESTS) and not (isinstance(req, Command) and req.command in SHELL_COMMANDS):
                replies = v.handle(req, link=name, wall_s=self._wall())
                if replies:
                    self.out.emit(replies)
            elif isinstance(req, PeerHeartbeat):
                if req.mav_type == MAV_TYPE_GCS:
                    self.out.emit(v.gcs_heartbeat(wall_s=self._wall()))
            elif isinstance(req, LogRequest):
                self.log_download.handle(link, req)
            else:  # parameters, telemetry requests, time, signing, FTP
                self.services.handle(link, req)
        if v.setpoints.accepted != accepted:
            self._wait_suspended = False  # SIM_OF_WAIT: the script streams again
        if self._held is not None:
            self._release_held()

    # ---- wall-clock housekeeping ---------------------------------------------------------------------------
    def _housekeeping(self, now: float) -> None:
        self._fx_leave()
        self._next_housekeeping = now + HOUSEKEEPING_S
        v = self.vehicle
        replies = v.housekeeping(wall_s=now)  # the mission upload's retries; the commander's parameters
        if replies:
            self.out.emit(replies)
        signing = self.services.signing
        if signing is not None:
            signing.advance()
        if self._held is not None and now - self._held_since >= v.params["COM_OF_LOSS_T"]:
            frame, self._held = self._held, None
            self._wait_suspended = True  # the script has been silent too long: stop waiting until it streams again
            self._on_state(frame)
        if self._plant_up and now - self._last_state_wall > LINK_TIMEOUT_S:
            self._plant_up = False
            v.plant_link(False)
            self.out.emit(v.take_replies())
        if not self._plant_up and now >= self._next_wall_hb:
            self._next_wall_hb = now + WALL_HEARTBEAT_S
            cmd = v.commander
            self.plant.send_heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode,
                                      system_status=cmd.system_status)
            self.out.wall_status()


def _flyable(latest: Any, queued: list[Any]) -> bool:
    """The kernel's slots may hold these samples (the store's latest and its first queued ones): positions on every
    axis, no integrated yaw (a velocity or acceleration axis, an integrated yaw: the general path)."""
    for sample in (latest, *queued):
        p = sample.pos
        if p[0] != p[0] or p[1] != p[1] or p[2] != p[2] or (sample.yaw is None and sample.yaw_rate is not None):
            return False
    return True


def _state_kept(t: int, meas: list[float], data: bytes) -> tuple[PlantState, Any]:
    """(st, odo) of a datagram the exchange kernel took: its measurement (the kernel's, from the same
    ``frames.paper_state_from_ned``) and its ODOMETRY fields (the datagram was checked)."""
    m = meas
    st = tuple.__new__(PlantState, (t, (m[0], m[1], m[2]), (m[3], m[4], m[5]), (m[6], m[7], m[8]),
                                     (m[9], m[10], m[11])))
    return st, odometry_fields(data)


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
    notice("fc", fx, ck)
    mark("fc:config")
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
