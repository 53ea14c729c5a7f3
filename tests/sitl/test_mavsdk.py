"""fc driven by a real MAVSDK 4.x client (the native ``mavsdk`` binding, synchronous API), as a user drives PX4
SITL: ``udpin://0.0.0.0:P``, the first autopilot, Param, Action, Offboard and Telemetry only, no pymavlink.

MAVSDK's timeouts are wall-clock (command retries, offboard's 20 Hz setpoint resend); fc's failsafes act only
after their timeout has passed in both the vehicle's time and the wall's (fc/failsafe.py), so a resend 20 Hz of
wall time apart is no loss at any speed. Sessions that fly do so at ``FLY_SPEED`` (4x real time), those that fly
nothing (FTP, logs) at ``SPEED`` (2x). Not faster: under ``python3 dev.py test`` the stack shares the xdist
worker's one CPU with MAVSDK, and at ``--speed max`` the pair takes that CPU while MAVSDK has 25x the telemetry
to digest per wall second, so MAVSDK's view falls behind the vehicle (a mission flown at max took 3-10x the wall
time it takes at 4x on a loaded host). Every wait is on a telemetry condition with a timeout; the circle is
paced on the vehicle's clock (``EulerAngle.timestamp_us``, from ATTITUDE.time_boot_ms), so its assertions do not
depend on the wall clock.
"""

from __future__ import annotations

import math
import os
import socket
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk import ComponentType, Configuration, Mavsdk  # noqa: E402
from mavsdk.plugins.action import Action  # noqa: E402
from mavsdk.plugins.offboard import AccelerationNed, Offboard, PositionNedYaw, VelocityNedYaw  # noqa: E402
from mavsdk.plugins.param import Param  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState, Telemetry  # noqa: E402

from fc.params import ALL_PARAMS  # noqa: E402
from gcs_scripts.station.launch import Stack  # noqa: E402
from gcs_scripts.station.zygote import Zygote  # noqa: E402

# One xdist worker for the module: its module-scoped flight is then flown once.
pytestmark = [pytest.mark.sitl, pytest.mark.xdist_group("mavsdk")]

# x real time (SITL_MAVSDK_SPEED overrides both)
SPEED = os.environ.get("SITL_MAVSDK_SPEED", "2")
FLY_SPEED = os.environ.get("SITL_MAVSDK_SPEED", "4")
TIMEOUT_S = 30.0  # wall seconds for any single condition
TARGET = (1.0, 0.0, -2.0)  # NED: 1 m north, 2 m up
RADIUS_M = 1.0
PERIOD_S = 8.0  # one revolution, vehicle time
CIRCLE_S = 8.0  # vehicle seconds flown on the circle


def _listening_sdk() -> tuple[Mavsdk, int]:
    """A MAVSDK ground station listening (``udpin://0.0.0.0:P``) on a port it has bound before fc is told of it.
    MAVSDK takes no port 0, so P is one the kernel just handed out and gave back: another process may take it in
    between, and MAVSDK then reports BIND_ERROR and the next port is tried."""
    sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    results = []
    for _ in range(20):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", 0))
            port = int(s.getsockname()[1])
        result = sdk.add_any_connection(f"udpin://0.0.0.0:{port}")
        if result.name == "SUCCESS":
            return sdk, port
        results.append(result.name)
    sdk.destroy()
    raise AssertionError(f"MAVSDK bound no port: {results}")


