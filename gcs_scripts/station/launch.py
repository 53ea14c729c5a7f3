"""Start and stop the SITL processes (simlink + fc) as a unit; ``sitl up``.

``Stack`` spawns ``python -m simlink`` and ``python -m fc`` with the ports, configs and logs it is given, waits
for each to report its bound ports, and stops both with SIGTERM (their logs are then complete). It never
waits on a sleep: it waits on the processes' output lines with timeouts.
"""

from __future__ import annotations

import os
import queue
import re
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any

from sitl_common import cpus, ports
from sitl_common.cpus import plan_cpus
from sitl_common.startup import mark

if TYPE_CHECKING:
    from gcs_scripts.station.foxglove_live import LiveServer
    from gcs_scripts.station.zygote import Zygote

_LISTEN = re.compile(r"simlink: listening on udp://([\d.]+):(\d+)")
FC_READY = re.compile(r"^fc: plant udp://")  # fc's start line (FlightController.describe)
_NOTICE = re.compile(r"^(simlink|fc): compiling ")


class LaunchError(RuntimeError):
    """A process of the stack failed to start or died."""


class Child:
    """A subprocess whose stdout/stderr lines are collected by reader threads. With a ``zygote``, ``python -m APP
    ARGS`` is forked from it (``gcs_scripts.station.zygote``: ``proc`` is then its ``ForkedProcess``); where the
    zygote cannot serve, it is exec'd (``subprocess.Popen``) after a warning."""

    def __init__(self, name: str, argv: list[str], *, env: dict[str, str] | None = None,
                 pass_fds: tuple[int, ...] = (), zygote: Zygote | None = None) -> None:
        self.name = name
        self.argv = argv
        self.proc: Any = None
        self.lines: queue.Queue[tuple[str, str]] = queue.Queue()
        self.output: list[str] = []
        self._lock = threading.Lock()
        self._env, self._pass_fds, self._zygote = env, pass_fds, zygote
        self._pending: Any = None
        if zygote is not None:
            from gcs_scripts.station.zygote import ZygoteError

            try:
                self._pending = zygote.request(argv[2], argv[3:], env=os.environ if env is None else env,
                                               pass_fds=pass_fds)
            except ZygoteError as exc:
                zygote.warn(f"launch: {exc}; starting {name} by exec")
        if self._pending is None:
            self._exec()

    def _exec(self) -> None:
        self.proc = subprocess.Popen(
            self.argv, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, bufsize=1, env=self._env,
            start_new_session=True, pass_fds=self._pass_fds,
        )
        self._pump_streams()

    def _pump_streams(self) -> None:
        for stream, tag in ((self.proc.stdout, "out"), (self.proc.stderr, "err")):
            threading.Thread(target=self._pump, args=(stream, tag), daemon=True).start()

    def started(self, timeout_s: float) -> None:
        """A forked child's fork confirmed by the zygote (``proc`` set), or where the zygote failed, the process
        exec'd instead (its descriptors to pass must still be open); nothing to do for an exec'd one."""
        if self._pending is None:
            return
        from gcs_scripts.station.zygote import ZygoteError

        pending, self._pending = self._pending, None
        try:
            self.proc = pending.result(timeout_s)
        except ZygoteError as exc:
            assert self._zygote is not None
            self._zygote.warn(f"launch: {exc}; starting {self.name} by exec")
            self._exec()
            return
        self._pump_streams()

    def _pump(self, stream: IO[str] | None, tag: str) -> None:
        assert stream is not None
        for line in stream:
            line = line.rstrip("\n")
            with self._lock:
                self.output.append(line)
            if _NOTICE.match(line):  # a cold numba cache: say why this start takes long
                print(line, file=sys.stderr, flush=True)
            self.lines.put((tag, line))

    def wait_line(self, pattern: re.Pattern[str], timeout_s: float) -> re.Match[str]:
        """Block until a line matching ``pattern`` arrives (or the process dies, or the timeout passes)."""
        deadline = time.monotonic() + timeout_s
        self.started(timeout_s)
        while True:
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                raise LaunchError(f"{self.name}: no line matching {pattern.pattern!r} within {timeout_s} s\n"
                                  + self.text())
            try:
                _, line = self.lines.get(timeout=min(remaining, 0.5))
            except queue.Empty:
                if self.proc.poll() is not None:
                    raise LaunchError(f"{self.name} exited with {self.proc.returncode}\n{self.text()}") from None
                continue
            match = pattern.search(line)
            if match:
                return match

    def text(self) -> str:
        with self._lock:
            return "\n".join(self.output)

    def stop(self, timeout_s: float = 10.0) -> int:
        """SIGTERM, then wait; SIGKILL if it does not go."""
        self.started(timeout_s)
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGTERM)
            try:
                self.proc.wait(timeout=timeout_s)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(timeout=timeout_s)
        return self.proc.returncode


