"""``sitl-sim`` / ``python -m simlink``: the plant simulator process, serving the lockstep plant link over UDP.

The contract is docs/sitl.md; the message contract ``sitl_common.plantlink``. In short: bind
``127.0.0.1:4560+N``, print ``simlink: listening on udp://HOST:PORT``, wait for any MAVLink frame from the flight
controller (fc sends HEARTBEAT to the plant port at start), then exchange: send ``HIL_SENSOR + ODOMETRY`` at
simulated time t (starting at 0), wait for ``HIL_ACTUATOR_CONTROLS`` with ``time_usec == t``, integrate one
exchange period (``physics.rate_hz / link.exchange_hz`` RK4 steps with the controls held), t += period, pace,
send again. The vehicle is held at the scenario's initial state until the first controls with the armed flag;
the step they answer is case time 0. Run until SIGINT/SIGTERM (or ``--duration`` simulated seconds); the MCAP
log (``--log``; log time = simulated time, ``t_us * 1000`` ns) is finished on the way out and one line of
counters goes to stderr. Exit codes: 0 normal or signalled, 2 bad arguments or configuration (the message names
key, value and range), 1 cannot bind / open.

Waiting: every wait is a select() with a timeout (resend timer, pacing deadline, 1 s while no peer) on
the socket and a wake-up socket, so a signal wakes it at once (``signal.set_wakeup_fd``). Faster than real time,
right after sending a state the loop busy-polls (yielding the core) for up to ``link.spin_us`` before blocking,
because a reply normally comes far sooner than a blocked process is woken; a missing peer therefore costs no CPU
beyond that bounded window. The reply is received into the preallocated buffer the hot path's step reads
(``recv_into`` on the peer's connected socket, ``simlink.link.peer_socket``).

Identity: frames are sent as system ``1 + instance`` (the vehicle whose sensors the plant simulates; override
with ``--system-id``), component 200 (``MAV_COMP_ID_IMU``, as PX4's Gazebo bridge sends HIL_SENSOR).
"""

from __future__ import annotations

import argparse
import gc
import math
import signal
import socket
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any, TextIO

from mavlean import Encoder, Parser
from simlink.config import Scenario, SimConfig, load_config, load_scenario
from simlink.disturbance import Disturbance
from simlink.link import fastlink, hotpath
from simlink.link.events import Events, counters, counters_line
from simlink.link.fault_commands import FaultCommands
from simlink.link.general import GeneralPath
from simlink.link.gps import GpsLink
from simlink.link.hotpath import DONE, GPS_DUE, LANDED_CHANGED, LENGTH, LOG_FULL
from simlink.link.lockstep import Lockstep, Pacer, Reply, Timeout, field
from simlink.link.peer_socket import PeerSocket
from simlink.link.poller import Poller
from simlink.world import kernel as wk
from simlink.world import step as world_step
from simlink.world.pipeline import World
from sitl_common import cpus, failures, plantlink, ports
from sitl_common.config import ConfigError
from sitl_common.logwriter import AsyncMcapLog
from sitl_common.startup import mark, notice

BASE_PORT = ports.PLANT_BASE
MAV_COMP_ID_IMU = 200
_IDLE_WAIT_S = 1.0
#: After a reply was not queued yet when simlink looked, this many exchanges wait for it first before looking again.
EARLY_PROBE = 32
#: The peer's datagrams (on their own socket, ``simlink.link.peer_socket``) read before the bound socket is read
#: too, whether or not the poll woke for it: a peer that always answers at once never leaves its socket empty, and
#: the other senders' datagrams would wait unread (and overflow unseen) while it flies.
BOUND_EVERY = 64
_monotonic = time.monotonic

