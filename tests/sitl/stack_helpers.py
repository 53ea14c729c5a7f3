"""Shared by the SITL failsafe, hostile-input and telemetry tests: the real stack (simlink + fc on free ports) with
two pymavlink ground stations (the GCS link's and the API link's), and condition waits on the vehicle's clock."""

from __future__ import annotations

import math
import re
import socket
import struct
import threading
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import yaml
from pymavlink.dialects.v20 import common as mavlink
from test_fc_process import Gcs

from fc.commander import AutoSubMode, MainMode, px4_custom_mode
from fc.params import ALL_PARAMS, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, value_from_wire
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote

TIMEOUT_S = 60.0
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOITER = px4_custom_mode(MainMode.AUTO, AutoSubMode.LOITER)
LAND = px4_custom_mode(MainMode.AUTO, AutoSubMode.LAND)
TAKEOFF = px4_custom_mode(MainMode.AUTO, AutoSubMode.TAKEOFF)
OFFBOARD = px4_custom_mode(MainMode.OFFBOARD)
POSCTL = px4_custom_mode(MainMode.POSCTL)
RTL = px4_custom_mode(MainMode.AUTO, AutoSubMode.RTL)
MISSION = px4_custom_mode(MainMode.AUTO, AutoSubMode.MISSION)
POS_MASK = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE
            | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
_PORTS = re.compile(r"gcs udp://[\d.]+:(\d+)->.* api udp://[\d.]+:(\d+)->")


class Station(Gcs):
    """A pymavlink GCS that also tracks the vehicle's clock (the latest ``time_boot_ms`` it has seen)."""

    def __init__(self, system_id: int = 255) -> None:
        super().__init__(system_id=system_id)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.ms = 0  # the vehicle's time, from its timed telemetry
        self.stamped: list[tuple[int, Any]] = []  # (vehicle ms when received, message)
        # STATUSTEXT texts (lower case) as they arrive: has_text looks at these, not at every message seen (a scan
        # of ``seen`` per datagram grows with the flight and let four stations at 4x fall behind their sockets).
        self.texts: list[str] = []

    def _pump(self, deadline: float) -> None:
        self.sock.settimeout(max(0.001, min(0.2, deadline - time.monotonic())))
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return
        self._ingest(data)

    def drain(self) -> None:
        """Read everything already queued: after a phase of not listening, the socket buffer may be full, and
        the kernel drops what arrives next (a reply to the next request, say)."""
        self.sock.setblocking(False)
        try:
            while True:
                data, _ = self.sock.recvfrom(65536)
                self._ingest(data)
        except BlockingIOError:
            pass

    def _ingest(self, data: bytes) -> None:
        msgs = self.mav.parse_buffer(data) or []
        for m in msgs:
            t = getattr(m, "time_boot_ms", None)
            if t is not None and m.get_type() in ("ATTITUDE", "LOCAL_POSITION_NED"):
                self.ms = max(self.ms, int(t))
        for m in msgs:
            self.stamped.append((self.ms, m))
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text.lower())
        self.seen.extend(msgs)

    def wait(self, pred: Callable[[], Any], what: str, timeout: float = TIMEOUT_S) -> Any:
        """Receive until ``pred()`` is truthy; return its value."""
        deadline = time.monotonic() + timeout
        while True:
            value = pred()
            if value:
                return value
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self._pump(deadline)

    def run_for(self, seconds: float, timeout: float = TIMEOUT_S) -> None:
        """Receive for ``seconds`` of the vehicle's (simulated) time."""
        start = self.wait(lambda: self.ms, "telemetry")
        self.wait(lambda: self.ms >= start + seconds * 1000, f"{seconds} s of vehicle time", timeout)

    def heartbeat(self) -> None:
        self.send(self.mav.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))

    def ack_result(self, command: int, *params: float, timeout: float = TIMEOUT_S) -> int:
        self.command(command, *params)
        return int(self.expect_type("COMMAND_ACK", lambda m: m.command == command, timeout=timeout).result)

    def last(self, kind: str) -> Any:
        for m in reversed(self.seen):
            if m.get_type() == kind:
                return m
        return None

    def mode_is(self, custom_mode: int, armed: bool | None = None) -> Callable[[], bool]:
        def check() -> bool:
            hb = self.last("HEARTBEAT")
            return (hb is not None and hb.custom_mode == custom_mode
                    and (armed is None or bool(hb.base_mode & ARMED_FLAG) == armed))
        return check

    def has_text(self, text: str) -> Callable[[], bool]:
        low = text.lower()
        return lambda: any(low in t for t in self.texts)

    def altitude(self) -> float:
        lpos = self.last("LOCAL_POSITION_NED")
        return math.nan if lpos is None else -lpos.z


@dataclass
class Vehicle:
    stack: Stack
    gcs: Station
    api: Station
    log_dir: Path

    def fc_stderr(self) -> str:
        assert self.stack.fc is not None
        return self.stack.fc.text()