@dataclass
class Stack:
    """simlink + fc for one vehicle. Ports default to PX4's per-instance layout; 0 picks free ports."""

    instance: int = 0
    speed: str = "max"
    fc_config: Path | None = None
    sim_config: Path | None = None
    scenario: Path | None = None
    log_dir: Path | None = None
    sim_port: int | None = None
    gcs_bind: int | None = None
    gcs_remote: str | None = None
    api_bind: int | None = None
    api_remote: str | None = None
    world: str | None = None  # a named world or world YAML under the scenario (simlink --world)
    cpu: int | None = None  # both processes on this CPU, their log writers elsewhere (sitl_common/cpus.py)
    signing_key: Path | None = None  # fc --signing-key: MAVLink 2 signing on the GCS and API links
    home: tuple[float, float, float] | None = None  # --home LAT,LON,ALT of both (fc's frame, simlink's GPS)
    extra_sim_args: list[str] = field(default_factory=list)
    extra_fc_args: list[str] = field(default_factory=list)
    env: dict[str, str] = field(default_factory=dict)  # added to both processes' environment (LiveServer.env)
    zygote: Zygote | None = None  # fork both processes from it (gcs_scripts.station.zygote); None: exec them
    sim: Child | None = None
    fc: Child | None = None
    _listen: socket.socket | None = field(default=None, repr=False)

    def start(self, timeout_s: float = 300.0) -> Stack:
        """``spawn``, then ``wait_ready``."""
        self.spawn()
        return self.wait_ready(timeout_s)

    def spawn(self) -> None:
        """Bind simlink's socket here (its port: ``sim_port``, PX4's 4560+N by default, 0 a free one), start
        simlink on it and fc against it side by side; ``wait_ready`` waits for them (the caller may work
        meanwhile)."""
        port = self.sim_port if self.sim_port is not None else ports.PLANT_BASE + self.instance
        listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:
            listen.bind(("127.0.0.1", port))
        except OSError as exc:
            listen.close()
            raise LaunchError(f"simlink: cannot bind udp://127.0.0.1:{port}: {exc}") from None
        try:
            self.sim_port = listen.getsockname()[1]
            self._spawn(listen.fileno())
        except BaseException:
            listen.close()
            raise
        self._listen = listen  # until simlink has its own copy (a fork or an exec: ``wait_ready``)

    def wait_ready(self, timeout_s: float = 300.0) -> Stack:
        """Wait for both start lines; on a failure stop both. ``timeout_s`` covers a cold numba cache (the
        kernels compile once, ~40 s on a 2-core machine)."""
        try:
            assert self.sim is not None and self.fc is not None
            self.sim.started(timeout_s)
            self.fc.started(timeout_s)
            self._close_listen()
            self.sim.wait_line(_LISTEN, timeout_s)
            mark("stack:sim-listening")
            match = self.fc.wait_line(FC_READY, timeout_s)
            mark("stack:fc-ready")
        except BaseException:
            self.stop()
            raise
        self.fc_banner = match.string
        return self

    def _spawn(self, sim_fd: int) -> None:
        env = dict(os.environ)
        env.setdefault("PYTHONUNBUFFERED", "1")
        env.update(self.env)
        sim_argv = [sys.executable, "-m", "simlink", "--instance", str(self.instance), "--speed", self.speed,
                    "--socket-fd", str(sim_fd)]
        if self.sim_config:
            sim_argv += ["--config", str(self.sim_config)]
        if self.scenario:
            sim_argv += ["--scenario", str(self.scenario)]
        if self.world:
            sim_argv += ["--world", str(self.world)]
        # --home=VALUE: a southern or western home starts with "-", which argparse would take for an option
        home = [] if self.home is None else ["--home=" + ",".join(repr(float(x)) for x in self.home)]
        sim_argv += home
        if self.log_dir:
            self.log_dir.mkdir(parents=True, exist_ok=True)
            sim_argv += ["--log", str(self.log_dir / "sim.mcap")]
        pin = [] if self.cpu is None else ["--cpu", str(self.cpu)]
        sim_argv += pin
        mark("stack:spawn-sim")
        self.sim = Child("simlink", sim_argv + self.extra_sim_args, env=env, pass_fds=(sim_fd,), zygote=self.zygote)
        fc_argv = [sys.executable, "-m", "fc", "--instance", str(self.instance),
                   "--sim", f"127.0.0.1:{self.sim_port}"]
        for flag, value in (("--gcs-bind", self.gcs_bind), ("--gcs-remote", self.gcs_remote),
                            ("--api-bind", self.api_bind), ("--api-remote", self.api_remote),
                            ("--config", self.fc_config), ("--signing-key", self.signing_key),
                            ("--scenario", self.scenario)):  # fc applies the scenario's failures of its units
            if value is not None:
                fc_argv += [flag, str(value)]
        if self.log_dir:
            fc_argv += ["--log", str(self.log_dir / "fc.mcap")]
        fc_argv += home
        mark("stack:spawn-fc")
        self.fc = Child("fc", fc_argv + pin + self.extra_fc_args, env=env, zygote=self.zygote)

    def _close_listen(self) -> None:
        if self._listen is not None:
            self._listen.close()
            self._listen = None

    def alive(self) -> bool:
        return all(c is not None and c.proc.poll() is None for c in (self.sim, self.fc))

    def stop(self) -> dict[str, int]:
        """Stop fc, then simlink (SIGTERM, logs complete); return their exit codes. simlink is signalled only once
        fc has exited: signalled as soon as fc's loop had returned, simlink's log lacked the state of fc's last
        tick now and then (test_sitl_up's check of the two logs)."""
        mark("stack:stop")
        self._close_listen()
        codes = {}
        for child in (self.fc, self.sim):
            if child is not None:
                codes[child.name] = child.stop()
        mark("stack:stopped")
        return codes

    def __enter__(self) -> Stack:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()