class LinkServer:
    """The plant process's loop: one world (``simlink.world.pipeline.World``) behind one UDP socket. ``run()``
    returns when stopped. The link's state lives in one record (``simlink.link.hotpath.LINK``): ``lockstep`` and
    ``seq`` are views of it, ``hot`` the compiled exchange over it, ``general`` the path for what ``hot`` declines."""

    seq = field("seq")  # the next state datagram's first frame sequence number

    def __init__(self, *, config: SimConfig, scenario: Scenario, sock: socket.socket, speed: float = 0.0,
                 system_id: int = 1, component_id: int = MAV_COMP_ID_IMU, log: AsyncMcapLog | None = None,
                 duration_s: float | None = None, quiet: bool = False, err: TextIO | None = None,
                 busy_poll: bool = True) -> None:
        link = config.link
        self.period_us = 1_000_000 // link.exchange_hz
        self.sim = World(params=config.vehicle, world=scenario.world, initial_state=scenario.initial_state,
                         disturbance=Disturbance(scenario.disturbance), physics_hz=config.physics.rate_hz,
                         exchange_hz=link.exchange_hz, ground=scenario.ground,
                         reserve_bytes=hotpath.ARENA_LINK_BYTES)
        self.events = events = Events(log=log, quiet=quiet, err=sys.stderr if err is None else err)
        # The exchange as one compiled call, which owns the link's state and buffers.
        self.hot = events.hot = hotpath.HotPath(world=self.sim, period_us=self.period_us, system_id=system_id,
                                                component_id=component_id, log_channel=events.state_channel,
                                                log_cap=events.log_cap)
        self._r = r = self.hot.r
        self._arena = self.hot.arena  # the link's record and buffers, the World's arrays: what the step takes
        self.lockstep = Lockstep(period_us=self.period_us, resend_timeout_s=link.resend_timeout_ms * 1e-3,
                                 resend_backoff_max_s=link.resend_backoff_max_s, peer_timeout_s=link.peer_timeout_s,
                                 resend_timeout_min_s=link.resend_timeout_min_ms * 1e-3, record=self.hot.state)
        self.pacer = Pacer(speed, max_lag_s=link.pace_max_lag_s)
        # Busy-poll for replies only when running faster than real time: at real time or slower the wake-up
        # latency of a blocking wait does not matter and the core is better left idle. Never when sharing one CPU
        # with fc (busy_poll=False, --cpu): the poll would only keep fc off it.
        self.spin_s = link.spin_us * 1e-6 if busy_poll and (speed == 0.0 or speed > 1.0) else 0.0
        self.sock = sock
        sock.setblocking(False)
        self.encoder = Encoder(system_id, component_id)
        self.parser = Parser(hot_ids=(plantlink.ID_CONTROLS, failures.ID_COMMAND_LONG))
        self.general = GeneralPath(world=self.sim, hot=self.hot, parser=self.parser, events=events)
        self.general.on_command = FaultCommands(world=self.sim, encoder=self.encoder, record=self._r, send=self._send,
                                                event=self._event)
        r["duration_us"] = hotpath.NEVER_US if duration_s is None else round(duration_s * 1e6)
        r["paced"] = self.pacer.speed > 0.0
        # The lockstep's deadline as the loop knows it, and whether the step already started the next state's wait.
        self._deadline_s = math.inf
        self._sent_by_step = False
        self.peer: Any = None
        self.landed = self.sim.landed
        self.stopping = False
        self._out_view = memoryview(self.hot.out)  # slicing a memoryview is cheaper than an ndarray
        self._poller = Poller(sock)
        #: The peer's datagrams once it is known (the rest, and the peer's before, queue on ``sock``).
        self.peer_socket = PeerSocket(sock, record=r)
        #: What is sent (and resent) for the current state: a view of the datagram buffer of ``_state_length``
        #: bytes (-1: other bytes, a GPS fix appended, or not yet an exchange's).
        self.state_bytes: bytes | memoryview = self._out_view[:self.general.encode(0)]
        self._state_length = -1
        # The world's GPS receiver (None without one): a HIL_GPS fix rides in the datagram when one is due.
        self.gps = GpsLink.for_scenario(scenario, encoder=self.encoder, exchange_hz=link.exchange_hz, log=log,
                                        faults=self.sim.faults)
        if self.gps is not None:
            r["gps_due_us"] = self.gps.next_us

    # --- control from outside (signal handlers) ---------------------------------------------------------------

    @property
    def wakeup_fd(self) -> int:
        """A non-blocking fd for ``signal.set_wakeup_fd``: a signal wakes the loop at once."""
        return self._poller.wakeup_fd

    def stop(self) -> None:
        """Ask the loop to finish (safe from a signal handler)."""
        self.stopping = True

    # --- the loop ------------------------------------------------------------------------------------------

    def run(self) -> None:
        """Wait for the flight controller, then serve exchanges until ``stop()`` (or ``--duration``)."""
        try:
            if self._wait_for_peer():
                self._serve()
                self.peer_socket.drain(memoryview(self.hot.rx), self.on_datagram, False)  # before the exit line
        finally:
            self.events.flush()

    def close(self) -> None:
        """Release the wake-up socket pair (after the signal wake-up fd has been restored)."""
        self._poller.close()
        self.peer_socket.close()

    def _wait_for_peer(self) -> bool:
        """Block until any datagram with a valid MAVLink frame arrives; remember its sender."""
        rx = memoryview(self.hot.rx)
        while not self.stopping:
            if not self._poller.wait(time.monotonic(), _IDLE_WAIT_S, 0.0):
                continue
            got = self.peer_socket.read_bound(rx)
            if got is None:
                continue
            nbytes, addr = got
            if self.general.frames(rx[:nbytes].tobytes()) is not None:  # (else counted in bad_datagrams)
                self.peer = addr
                self.peer_socket.connect(addr)
                self._poller.watch(self.peer_socket.sock)
                self.lockstep.heard(time.monotonic())
                self._event("peer", f"flight controller at {_fmt_addr(addr)}")
                return True
        return False

    def _serve(self) -> None:
        ls, pacer, wait_for, spin_s, monotonic = self.lockstep, self.pacer, self._poller.wait, self.spin_s, _monotonic
        recv_peer = self.peer_socket.sock.recv_into  # the peer's datagrams, without their sender's address
        drain = self.peer_socket.drain  # the other senders' datagrams, each with its sender
        rx = memoryview(self.hot.rx)  # a memoryview hands recv_into its buffer cheaper than the ndarray does
        r = self._r
        # The state goes out on the peer's connected socket where there is one: sendto parses its address each time.
        send = self.peer_socket.sock.send if self.peer_socket.connected else self._send
        on_datagram = self.on_datagram
        paced = pacer.speed > 0.0  # else Pacer.wait_s is always 0
        pending_send = True
        fair = BOUND_EVERY  # peer datagrams until the bound socket is read whether or not the poll woke for it
        early = 1  # > 0: try to read the reply before waiting for it (see below)
        while not self.stopping:
            now = monotonic()
            spin = 0.0
            if pending_send:
                wait = pacer.wait_s(ls.t_us, now) if paced else 0.0
                if wait <= 0.0:
                    try:
                        send(self.state_bytes)
                    except ConnectionRefusedError:  # an earlier datagram's ICMP, reported on the connected socket
                        self._send(self.state_bytes)  # (which then sent nothing): the bound socket sends it regardless
                    except OSError:
                        r["send_errors"] += 1  # a lost packet as far as lockstep is concerned: the resend timer
                    pending_send = False
                    if self._sent_by_step:
                        self._sent_by_step = False
                    else:
                        self._deadline_s = ls.sent_state(now)
                    wait = self._deadline_s - now
                    if wait <= 0.0:  # the step started the wait before this send and it is over: resend
                        continue
                    spin = spin_s
                elif wait <= spin_s:
                    spin = wait  # a short pacing wait: poll it out rather than oversleep in a blocking wait
            else:
                wait = self._deadline_s - now
                if wait <= 0.0:
                    self._on_timeout(now)
                    self._deadline_s = ls.deadline
                    continue
            read_early = 0  # 1: the reply was read before waiting for it
            if not pending_send and early <= 0:
                early += 1
            elif not pending_send:
                # Awaiting the reply: if fc ran as soon as the state woke it (it does when the kernel lets the
                # woken process preempt the sender), its answer is queued already; read it without a wait (a
                # signal's stop flag is checked above, the wake-up socket is drained by the next wait). After a
                # miss the loop waits first for EARLY_PROBE exchanges, then tries again.
                try:
                    nbytes = recv_peer(rx)
                    read_early = 1
                except (BlockingIOError, InterruptedError):
                    early = -EARLY_PROBE
                except ConnectionRefusedError:
                    continue  # an ICMP for a state sent (the peer's port closed): as a lost reply
                except OSError:
                    r["recv_errors"] += 1
                    continue
            if not read_early:
                if not wait_for(now, wait, spin):
                    continue
                try:
                    nbytes = recv_peer(rx)
                except (BlockingIOError, InterruptedError):
                    pending_send = drain(rx, on_datagram, pending_send)  # not the peer's socket that is readable
                    continue
                except ConnectionRefusedError:
                    continue
                except OSError:
                    r["recv_errors"] += 1
                    continue
            pending_send = on_datagram(nbytes, self.peer, pending_send, read_early)
            fair -= 1
            if not fair:
                fair, pending_send = BOUND_EVERY, drain(rx, on_datagram, pending_send)

    def on_datagram(self, nbytes: int, addr: Any, pending_send: bool, early: int = 0) -> bool:
        """The datagram in ``hot.rx[:nbytes]`` (``early``: 1 if read before waiting for it); returns the new
        ``pending_send`` (True: a reply was accepted, the next state is to be sent). A datagram from the peer goes
        to the compiled exchange (``hot``); what it declines, and anything from another address, to the general
        path (``on_general``)."""
        if addr == self.peer:
            code, deadline = hotpath.step(self._arena, nbytes, _monotonic(), early)
            if code >= 0:
                self._deadline_s = deadline
                self._sent_by_step = deadline == deadline
                if code != self._state_length:
                    self._after_exchange(code, self._r["t_us"] - self.period_us)
                return True
        if early:
            self._r["early_reads"] += 1
        pending_send = self.on_general(self.hot.rx[:nbytes].tobytes(), addr, pending_send)
        self._deadline_s = self.lockstep.deadline
        self._sent_by_step = False
        return pending_send

    def on_general(self, data: bytes, addr: Any, pending_send: bool) -> bool:
        """One datagram from the link, the general way: its frames (``general``), the peer lock, the lockstep's
        classification of each reply, ``exchange`` for an accepted one."""
        frames = self.general.frames(data)
        if frames is None:
            return pending_send
        ls = self.lockstep
        now = time.monotonic()
        if addr != self.peer:
            if not ls.peer_silent(now):  # one flight controller at a time: a stranger changes nothing
                self._r["foreign"] += 1
                return pending_send
            self._switch_peer(addr, resend=not pending_send)
        ls.heard(now)
        for t_us, controls, armed in self.general.controls(frames):
            reply = ls.on_controls(t_us, now)
            if reply is Reply.ACCEPT or reply is Reply.ACCEPT_RECOVERED:
                if reply is Reply.ACCEPT_RECOVERED:
                    self._event("peer back", "flight controller back")
                self.exchange(t_us, controls, armed)
                pending_send = True
        backlog = self.peer_socket.backlog  # after a peer switch: what the peer's socket had queued
        while backlog:
            pending_send = self.on_general(*backlog.pop(0), pending_send)
        return pending_send

    def exchange(self, t_us: int, controls: tuple[float, float, float, float], armed: bool) -> None:
        """Controls for state ``t_us`` accepted (the lockstep advanced): the general path's exchange (which releases
        the World with the first armed controls: an event), then its rare events (``_after_exchange``)."""
        if armed and not self.sim.released:
            self._event("released", "vehicle released: case time 0", t_us=t_us)
        self._after_exchange(self.general.exchange(t_us, controls, armed), t_us)

    def _after_exchange(self, code: int, t_us: int) -> None:
        """The rare events of an exchange accepted for state ``t_us`` (``code``: the compiled step's, or the general
        path's in the same form): the log area to the writer, the landed event, the state bytes (0: out of
        float32 range, raised as the reference encoding raises), the GPS fix, the duration."""
        if code & LOG_FULL:
            self.events.flush()
        if code & LANDED_CHANGED:
            landed = self.landed = self.sim.landed
            self._event("landed" if landed else "lift-off", "landed" if landed else "lifted off")
        n = code & LENGTH
        if not n:
            raise OverflowError(fastlink.OVERFLOW)
        self.state_bytes = self._out_view[:n]
        self._state_length = n
        if code & GPS_DUE:  # the GPS divider: one fix every 1 / gps.rate_hz s of simulated time
            self.events.flush()  # the fix's record goes after the records before it
            self.state_bytes = self.gps.append(self.state_bytes, t_us + self.period_us,  # type: ignore[union-attr]
                                               world=self.sim, record=self._r)
            self._state_length = -1
        if code & DONE:
            self.stopping = True

    # --- rare paths ----------------------------------------------------------------------------------------

    def _on_timeout(self, now: float) -> None:
        action = self.lockstep.on_timeout(now)
        if action & Timeout.PEER_LOST:
            self._event("peer lost", f"flight controller not responding for {self.lockstep.waiting_for(now):.1f} s")
        if action & Timeout.RESEND:
            self._send(self.state_bytes)

    def _switch_peer(self, addr: Any, *, resend: bool) -> None:
        old = self.peer
        self.peer = addr
        self.peer_socket.connect(addr)
        self._r["peer_changes"] += 1
        self._event("peer changed", f"flight controller moved from {_fmt_addr(old)} to {_fmt_addr(addr)}")
        if resend:
            # The new fc is waiting for state: give it the current one now, and restart the resend timer.
            self._send(self.state_bytes)
            self.lockstep.sent_state(time.monotonic())

    def _send(self, data: bytes | memoryview) -> None:
        try:
            self.sock.sendto(data, self.peer)
        except OSError:
            self._r["send_errors"] += 1  # a lost packet as far as lockstep is concerned: the resend timer covers it

    def _event(self, event: str, text: str, *, t_us: int | None = None) -> None:
        self.events.event(event, text, t_us=self.lockstep.t_us if t_us is None else t_us, case_t_us=self.sim.t_us)

    def counters(self) -> dict[str, int]:
        """Everything counted so far (the exit line prints these: ``simlink.link.events.counters``)."""
        return counters(lockstep=self.lockstep, parser=self.parser, record=self._r, case_t_us=self.sim.t_us)