class Watch:
    """MAVSDK telemetry subscriptions gathered under one condition variable: wait on predicates, with timeouts."""

    def __init__(self, telemetry: Telemetry) -> None:
        # Hold the plugin: the binding keeps plugins only weakly, so an unreferenced Telemetry is collected by the
        # cyclic GC at some random moment, which unsubscribes everything and telemetry silently stops.
        self.telemetry = telemetry
        self.cond = threading.Condition()
        self.t_us = 0  # the vehicle's clock: the latest ATTITUDE time_boot_ms seen (through attitude_euler)
        self.pos: tuple[float, float, float] | None = None
        self.track: list[tuple[int, float, float, float]] = []  # (vehicle us, n, e, d)
        self.armed: bool | None = None
        self.mode: FlightMode | None = None
        self.landed: LandedState | None = None
        self.texts: list[str] = []  # STATUSTEXT
        telemetry.subscribe_attitude_euler(self._on_euler)
        telemetry.subscribe_position_velocity_ned(self._on_pvn)
        telemetry.subscribe_armed(self._on(lambda v: setattr(self, "armed", bool(v))))
        telemetry.subscribe_flight_mode(self._on(lambda v: setattr(self, "mode", v)))
        telemetry.subscribe_landed_state(self._on(lambda v: setattr(self, "landed", v)))
        telemetry.subscribe_status_text(self._on(lambda v: self.texts.append(v.text)))

    def _on(self, store: Callable[[Any], None]) -> Callable[[Any, Any], None]:
        def callback(value: Any, _ud: Any) -> None:
            with self.cond:
                store(value)
                self.cond.notify_all()
        return callback

    def _on_euler(self, euler: Any, _ud: Any) -> None:
        with self.cond:
            self.t_us = max(self.t_us, int(euler.timestamp_us))
            self.cond.notify_all()

    def _on_pvn(self, pvn: Any, _ud: Any) -> None:
        p = pvn.position
        with self.cond:
            self.pos = (p.north_m, p.east_m, p.down_m)
            self.track.append((self.t_us, p.north_m, p.east_m, p.down_m))
            self.cond.notify_all()

    def wait(self, pred: Callable[[], Any], what: str, timeout_s: float = TIMEOUT_S) -> Any:
        with self.cond:
            value = self.cond.wait_for(pred, timeout=timeout_s)
        assert value, (f"timed out after {timeout_s} s waiting for {what} (pos={self.pos}, armed={self.armed}, "
                       f"mode={self.mode}, landed={self.landed}, t={self.t_us} us)")
        return value

    def within(self, pred: Callable[[], Any], timeout_s: float = TIMEOUT_S) -> bool:
        """Whether ``pred`` came true within ``timeout_s`` (a wait whose outcome a test asserts later)."""
        with self.cond:
            return bool(self.cond.wait_for(pred, timeout=timeout_s))

    def near(self, target: tuple[float, float, float], tol_m: float) -> Callable[[], bool]:
        return lambda: self.pos is not None and math.dist(self.pos, target) <= tol_m

    def next_sample(self, after_t_us: int) -> int:
        """Block until vehicle time passes ``after_t_us`` (the next telemetry tick); return the new time."""
        return self.wait(lambda: self.t_us if self.t_us > after_t_us else 0, "the next telemetry sample")


@dataclass
class Session:
    stack: Stack
    sdk: Mavsdk
    system: Any
    param: Param
    action: Action
    offboard: Offboard
    watch: Watch


@contextmanager
def _session(root: Path, speed: str = SPEED, *, world: str = "", params: str = "",
             zygote: Zygote | None = None) -> Iterator[Session]:
    """``world``: the scenario's ``world`` key as a YAML flow mapping (default: the ideal world); ``params``: fc's
    parameter file's lines (``NAME: value``)."""
    root.mkdir(parents=True, exist_ok=True)
    scenario = root / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n" + (f"world: {world}\n" if world else ""),
                        encoding="utf-8")
    extra: list[str] = []
    if params:
        (root / "params.yaml").write_text(params, encoding="utf-8")
        extra = ["--params", str(root / "params.yaml")]
    sdk, port = _listening_sdk()
    stack = Stack(speed=speed, scenario=scenario, sim_port=0, gcs_bind=0, api_bind=0,
                  api_remote=f"127.0.0.1:{port}", gcs_remote="127.0.0.1:9", log_dir=root, extra_fc_args=extra,
                  zygote=zygote)
    try:
        stack.start()
        system = sdk.first_autopilot(TIMEOUT_S)
        assert system is not None, "MAVSDK discovered no autopilot (HEARTBEAT from fc on the API link)"
        watch = Watch(Telemetry(system))
        session = Session(stack, sdk, system, Param(system), Action(system), Offboard(system), watch)
        # fc answers commands only once the plant's state is there (TEMPORARILY_REJECTED before): wait for it.
        watch.wait(lambda: watch.pos is not None and watch.t_us > 0, "position and attitude telemetry")
        yield session
    finally:
        sdk.destroy()
        codes = stack.stop()
        for child in (stack.fc, stack.sim):  # shown by pytest when a test fails
            print(child.text() if child else "")
        assert codes.get("fc") == 0, stack.fc.text() if stack.fc else codes