def start_live(port: int, pair_cpu: int | None) -> LiveServer:
    """foxglove-sdk's server, its threads off the lockstep pair's CPU (threads inherit the creating thread's
    CPUs; this thread gets all of its CPUs back afterwards, so the vehicles it starts can pin themselves)."""
    from gcs_scripts.station.foxglove_live import LiveServer

    mine = cpus.allowed()
    if pair_cpu is not None:
        cpus.move(cpus.others(pair_cpu))
    try:
        return LiveServer(port=port)
    finally:
        if pair_cpu is not None:
            cpus.move(mine)


def sitl_up(*, instances: int, speed: str, log_dir: Path | None, world_ground: bool = True, pin: bool = True,
            signing_key: Path | None = None, world: str | None = None, free_ports: bool = False,
            foxglove_port: int | None = None, home: tuple[float, float, float] | None = None,
            fc_config: Path | None = None) -> int:
    """``sitl up``: start the stack(s), print the ports, stop everything on Ctrl-C; non-zero if one dies.
    ``pin``: each vehicle's simlink + fc on one CPU (``sitl_common.cpus.plan_cpus``); ``signing_key``: every fc
    signs with that key (``sitl-fc --signing-key``). ``free_ports``: every socket on a free port (printed) and no
    default destination: fc talks to the peers that talk to it. ``foxglove_port``: serve every vehicle live on a
    Foxglove WebSocket there (``gcs_scripts.station.foxglove_live``); without ``log_dir`` the logs that feed it go to a
    scratch directory. ``home``: every vehicle's geodetic home (``Stack.home``: fc's and simlink's ``--home``).
    ``fc_config``: every fc's configuration file (``sitl-fc --config``: e.g. a controller as flown, tuned.yaml)."""
    stacks = []
    placement = plan_cpus(instances) if pin else [None] * instances
    scenario = None
    scratch = tempfile.TemporaryDirectory(prefix="sitl-up-")
    live = None
    if foxglove_port is not None:
        try:
            live = start_live(foxglove_port, placement[0] if instances == 1 else None)
        except RuntimeError as exc:  # foxglove-sdk: the port is taken, or not ours to bind
            print(f"sitl up: cannot serve Foxglove on port {foxglove_port}: {exc}", file=sys.stderr)
            scratch.cleanup()
            return 1
        print(f"sitl up: Foxglove WebSocket on ws://127.0.0.1:{live.port} (Foxglove: Open connection)", flush=True)
        if log_dir is None:
            log_dir = Path(scratch.name) / "logs"
    if world_ground:
        scenario = Path(scratch.name) / "scenario.yaml"
        scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    stopping = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stopping.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    try:
        for i in range(instances):
            ports: dict[str, Any] = {}
            if free_ports:
                ports = {"sim_port": 0, "gcs_bind": 0, "api_bind": 0, "gcs_remote": "127.0.0.1:0",
                         "api_remote": "127.0.0.1:0"}
            stack = Stack(instance=i, speed=speed, scenario=scenario, world=world,
                          log_dir=None if log_dir is None else log_dir / f"vehicle{i}", cpu=placement[i],
                          signing_key=signing_key, env={} if live is None else live.env(i), home=home,
                          fc_config=fc_config, **ports)
            stack.start()
            stacks.append(stack)
            assert stack.sim is not None and stack.fc is not None
            where = "" if stack.cpu is None else f" (both on CPU {stack.cpu})"
            print(f"vehicle {i}: system id {1 + i}; simlink udp 127.0.0.1:{stack.sim_port} "
                  f"(pid {stack.sim.proc.pid}); fc pid {stack.fc.proc.pid}{where}; {stack.fc_banner}", flush=True)
        print("sitl up: running; Ctrl-C stops", flush=True)
        mark("up:running")
        while not stopping.wait(0.5):
            for i, stack in enumerate(stacks):
                if not stack.alive():
                    print(f"sitl up: vehicle {i} died:\n{(stack.fc.text() if stack.fc else '')}\n"
                          f"{(stack.sim.text() if stack.sim else '')}", file=sys.stderr)
                    return 1
        return 0
    except LaunchError as exc:
        print(f"sitl up: {exc}", file=sys.stderr)
        return 1
    finally:
        for stack in stacks:
            stack.stop()
        if live is not None:
            live.close()
        scratch.cleanup()