def _fmt_addr(addr: Any) -> str:
    if addr is None:
        return "(none)"
    host, port = addr[0], addr[1]
    return f"[{host}]:{port}" if ":" in host else f"{host}:{port}"


# --- command line --------------------------------------------------------------------------------------------


def parse_speed(text: str) -> float:
    """``max`` or ``0`` -> 0.0 (as fast as possible); a positive number -> that factor (1 = real time)."""
    if text.strip().lower() == "max":
        return 0.0
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--speed = {text!r}: expected max, 0 or a positive number") from None
    if not (value >= 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"--speed = {text!r}: must be max, 0 or a positive finite number")
    return value


def parse_bind(text: str) -> tuple[str, int]:
    """``HOST:PORT`` (``[v6addr]:PORT`` for IPv6) -> (host, port); port 0 asks the OS for a free one."""
    host, sep, port = text.rpartition(":")
    if not sep or not host:
        raise argparse.ArgumentTypeError(f"--bind = {text!r}: expected HOST:PORT, e.g. 127.0.0.1:4560")
    host = host[1:-1] if host.startswith("[") and host.endswith("]") else host
    try:
        number = int(port)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--bind = {text!r}: port {port!r} is not an integer") from None
    if not 0 <= number <= 65535:
        raise argparse.ArgumentTypeError(f"--bind = {text!r}: port must be in 0..65535")
    return host, number