def _fly_circle(session: Session, *, feed_forward: bool) -> list[tuple[float, float, float]]:
    """Stream a circle (north towards east: clockwise from above) through TARGET, centre RADIUS_M south of it,
    for CIRCLE_S vehicle seconds: one setpoint per telemetry sample, at the vehicle's time. Return, per telemetry
    sample from 0.5 s on, (radial error, height error, angle swept so far about the centre)."""
    w = session.watch
    n0, e0, d0 = TARGET
    centre = (n0 - RADIUS_M, e0)
    omega = 2.0 * math.pi / PERIOD_S
    t0 = w.t_us
    t = t0
    out = []
    while t - t0 < CIRCLE_S * 1e6:
        t = w.next_sample(t)
        th = omega * (t - t0) * 1e-6
        pos = PositionNedYaw(centre[0] + RADIUS_M * math.cos(th), centre[1] + RADIUS_M * math.sin(th), d0, 0.0)
        if feed_forward:  # the circle's velocity and (centripetal) acceleration
            c, sn = math.cos(th), math.sin(th)
            vel = VelocityNedYaw(-RADIUS_M * omega * sn, RADIUS_M * omega * c, 0.0, 0.0)
            acc = AccelerationNed(-RADIUS_M * omega * omega * c, -RADIUS_M * omega * omega * sn, 0.0)
            session.offboard.set_position_velocity_acceleration_ned(pos, vel, acc)
        else:
            session.offboard.set_position_ned(pos)
    with w.cond:
        track = [s for s in w.track if s[0] >= t0 + 500_000]
    prev = None
    swept = 0.0
    for _, n, e, d in track:
        ang = math.atan2(e - centre[1], n - centre[0])
        if prev is not None:
            swept += (ang - prev + math.pi) % (2.0 * math.pi) - math.pi
        prev = ang
        out.append((math.hypot(n - centre[0], e - centre[1]) - RADIUS_M, d - d0, swept))
    return out


START = (0.0, 0.0, -1.0)  # the setpoint offboard starts with
UPDATE_TIMEOUT_S = 10.0  # wall seconds to reach an updated setpoint (3 vehicle s at FLY_SPEED: plenty)


@dataclass
class Flight:
    """What one MAVSDK session saw, step by step: the parameters of a fresh vehicle, arming and OFFBOARD to a
    first setpoint, a setpoint update and a position-only circle, Action.land. Each test below asserts on its
    part (and stands alone: the fixture flies the whole flight whichever test runs)."""

    param_names: list[str]
    param_floats: dict[str, float]
    pos_kp_z: float
    armed_before: bool | None
    landed_before: LandedState | None
    offboard_mode: bool
    offboard_active: bool
    at_start: bool
    in_air: bool
    at_target: bool
    circle: list[tuple[float, float, float]]
    circle_end_offboard: bool
    back_at_target: bool
    above: tuple[float, float, float] | None
    land_mode: bool
    disarmed: bool
    on_ground: bool
    landed_pos: tuple[float, float, float] | None
    disarm_text: bool


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory, sitl_zygote: Zygote | None) -> Flight:
    with _session(tmp_path_factory.mktemp("mavsdk"), FLY_SPEED, zygote=sitl_zygote) as s:
        w = s.watch
        params = s.param.get_all_params()
        names = [p.name for p in params.int_params] + [p.name for p in params.float_params]
        floats = {p.name: p.value for p in params.float_params}
        kp_z = s.param.get_param_float("POS_KP_Z")
        w.wait(lambda: w.armed is not None and w.landed is not None, "armed and landed state")
        armed_before, landed_before = w.armed, w.landed
        s.action.arm()
        w.wait(lambda: w.armed, "armed")
        # Offboard as on PX4: a setpoint first (MAVSDK then resends it at 20 Hz), then start.
        s.offboard.set_position_ned(PositionNedYaw(*START, 0.0))
        s.offboard.start()
        offboard_mode = w.within(lambda: w.mode == FlightMode.OFFBOARD)
        offboard_active = s.offboard.is_active()
        at_start = w.within(w.near(START, 0.05))
        in_air = w.within(lambda: w.landed == LandedState.IN_AIR)
        s.offboard.set_position_ned(PositionNedYaw(*TARGET, 0.0))
        at_target = w.within(w.near(TARGET, 0.1), UPDATE_TIMEOUT_S)
        # A circle of radius 1 m through the target, position setpoints only (as most MAVSDK examples do).
        circle = _fly_circle(s, feed_forward=False)
        circle_end_offboard = bool(w.armed and w.mode == FlightMode.OFFBOARD)
        s.offboard.set_position_ned(PositionNedYaw(*TARGET, 0.0))
        back = w.within(w.near(TARGET, 0.1), UPDATE_TIMEOUT_S)
        # Action.land from offboard flight: AUTO.LAND descends, the land detector disarms on the ground plane.
        above = w.pos
        s.action.land()
        land_mode = w.within(lambda: w.mode == FlightMode.LAND)
        disarmed = w.within(lambda: w.armed is False)
        on_ground = w.within(lambda: w.landed == LandedState.ON_GROUND)
        landed_pos = w.pos
        disarm_text = w.within(lambda: any("disarmed" in t.lower() for t in w.texts))
    return Flight(names, floats, kp_z, armed_before, landed_before, offboard_mode, offboard_active, at_start,
                  in_air, at_target, circle, circle_end_offboard, back, above, land_mode, disarmed, on_ground,
                  landed_pos, disarm_text)