@contextmanager
def vehicle(tmp_path: Path, *, ground: bool = True, initial: tuple[float, float, float] = (0.0, 0.0, 0.0),
            speed: str = "max", params: dict[str, float] | None = None,
            world: dict[str, Any] | None = None, zygote: Zygote | None = None) -> Iterator[Vehicle]:
    """simlink + fc on free ports; the GCS and API links' telemetry to two Stations (heartbeat and position
    received: the plant link is up). ``world``: the scenario's ``world`` key (default: the ideal world);
    ``zygote``: fork both processes from it (the ``sitl_zygote`` fixture; None: exec them)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    scenario = tmp_path / "scenario.yaml"
    spec: dict[str, Any] = {"initial_position_m": list(initial), "ground": ground}
    if world is not None:
        spec["world"] = world
    scenario.write_text(yaml.safe_dump(spec), encoding="utf-8")
    extra: list[str] = []
    if params:
        pfile = tmp_path / "params.yaml"
        pfile.write_text(yaml.safe_dump(params), encoding="utf-8")
        extra = ["--params", str(pfile)]
    gcs, api = Station(), Station(system_id=254)
    stack = Stack(speed=speed, scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                  gcs_remote=f"127.0.0.1:{gcs.port}", api_remote=f"127.0.0.1:{api.port}", extra_fc_args=extra,
                  zygote=zygote)
    try:
        stack.start()
        m = _PORTS.search(stack.fc_banner)
        assert m, stack.fc_banner
        gcs.fc_addr = ("127.0.0.1", int(m.group(1)))
        api.fc_addr = ("127.0.0.1", int(m.group(2)))
        for station in (gcs, api):
            station.expect_type("HEARTBEAT", timeout=TIMEOUT_S)
            station.heartbeat()  # become a peer of the link: answers come back to this socket
            station.wait(lambda s=station: s.last("LOCAL_POSITION_NED"), "telemetry (the plant link is up)")
        yield Vehicle(stack, gcs, api, tmp_path)
    finally:
        stack.stop()
        gcs.sock.close()
        api.sock.close()


def param_set(station: Station, name: str, value: float, *, timeout: float = TIMEOUT_S) -> float:
    """PARAM_SET ``name`` (INT32 bytewise for the table's integer parameters, REAL32 otherwise); returns the value
    fc echoes (the new one, or the old one if it refused)."""
    d = next(p for p in ALL_PARAMS if p.name == name)
    ptype = MAV_PARAM_TYPE_INT32 if d.is_int else MAV_PARAM_TYPE_REAL32
    raw = struct.unpack("<f", struct.pack("<i", int(value)))[0] if d.is_int else float(value)
    station.send(station.mav.param_set_encode(1, 1, name.encode(), raw, ptype))
    echo = station.expect_type("PARAM_VALUE", lambda m: m.param_id == name, timeout=timeout)
    return float(value_from_wire(echo.param_value, echo.param_type))  # type: ignore[arg-type]


def stream_until(station: Station, target_ned: tuple[float, float, float], done: Callable[[], Any], what: str, *,
                 heartbeats: tuple[Station, ...] = (), timeout: float = TIMEOUT_S, lead_ms: int = 0) -> Any:
    """Stream a position setpoint at 50 Hz of vehicle time (and GCS heartbeats at 2 Hz wall) until ``done()``;
    each sample stamped ``lead_ms`` ahead of the vehicle's clock (under SIM_OF_WAIT the vehicle waits for it)."""
    next_ms = -math.inf
    next_hb = -math.inf
    deadline = time.monotonic() + timeout
    while True:
        value = done()
        if value:
            return value
        assert time.monotonic() < deadline, f"timed out streaming until {what}"
        if station.ms >= next_ms:
            next_ms = station.ms + 20
            station.send(station.mav.set_position_target_local_ned_encode(
                station.ms + lead_ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, POS_MASK, *target_ned, 0, 0, 0, 0, 0, 0, 0.0,
                0.0))
        if time.monotonic() >= next_hb:
            next_hb = time.monotonic() + 0.5
            for s in heartbeats:
                s.heartbeat()
        station._pump(time.monotonic() + 0.05)


def bound_udp_port(pid: int, *, timeout: float = TIMEOUT_S) -> int:
    """The one UDP port process ``pid`` has bound, once it has (a child told to bind port 0: the kernel's choice,
    so no other process can take it between a probe and the child's bind)."""
    import psutil

    proc = psutil.Process(pid)
    deadline = time.monotonic() + timeout
    woken = threading.Event()  # never set: a 20 ms wait between looks at the process's sockets
    while not (ports := [c.laddr.port for c in proc.net_connections(kind="udp")]):
        assert proc.is_running() and proc.status() != psutil.STATUS_ZOMBIE, f"process {pid} ended unbound"
        assert time.monotonic() < deadline, f"process {pid} bound no UDP port in {timeout} s"
        woken.wait(0.02)
    (port,) = ports
    return int(port)


def after_ms(station: Station, seconds: float) -> Callable[[], bool]:
    """True once ``seconds`` of vehicle time have passed from now (the station's clock)."""
    until = station.ms + seconds * 1000.0
    return lambda: station.ms >= until


def disarmed(station: Station) -> Callable[[], bool]:
    return lambda: (h := station.last("HEARTBEAT")) is not None and not h.base_mode & ARMED_FLAG


def fly_both(book: Any, case: str, *, controller: str, flight_dir: Path, world: Any,
             fc_overrides: dict | None, zygote: Zygote | None = None) -> tuple[Any, Any]:
    """One case through the SITL stack and in-process, the same configuration: ``(sitl, ref)`` traces, the SITL
    one cut at the case's end (its log runs on past it: the stack is stopped after the last setpoint)."""
    from gcs_scripts.experiments.inprocess import run_case
    from gcs_scripts.experiments.sitl_flight import fly_case_sitl
    from gcs_scripts.experiments.trace import Trace

    sitl = fly_case_sitl(book, case, controller=controller, flight_dir=flight_dir, world=world,
                         fc_overrides=fc_overrides, zygote=zygote)
    ref = run_case(book, case, controller=controller, world=world, fc_overrides=fc_overrides)
    assert ref is not None
    keep = sitl.t_s <= ref.t_s[-1] + 1e-9
    return Trace(**{k: getattr(sitl, k)[keep] for k in Trace.__dataclass_fields__}), ref