def _int_in(low: int, high: int) -> Callable[[str], int]:
    """An argparse type: an integer in ``low..high``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
        if not low <= value <= high:
            raise argparse.ArgumentTypeError(f"{value} must be in {low}..{high}")
        return value

    return parse


_u8 = _int_in(0, 255)
_instance = _int_in(0, 254)


def _cpu(text: str) -> int:
    if not cpus.available():
        raise argparse.ArgumentTypeError("this OS does not let a process choose its CPUs")
    allowed = sorted(cpus.allowed())
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not an integer") from None
    if value not in allowed:
        raise argparse.ArgumentTypeError(f"{value} is not a CPU this process may use (allowed: {allowed})")
    return value


def _positive(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not (value > 0 and math.isfinite(value)):
        raise argparse.ArgumentTypeError(f"{value} must be a positive finite number")
    return value


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="sitl-sim",
        description="The quadrotor plant simulator: serves the lockstep HIL link (docs/sitl.md) over UDP.",
    )
    p.add_argument("--config", metavar="FILE", help="plant YAML over simlink/defaults.yaml")
    p.add_argument("--scenario", metavar="FILE",
                   help="scenario YAML: initial_position_m [x,y,z] (ENU), initial_yaw_deg, disturbance [...], ground")
    p.add_argument("--world", metavar="NAME|FILE", default=None,
                   help="the world under the scenario: a named world (simlink/worlds: ideal, mocap, rtk, realistic) "
                        "or a world YAML; the scenario's own world: keys lay over it (default: ideal)")
    p.add_argument("--home", metavar="LAT,LON,ALT", default=None,
                   help="geodetic origin of the local frame (deg, deg, m AMSL), where GPS fixes are placed; must "
                        "match fc's --home (default: the scenario's home, 47.397742,8.545594,488)")
    p.add_argument("--instance", type=_instance, default=0, metavar="N", help="vehicle instance: port 4560+N")
    p.add_argument("--bind", type=parse_bind, metavar="HOST:PORT",
                   help="UDP address to serve on (default 127.0.0.1:4560+N; port 0 = any free port)")
    p.add_argument("--socket-fd", type=int, metavar="FD",
                   help="serve on this inherited, already bound UDP socket instead of binding one (the launcher "
                        "binds it, so fc can start beside simlink knowing the port)")
    p.add_argument("--speed", type=parse_speed, default=0.0, metavar="S",
                   help="pace at S x real time (1 = real time); max or 0 = as fast as possible (default)")
    p.add_argument("--log", metavar="PATH.mcap", help="write /sim/state (every exchange) and /sim/event to MCAP")
    p.add_argument("--exchange-hz", type=int, default=None, metavar="HZ",
                   help="lockstep exchanges per simulated second (default link.exchange_hz, 500)")
    p.add_argument("--system-id", type=_u8, default=None, metavar="ID", help="MAVLink system id (default 1+N)")
    p.add_argument("--component-id", type=_u8, default=MAV_COMP_ID_IMU, metavar="ID",
                   help=f"MAVLink component id (default {MAV_COMP_ID_IMU}, MAV_COMP_ID_IMU)")
    p.add_argument("--duration", type=_positive, default=None, metavar="S",
                   help="exit 0 after S simulated seconds of exchanges (default: run until signalled)")
    p.add_argument("--quiet", action="store_true", help="no event lines on stderr (the counters line remains)")
    p.add_argument("--cpu", type=_cpu, default=None, metavar="N",
                   help="run on CPU N only, without busy-polling, the log writer on the other CPUs (sitl up puts "
                        "simlink and fc on one CPU: sitl_common/cpus.py)")
    return p


def _home_override(text: str | None) -> dict[str, Any] | None:
    """``--home LAT,LON,ALT`` -> the scenario's ``home`` (validated with the scenario: a bad value names its
    range)."""
    if text is None:
        return None
    parts = text.split(",")
    try:
        values = [float(x) for x in parts]
    except ValueError:
        values = []
    if len(values) != 3:
        raise ConfigError(f"--home = {text!r}: expected LAT,LON,ALT (three numbers)")
    return {"home": values}


def _bind(host: str, port: int) -> socket.socket:
    info = socket.getaddrinfo(host, port, type=socket.SOCK_DGRAM, proto=socket.IPPROTO_UDP)
    family, kind, proto, _, addr = info[0]
    sock = socket.socket(family, kind, proto)
    try:
        sock.bind(addr)
    except OSError:
        sock.close()
        raise
    return sock


def _inherited(fd: int) -> socket.socket:
    """The UDP socket behind an inherited descriptor (``--socket-fd``), checked to be one and bound."""
    sock = socket.socket(fileno=fd)
    if sock.type != socket.SOCK_DGRAM or sock.getsockname()[1] == 0:
        sock.close()
        raise OSError(f"descriptor {fd} is not a bound UDP socket")
    return sock


def warm_up(config: SimConfig) -> None:
    """Load the compiled kernels (numba cache; a cold one compiles, announced) before listening, so the first
    exchange is not slow: one cheap call of each in the argument types the process passes (the cache's freshness
    is ``sitl_common.jit.refresh_cache``'s). What simlink loads at start (the zygote loads it through this too)."""
    notice("simlink", fastlink, hotpath, wk, world_step)
    sim = World(params=config.vehicle, physics_hz=config.physics.rate_hz, exchange_hz=config.link.exchange_hz,
                reserve_bytes=hotpath.ARENA_LINK_BYTES)
    hot = hotpath.HotPath(world=sim, period_us=sim.period_us, system_id=1, component_id=MAV_COMP_ID_IMU)
    hotpath.step(hot.arena, 0, 0.0, 0)  # nothing awaited: GENERAL at once
    mark("sim:loaded:hotpath")
    GeneralPath(world=sim, hot=hot, parser=Parser(), events=Events(log=None, quiet=True, err=sys.stderr)).encode(0)
    mark("sim:loaded:fastlink")
    sim.exchange((0.25, 0.0, 0.0, 0.0), True)
    mark("sim:loaded:world")


def main(argv: list[str] | None = None) -> int:
    gc.freeze()  # the modules just imported live as long as the process (the collection before run skips them)
    args = build_parser().parse_args(argv)
    err = sys.stderr
    overrides = {"link": {"exchange_hz": args.exchange_hz}} if args.exchange_hz is not None else None
    try:
        config = load_config(args.config, overrides=overrides)
        config.exchange_steps()  # the rates must divide: a ConfigError names the key
        scenario = load_scenario(args.scenario, world=args.world, overrides=_home_override(args.home))
        GpsLink.check(scenario, exchange_hz=config.link.exchange_hz)
        if config.physics.integrator != "rk4":
            raise ConfigError(f"physics.integrator = {config.physics.integrator!r}: the plant process integrates "
                              "with rk4 (the compiled world pipeline); euler is the tests' reference plant's only")
    except ConfigError as exc:
        print(f"simlink: configuration error:\n{exc}", file=err)
        return 2
    host, port = args.bind if args.bind is not None else ("127.0.0.1", BASE_PORT + args.instance)
    system_id = args.system_id if args.system_id is not None else 1 + args.instance
    mark("sim:config")
    warm_up(config)
    try:
        sock = _bind(host, port) if args.socket_fd is None else _inherited(args.socket_fd)
    except OSError as exc:
        where = f"udp://{host}:{port}" if args.socket_fd is None else f"--socket-fd {args.socket_fd}"
        print(f"simlink: cannot bind {where}: {exc}", file=err)
        return 1
    log = None
    try:
        if args.log:
            try:
                log = AsyncMcapLog(Path(args.log), cpus=None if args.cpu is None else cpus.others(args.cpu),
                                   meta={"arm_length_m": config.vehicle.arm_length_m,  # the Foxglove scene's size
                                         "home": dict(zip(("lat_deg", "lon_deg", "alt_m"), scenario.home))})
            except OSError as exc:
                print(f"simlink: cannot open log {args.log}: {exc}", file=err)
                return 1
        server = LinkServer(config=config, scenario=scenario, sock=sock, speed=args.speed, system_id=system_id,
                            component_id=args.component_id, log=log, duration_s=args.duration, quiet=args.quiet,
                            err=err, busy_poll=args.cpu is None)
        if args.cpu is not None:
            cpus.pin(args.cpu)  # after the log writer started: it stays on the other CPUs

        def _on_signal(signum: int, frame: object) -> None:
            server.stop()

        previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
        old_fd = signal.set_wakeup_fd(server.wakeup_fd, warn_on_full_buffer=False)
        try:
            bound = sock.getsockname()
            print(f"simlink: listening on udp://{_fmt_addr(bound)}", flush=True)
            mark("sim:ready")
            # Everything built so far (numpy, numba's and pymavlink's tables: ~140k objects) lives as long as the
            # process: keep it out of the cyclic GC's generations, as fc does, so that a full collection (one
            # walk of all of them) does not stall an exchange.
            gc.collect()
            gc.freeze()
            mark("sim:run")
            server.run()
        finally:
            signal.set_wakeup_fd(old_fd)
            for s, handler in previous.items():
                signal.signal(s, handler)
            server.close()
        print(counters_line(server.counters()), file=err, flush=True)
        return 0
    finally:
        if log is not None:
            log.close()
        sock.close()