def test_all_params_are_read_through_mavsdk(flight: Flight) -> None:
    names = flight.param_names
    assert len(names) == len(ALL_PARAMS) and set(names) == {d.name for d in ALL_PARAMS}  # each once
    assert flight.param_floats["POS_KP_Z"] == 5.0 and flight.pos_kp_z == 5.0
    assert flight.param_floats["COM_OF_LOSS_T"] == pytest.approx(1.0)


def test_arm_and_offboard_to_the_first_setpoint(flight: Flight) -> None:
    assert flight.armed_before is False and flight.landed_before == LandedState.ON_GROUND
    assert flight.offboard_mode and flight.offboard_active  # OFFBOARD in the heartbeat
    assert flight.at_start, f"position within 0.05 m of {START}"
    assert flight.in_air, "landed state IN_AIR"


def test_offboard_setpoint_updates_goto_and_circle(flight: Flight) -> None:
    assert flight.at_target, f"position within 0.1 m of {TARGET}"
    circle = flight.circle
    assert len(circle) > 100
    radial = max(abs(r) for r, _, _ in circle)
    height = max(abs(h) for _, h, _ in circle)
    swept = circle[-1][2]
    # Position-only setpoints (v_ref = 0) fly the PD's low-pass response to the moving point: a concentric,
    # steady circle of somewhat smaller radius (about 0.85 R at this rate), not the setpoint circle itself.
    late = [r for r, _, _ in circle[len(circle) // 2:]]
    assert radial <= 0.20, radial
    assert max(late) - min(late) <= 0.02, (min(late), max(late))
    assert height <= 0.05, height
    assert swept >= 0.8 * 2.0 * math.pi * (CIRCLE_S - 0.5) / PERIOD_S, swept  # it went round, the commanded way
    assert flight.circle_end_offboard
    assert flight.back_at_target


def test_land_disarms_on_the_ground(flight: Flight) -> None:
    """Action.land from offboard flight: AUTO.LAND descends, the land detector disarms on the ground plane,
    straight below."""
    above = flight.above
    assert above is not None and above[2] <= -0.9, above  # flying, at least the first setpoint's height
    assert flight.land_mode and flight.disarmed and flight.on_ground
    assert flight.landed_pos is not None
    n, e, d = flight.landed_pos
    assert math.hypot(n - above[0], e - above[1]) <= 0.1, (above, flight.landed_pos)  # straight down
    assert abs(d) <= 0.05, flight.landed_pos  # on the ground plane (z = 0)
    assert flight.disarm_text, "a STATUSTEXT saying why it disarmed"


def test_offboard_stop_holds_position(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """Offboard.stop() switches to Hold (PX4 AUTO.LOITER): the vehicle stays where it was."""
    with _session(tmp_path, FLY_SPEED, zygote=sitl_zygote) as s:
        w = s.watch
        s.action.arm()
        s.offboard.set_position_ned(PositionNedYaw(0.0, 0.0, -1.5, 0.0))
        s.offboard.start()
        w.wait(w.near((0.0, 0.0, -1.5), 0.05), "hover at 1.5 m")
        s.offboard.stop()
        w.wait(lambda: w.mode == FlightMode.HOLD, "HOLD in the heartbeat")
        assert not s.offboard.is_active()
        t = w.t_us
        w.wait(lambda: w.t_us >= t + 3_000_000, "3 s of vehicle time in HOLD")
        assert w.pos is not None and math.dist(w.pos, (0.0, 0.0, -1.5)) <= 0.05, w.pos
        assert w.armed and w.mode == FlightMode.HOLD


def test_circle_with_velocity_feed_forward(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """set_position_velocity_acceleration_ned: the circle with its velocity and acceleration as feed-forward (how
    MAVSDK users fly paths): the PD then tracks the setpoint circle itself, not a lagging smaller one.
    Offboard starts at the circle's first point, so only the streamed updates depend on the stamps."""
    with _session(tmp_path, FLY_SPEED, zygote=sitl_zygote) as s:
        w = s.watch
        s.action.arm()
        s.offboard.set_position_ned(PositionNedYaw(*TARGET, 0.0))
        s.offboard.start()
        w.wait(w.near(TARGET, 0.05), f"position within 0.05 m of {TARGET}")
        circle = _fly_circle(s, feed_forward=True)
        radial = max(abs(r) for r, _, _ in circle)
        height = max(abs(h) for _, h, _ in circle)
        swept = circle[-1][2]
        late = [abs(r) for r, _, _ in circle[len(circle) // 2:]]
        assert radial <= 0.10, radial  # the start from rest onto a moving reference
        assert max(late) <= 0.01, max(late)  # then the setpoint circle itself (position-only: ~0.15 m inside)
        assert height <= 0.05, height
        assert swept >= 0.9 * 2.0 * math.pi * (CIRCLE_S - 0.5) / PERIOD_S, swept
