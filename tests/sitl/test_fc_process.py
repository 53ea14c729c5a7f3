"""The flight-controller process end to end: ``python -m fc`` on real UDP sockets, a fake plant and a fake GCS.

The fake plant speaks the plant link with mavlean (fixed states, or a background thread stepping them); the GCS
and API sides are pymavlink. Every wait is on a condition with a timeout; nothing asserts on timing.
"""

from __future__ import annotations

import itertools
import math
import os
import queue
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fc.commander import AutoSubMode, MainMode, px4_custom_mode
from mavlean import Encoder, Parser
from sitl_common import frames, plantlink
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

TIMEOUT_S = 20.0
STEP_US = 2000
# ENU position, ZYX Euler, velocity, Euler rates: hovering at rest, yawed.
HOVER = (0.5, -1.0, 2.0, 0.0, 0.0, 0.3, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
GRAVITY = 9.8
THRUST_MAX = 39.2
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
POS_VEL_YAW_MASK = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
                    | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE)
POS_YAW_MASK = (POS_VEL_YAW_MASK | mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE
                | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)


# ---- the fake plant ------------------------------------------------------------------------------------------
@dataclass
class Reply:
    t_us: int
    controls: tuple[float, float, float, float]
    armed: bool
    raw: bytes


class FakePlant:
    """simlink's side of the lockstep: learns fc's address from its HEARTBEAT, sends states, reads replies."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.enc = Encoder(1, 200)
        self.parser = Parser()
        self.fc_addr: tuple[str, int] | None = None
        self.heartbeats = 0
        self.replies: list[Reply] = []
        self.t_us = 0
        self._thread: threading.Thread | None = None
        self._stop = threading.Event()
        self._cond = threading.Condition()

    def datagram(self, t_us: int, state: tuple[float, ...] = HOVER) -> bytes:
        return plantlink.encode_state(self.enc, time_usec=t_us, state=state, accel_enu=(0.0, 0.0, 0.0),
                                      gravity_mps2=GRAVITY)

    def _receive(self, deadline: float) -> list[Any]:
        """One datagram's frames (HEARTBEATs counted and fc's address learnt); [] on timeout."""
        self.sock.settimeout(max(0.001, min(0.2, deadline - time.monotonic())))
        try:
            data, addr = self.sock.recvfrom(65536)
        except TimeoutError:
            return []
        got = self.parser.feed(data)
        for f in got:
            if f.msg_id == mavlink.MAVLINK_MSG_ID_HEARTBEAT:
                self.heartbeats += 1
                self.fc_addr = addr
        return got

    def wait_heartbeat(self, timeout: float = TIMEOUT_S, count: int = 1) -> tuple[str, int]:
        deadline = time.monotonic() + timeout
        target = self.heartbeats + count
        while self.heartbeats < target:
            assert time.monotonic() < deadline, "no HEARTBEAT from fc on the plant port"
            self._receive(deadline)
        assert self.fc_addr is not None
        return self.fc_addr

    def send(self, data: bytes) -> None:
        assert self.fc_addr is not None
        self.sock.sendto(data, self.fc_addr)

    def exchange(self, t_us: int, state: tuple[float, ...] = HOVER, timeout: float = TIMEOUT_S,
                 datagram: bytes | None = None) -> Reply:
        """Send the state at ``t_us`` (resent every 0.2 s) until the reply with the same time arrives."""
        if self.fc_addr is None:
            self.wait_heartbeat()
        data = datagram if datagram is not None else self.datagram(t_us, state)
        deadline = time.monotonic() + timeout
        self.send(data)
        resend = time.monotonic() + 0.2
        while True:
            now = time.monotonic()
            assert now < deadline, f"no HIL_ACTUATOR_CONTROLS for t={t_us}"
            if now >= resend:
                self.send(data)
                resend = now + 0.2
            for f in self._receive(min(deadline, resend)):
                if f.msg_id == plantlink.ID_CONTROLS:
                    t, controls, armed = plantlink.decode_controls(f)
                    reply = Reply(t, controls, armed, f.raw)
                    with self._cond:
                        self.replies.append(reply)
                        self._cond.notify_all()
                    if t == t_us:
                        return reply

    def step(self, state: tuple[float, ...] = HOVER) -> Reply:
        self.t_us += STEP_US
        return self.exchange(self.t_us, state)

    def start(self, state: tuple[float, ...] = HOVER) -> None:
        """Step continuously in a thread until :meth:`stop` (exchanges as fast as fc answers)."""
        self._stop.clear()

        def loop() -> None:
            while not self._stop.is_set():
                self.step(state)

        self._thread = threading.Thread(target=loop, daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(TIMEOUT_S)
            self._thread = None

    def wait_replies(self, pred: Callable[[list[Reply]], Any], what: str, timeout: float = TIMEOUT_S) -> Any:
        """Block until ``pred(replies)`` is truthy (the stepping thread notifies each reply); return its value."""
        with self._cond:
            value = self._cond.wait_for(lambda: pred(self.replies), timeout)
        assert value, f"timed out waiting for {what}"
        return value

    def first_armed(self) -> Reply:
        return self.wait_replies(lambda rs: next((r for r in rs if r.armed), None), "an armed reply")


# ---- the fake GCS --------------------------------------------------------------------------------------------
class Gcs:
    """A pymavlink ground station on its own UDP socket; keeps every message it has received."""

    def __init__(self, system_id: int = 255, component_id: int = 190) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.mav = mavlink.MAVLink(None, system_id, component_id)
        self.mav.robust_parsing = True
        self.fc_addr: tuple[str, int] | None = None
        self.seen: list[Any] = []
        self._scanned = 0

    def send(self, msg: Any) -> None:
        assert self.fc_addr is not None
        self.sock.sendto(msg.pack(self.mav), self.fc_addr)

    def send_raw(self, data: bytes) -> None:
        assert self.fc_addr is not None
        self.sock.sendto(data, self.fc_addr)

    def command(self, command: int, *params: float, target: int = 1, confirmation: int = 0) -> None:
        p = (*params, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)[:7]
        self.send(self.mav.command_long_encode(target, 1, command, confirmation, *p))

    def setpoint(self, pos_ned: tuple[float, float, float], yaw: float = 0.0, *, mask: int = POS_YAW_MASK,
                 vel: tuple[float, float, float] = (0.0, 0.0, 0.0), ms: int = 0) -> None:
        self.send(self.mav.set_position_target_local_ned_encode(
            ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, *pos_ned, *vel, 0.0, 0.0, 0.0, yaw, 0.0))

    def _pump(self, deadline: float) -> None:
        self.sock.settimeout(max(0.001, min(0.2, deadline - time.monotonic())))
        try:
            data, _ = self.sock.recvfrom(65536)
        except TimeoutError:
            return
        self.seen.extend(self.mav.parse_buffer(data) or [])

    def expect(self, pred: Callable[[Any], bool], timeout: float = TIMEOUT_S, what: str = "a message") -> Any:
        """The next message (after the last one returned) for which ``pred`` holds."""
        deadline = time.monotonic() + timeout
        while True:
            while self._scanned < len(self.seen):
                msg = self.seen[self._scanned]
                self._scanned += 1
                if pred(msg):
                    return msg
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            self._pump(deadline)

    def expect_type(self, name: str, pred: Callable[[Any], bool] = lambda m: True, **kw: Any) -> Any:
        return self.expect(lambda m: m.get_type() == name and pred(m), what=name, **kw)

    def ack(self, command: int) -> Any:
        return self.expect_type("COMMAND_ACK", lambda m: m.command == command)

    def statustext(self, contains: str) -> Any:
        return self.expect_type("STATUSTEXT", lambda m: contains.lower() in m.text.lower())


# ---- the process ---------------------------------------------------------------------------------------------
@dataclass
class Stack:
    proc: subprocess.Popen[str]
    plant: FakePlant
    gcs: Gcs
    api: Gcs
    log: Path
    stdout: queue.Queue[str]
    stderr: list[str] = field(default_factory=list)
    start_line: str = ""

    def terminate(self, sig: int = signal.SIGTERM) -> int:
        self.plant.stop()
        self.proc.send_signal(sig)
        return self.proc.wait(TIMEOUT_S)

    def arm(self) -> Reply:
        self.gcs.command(ARM, 1.0)
        assert self.gcs.ack(ARM).result == mavlink.MAV_RESULT_ACCEPTED
        return self.plant.first_armed()


def _reader(stream: Any, sink: Callable[[str], None]) -> None:
    for line in stream:
        sink(line)


def start_fc(tmp_path: Path, *extra: str) -> Stack:
    plant, gcs, api = FakePlant(), Gcs(), Gcs()
    log = tmp_path / "fc.mcap"
    cmd = [sys.executable, "-m", "fc", "--sim", f"127.0.0.1:{plant.port}", "--gcs-bind", "0",
           "--gcs-remote", f"127.0.0.1:{gcs.port}", "--api-bind", "0", "--api-remote", f"127.0.0.1:{api.port}",
           "--system-id", "1", "--log", str(log), *extra]
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            env={**os.environ, "PYTHONUNBUFFERED": "1"})
    out: queue.Queue[str] = queue.Queue()
    stack = Stack(proc, plant, gcs, api, log, out)
    threading.Thread(target=_reader, args=(proc.stdout, out.put), daemon=True).start()
    threading.Thread(target=_reader, args=(proc.stderr, stack.stderr.append), daemon=True).start()
    try:
        line = out.get(timeout=60)
    except queue.Empty:
        proc.kill()
        raise AssertionError(f"fc printed no start line; stderr: {''.join(stack.stderr)}") from None
    m = re.search(r"gcs udp://[\d.]+:(\d+)->.* api udp://[\d.]+:(\d+)->", line)
    assert m, line
    gcs.fc_addr = ("127.0.0.1", int(m.group(1)))
    api.fc_addr = ("127.0.0.1", int(m.group(2)))
    stack.start_line = line
    return stack


def stop_fc(s: Stack) -> None:
    """Stop the fake plant and fc (SIGTERM, then kill), close the test's sockets."""
    s.plant.stop()
    if s.proc.poll() is None:
        s.proc.send_signal(signal.SIGTERM)
        try:
            s.proc.wait(TIMEOUT_S)
        except subprocess.TimeoutExpired:
            s.proc.kill()
            s.proc.wait()
    for sock in (s.plant.sock, s.gcs.sock, s.api.sock):
        sock.close()


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = start_fc(tmp_path)
    try:
        yield s
    finally:
        stop_fc(s)


# ---- tests ---------------------------------------------------------------------------------------------------
def test_start_line_and_heartbeat_fields(stack: Stack) -> None:
    line = stack.start_line
    assert line.startswith(f"fc: plant udp://127.0.0.1:{stack.plant.port} gcs udp://127.0.0.1:")
    assert f"->127.0.0.1:{stack.gcs.port} api udp://127.0.0.1:" in line
    stack.plant.wait_heartbeat()  # fc announces itself to the plant before any state
    for side in (stack.gcs, stack.api):
        hb = side.expect_type("HEARTBEAT")
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
        assert hb.custom_mode == px4_custom_mode(MainMode.AUTO, AutoSubMode.LOITER) == (4 << 16) | (3 << 24)
        assert hb.base_mode & CUSTOM and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert hb.system_status == mavlink.MAV_STATE_STANDBY


def test_arm_gives_ack_armed_heartbeat_and_case_t0_at_the_arm_tick(stack: Stack) -> None:
    stack.plant.start()
    stack.plant.wait_replies(lambda rs: len(rs) > 10, "exchanges")
    assert not any(r.armed for r in stack.plant.replies)
    assert all(r.controls == (0.0, 0.0, 0.0, 0.0) for r in stack.plant.replies)  # disarmed: zero controls
    first = stack.arm()
    hb = stack.gcs.expect_type("HEARTBEAT", lambda m: m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    assert hb.base_mode & CUSTOM and hb.system_status == mavlink.MAV_STATE_ACTIVE
    for side in (stack.gcs, stack.api):
        case_t0 = side.expect_type("NAMED_VALUE_INT", lambda m: m.name == "CASE_T0")
        assert case_t0.value * 1000 == first.t_us
    # Hover at the held point, level: the thrust command is g (normalised by u_M) at the arm tick.
    assert first.controls[0] == pytest.approx(GRAVITY / THRUST_MAX, abs=1e-6)
    assert first.controls[1:] == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)


def test_offboard_is_refused_without_setpoints_and_accepted_with_them(stack: Stack) -> None:
    gcs = stack.gcs
    stack.plant.start()
    stack.plant.wait_replies(len, "exchanges")
    gcs.command(SET_MODE, CUSTOM, MainMode.OFFBOARD, 0)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_DENIED
    gcs.statustext("offboard")
    # A setpoint 1 m above the hover point (NED z is down), then OFFBOARD.
    n, e, d = frames.enu_to_ned(HOVER[0:3])
    gcs.setpoint((n, e, d - 1.0), frames.yaw_enu_to_ned(HOVER[5]))
    gcs.command(SET_MODE, CUSTOM, MainMode.OFFBOARD, 0)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    hb = gcs.expect_type("HEARTBEAT", lambda m: m.custom_mode == px4_custom_mode(MainMode.OFFBOARD))
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    first = stack.arm()
    # Climbing to the setpoint: more thrust than hover; yaw on target: no yaw torque.
    assert first.controls[0] > GRAVITY / THRUST_MAX + 0.05
    assert first.controls[3] == pytest.approx(0.0, abs=1e-5)
    # Back to a hold mode while armed.
    gcs.command(SET_MODE, CUSTOM, MainMode.AUTO, AutoSubMode.LOITER)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    gcs.expect_type("HEARTBEAT", lambda m: m.custom_mode == px4_custom_mode(MainMode.AUTO, AutoSubMode.LOITER))
    # Unsupported modes and setpoints in unsupported frames are refused with a STATUSTEXT.
    gcs.command(SET_MODE, CUSTOM, MainMode.MANUAL, 0)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_DENIED
    gcs.send(gcs.mav.set_position_target_local_ned_encode(0, 1, 1, mavlink.MAV_FRAME_LOCAL_OFFSET_NED, POS_YAW_MASK,
                                                          0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    gcs.statustext("frame")


def test_offboard_setpoint_is_propagated_from_the_arm_instant_and_flown(stack: Stack) -> None:
    """A vertical point mass (z'' = U1 - g) flown by fc: a climb at 0.5 m/s, one sample stamped before arming and
    streamed unchanged at 50 Hz (the stream keeps OFFBOARD alive; the stamp makes fc propagate it)."""
    plant, gcs = stack.plant, stack.gcs
    dt = STEP_US * 1e-6
    z, vz = HOVER[2], 0.0

    def state() -> tuple[float, ...]:
        return (*HOVER[0:2], z, *HOVER[3:8], vz, *HOVER[9:12])

    plant.step(state())

    def send_sample() -> None:
        gcs.setpoint(frames.enu_to_ned(HOVER[0:3]), frames.yaw_enu_to_ned(HOVER[5]), mask=POS_VEL_YAW_MASK,
                     vel=frames.enu_to_ned((0.0, 0.0, 0.5)), ms=plant.t_us // 1000 if stamp is None else stamp)

    stamp = None
    send_sample()
    stamp = plant.t_us // 1000
    gcs.command(SET_MODE, CUSTOM, MainMode.OFFBOARD, 0)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    gcs.command(ARM, 1.0)
    assert gcs.ack(ARM).result == mavlink.MAV_RESULT_ACCEPTED
    flown = 0
    sent_z: dict[int, float] = {}
    while flown < 1500:  # 3 s of case time
        if plant.t_us % 20_000 == 0:
            send_sample()
        sent_z[plant.t_us + STEP_US] = z
        reply = plant.step(state())
        if reply.armed:  # released at the first armed reply, then integrated with the controls held
            vz += (reply.controls[0] * THRUST_MAX - GRAVITY) * dt
            z += vz * dt
            flown += 1
    assert z == pytest.approx(HOVER[2] + 0.5 * 3.0, abs=0.05)
    assert vz == pytest.approx(0.5, abs=0.05)
    lpos = gcs.expect_type("LOCAL_POSITION_NED", lambda m: m.time_boot_ms * 1000 >= plant.t_us - 20_000)
    assert lpos.z == pytest.approx(-sent_z[lpos.time_boot_ms * 1000], abs=1e-5)  # the state of that time
    assert lpos.z == pytest.approx(-z, abs=0.015)


def test_exactly_one_ack_per_command_copy(stack: Stack) -> None:
    gcs = stack.gcs
    for confirmation in range(3):
        gcs.command(ARM, 0.0, confirmation=confirmation)  # disarm while disarmed: accepted, no change
    gcs.command(ARM, 1.0, target=99)  # another system: ignored, no ACK
    gcs.command(mavlink.MAV_CMD_DO_SET_SERVO, target=0)  # target 0 = any; unsupported
    gcs.send(gcs.mav.command_int_encode(1, 1, 0, mavlink.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0))
    assert gcs.ack(mavlink.MAV_CMD_DO_SET_SERVO).result == mavlink.MAV_RESULT_UNSUPPORTED
    assert gcs.ack(mavlink.MAV_CMD_DO_REPOSITION).result == mavlink.MAV_RESULT_DENIED  # not armed
    acks = [m for m in gcs.seen if m.get_type() == "COMMAND_ACK"]
    arm_acks = [m for m in acks if m.command == ARM]
    assert len(arm_acks) == 3
    assert all(m.result == mavlink.MAV_RESULT_ACCEPTED for m in arm_acks)
    assert all(m.target_system == 255 and m.target_component == 190 for m in acks)
    assert len(acks) == 5
    # The arm for system 99 did nothing.
    assert not any(m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
                   for m in gcs.seen)


def test_arming_without_plant_state_is_denied(stack: Stack) -> None:
    stack.gcs.command(ARM, 1.0)
    assert stack.gcs.ack(ARM).result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED
    stack.gcs.statustext("arming denied")


def test_lockstep_echo_cache_stale_and_restart(stack: Stack) -> None:
    plant = stack.plant
    r1 = plant.exchange(10_000)
    assert r1.t_us == 10_000 and not r1.armed
    again = plant.exchange(10_000)  # a repeated state: the cached reply, byte for byte
    assert again.raw == r1.raw
    r2 = plant.exchange(12_000)
    assert r2.raw != r1.raw
    stack.gcs.command(ARM, 1.0)
    assert stack.gcs.ack(ARM).result == mavlink.MAV_RESULT_ACCEPTED
    armed = plant.exchange(14_000)
    assert armed.armed
    assert plant.exchange(14_000).raw == armed.raw
    # A slightly older state is stale: no reply; the next new state is answered as usual.
    n_before = len(plant.replies)
    plant.send(plant.datagram(13_000))
    r3 = plant.exchange(16_000)
    assert r3.armed
    assert [r.t_us for r in plant.replies[n_before:]] == [16_000]
    # Far older: simlink restarted; fc disarms and takes the new time base.
    restarted = plant.exchange(0)
    assert not restarted.armed and restarted.controls == (0.0, 0.0, 0.0, 0.0)
    stack.gcs.statustext("plant restarted")
    assert not plant.exchange(2000).armed


def test_telemetry_matches_the_plant_state_in_ned(stack: Stack) -> None:
    state = (3.0, -4.0, 5.0, 0.1, -0.2, 0.3, 0.5, 0.25, -1.0, 0.0, 0.0, 0.0)
    stack.plant.start(state)
    n, e, d = frames.enu_to_ned(state[0:3])
    vn, ve, vd = frames.enu_to_ned(state[6:9])
    roll, pitch, yaw = frames.euler_enu_to_ned(state[3:6])
    for side in (stack.gcs, stack.api):
        lpos = side.expect_type("LOCAL_POSITION_NED")
        assert (lpos.x, lpos.y, lpos.z) == pytest.approx((n, e, d), abs=1e-5)
        assert (lpos.vx, lpos.vy, lpos.vz) == pytest.approx((vn, ve, vd), abs=1e-5)
        att = side.expect_type("ATTITUDE")
        assert (att.roll, att.pitch, att.yaw) == pytest.approx((roll, pitch, yaw), abs=1e-5)
        assert (att.rollspeed, att.pitchspeed, att.yawspeed) == pytest.approx((0.0, 0.0, 0.0), abs=1e-6)
        # time_boot_ms is simulated time.
        assert att.time_boot_ms * 1000 <= stack.plant.t_us


def test_garbage_on_every_port_does_not_crash_it(stack: Stack) -> None:
    plant, gcs = stack.plant, stack.gcs
    plant.exchange(2000)
    good = gcs.mav.command_long_encode(1, 1, ARM, 0, 1, 0, 0, 0, 0, 0, 0).pack(gcs.mav)
    bad_crc = good[:-1] + bytes([good[-1] ^ 0xFF])
    junk = [b"", b"\x00", b"\xfd", b"\xfe\x05", b"\xfd" * 300, os.urandom(1500), good[:-3], bad_crc,
            b"\xfd\xff\x00\x00\x00\x01\x01\x4c\x00\x00" + b"\x00" * 10, os.urandom(60000)]
    nan = float("nan")
    weird = [
        gcs.mav.command_long_encode(1, 1, ARM, 0, nan, nan, nan, nan, nan, nan, nan).pack(gcs.mav),
        gcs.mav.command_long_encode(1, 1, SET_MODE, 0, nan, float("inf"), -1e30, 0, 0, 0, 0).pack(gcs.mav),
        gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0, nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        .pack(gcs.mav),
        gcs.mav.set_position_target_local_ned_encode(0, 1, 1, 99, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0)
        .pack(gcs.mav),
        gcs.mav.set_mode_encode(1, 0xFF, 0xFFFFFFFF).pack(gcs.mav),
    ]
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        for data in junk:
            for addr in (gcs.fc_addr, stack.api.fc_addr, plant.fc_addr):
                stranger.sendto(data, addr)
            plant.send(data)  # from simlink's own address too
            gcs.send_raw(data)
        for data in weird:
            gcs.send_raw(data)
            stack.api.send_raw(data)
        # A plant-side ODOMETRY with NaNs is dropped, not flown.
        bad_state = plant.datagram(3000, (nan,) * 12)
        plant.send(bad_state)
    finally:
        stranger.close()
    # Still answering: the plant and both links.
    assert plant.exchange(4000).t_us == 4000
    gcs.statustext("non-finite")  # the NaN setpoint was refused
    gcs.command(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH)
    assert gcs.ack(mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH).result == mavlink.MAV_RESULT_DENIED  # not armed
    stack.api.command(mavlink.MAV_CMD_NAV_LAND)
    assert stack.api.ack(mavlink.MAV_CMD_NAV_LAND).result == mavlink.MAV_RESULT_DENIED  # not armed
    assert stack.proc.poll() is None
    assert stack.terminate() == 0
    assert "internal error" not in "".join(stack.stderr)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_a_signal_leaves_a_readable_log(stack: Stack, sig: int) -> None:
    plant = stack.plant
    for _ in range(5):
        plant.step()
    stack.gcs.command(ARM, 1.0)
    assert stack.gcs.ack(ARM).result == mavlink.MAV_RESULT_ACCEPTED
    replies = [plant.step() for _ in range(50)]
    assert all(r.armed for r in replies)
    assert stack.terminate(sig) == 0
    ticks = [rec for _, _, rec in read_messages(stack.log, ["/fc/tick"])]
    assert len(ticks) == 55
    armed = [r for r in ticks if r["armed"]]
    assert len(armed) == 50
    t_arm = armed[0]["t_us"]
    assert t_arm == replies[0].t_us and armed[0]["case_t_us"] == 0
    assert [r["case_t_us"] for r in armed] == [r.t_us - t_arm for r in replies]
    assert all(len(r["meas"]) == 12 and len(r["sp"]) == 11 and len(r["z3"]) == 6 for r in ticks)
    # meas is pos, vel, att, Euler rates; HOVER is the plant's layout (pos, att, vel, rates)
    assert armed[0]["meas"] == pytest.approx([*HOVER[0:3], *HOVER[6:9], *HOVER[3:6], *HOVER[9:12]], abs=1e-6)
    assert armed[0]["sp"][0:3] == pytest.approx(list(HOVER[0:3]), abs=1e-6)  # hold the arming point
    # What was sent is what was logged (normalised by u_M).
    assert armed[-1]["u_clip"][0] / THRUST_MAX == pytest.approx(replies[-1].controls[0], abs=1e-6)
    events = [rec["event"] for _, _, rec in read_messages(stack.log, ["/fc/event"])]
    assert "arm" in events and "arm_tick" in events


def test_plant_link_loss_and_restore(stack: Stack) -> None:
    """Armed, the plant goes silent: reported, fc keeps heartbeating to the ground and calling the plant. The
    plant comes back: lockstep resumes (each new state answered at its own time, not with the cached reply), the
    failsafe takes the vehicle into the hold, and fc flies it (hover thrust)."""
    plant, gcs = stack.plant, stack.gcs
    plant.start()
    plant.wait_replies(len, "exchanges")  # fc has a state: arming is not refused for the want of one
    stack.arm()
    plant.wait_replies(lambda rs: sum(r.armed for r in rs) >= 10, "armed exchanges")
    plant.stop()
    last = plant.replies[-1]
    gcs.statustext("plant link lost: armed, nothing to fly")
    hb_plant = plant.heartbeats
    gcs.expect_type("HEARTBEAT")  # heartbeats go on while the plant is away
    gcs.expect_type("HEARTBEAT")
    plant.wait_heartbeat(count=1)  # and fc keeps calling the plant
    assert plant.heartbeats > hb_plant
    back = plant.step()
    assert back.t_us == plant.t_us == last.t_us + STEP_US and back.raw != last.raw and back.armed
    gcs.statustext("plant link restored")
    gcs.statustext("plant link was lost")  # the failsafe: hold, then land
    loiter = px4_custom_mode(MainMode.AUTO, AutoSubMode.LOITER)
    gcs.expect_type("HEARTBEAT", lambda m: m.custom_mode == loiter and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
    replies = [plant.step() for _ in range(50)]
    assert [r.t_us for r in replies] == [back.t_us + k * STEP_US for k in range(1, 51)]
    assert all(r.armed for r in replies)
    hover = math.atanh(GRAVITY / 39.2)  # tanh^-1(g / u_M): the normalised command that holds the weight
    assert replies[-1].controls[0] == pytest.approx(hover, rel=0.05)


def test_bad_config_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "fc.yaml"
    bad.write_text("observer:\n  delta: -1.0\n")
    proc = subprocess.run([sys.executable, "-m", "fc", "--config", str(bad)], capture_output=True, text=True,
                          timeout=60, check=False)
    assert proc.returncode == 2
    assert "observer.delta = -1.0: Input should be greater than 0" in proc.stderr


def test_attitude_target_bypasses_the_position_loop(stack: Stack) -> None:
    """SET_ATTITUDE_TARGET in OFFBOARD: U1 = thrust * u_M (so the normalised control is the thrust itself) and the
    quaternion is the attitude reference; a NaN one is refused and the last good one stays in force."""
    plant, gcs = stack.plant, stack.gcs
    plant.start()
    plant.wait_replies(len, "exchanges")
    roll, pitch, yaw = frames.euler_enu_to_ned(HOVER[3:6])
    q = frames.quat_from_euler(roll + 0.1, pitch, yaw)  # 0.1 rad of roll from the current attitude

    def send(qq: tuple[float, ...], thrust: float) -> None:
        gcs.send(gcs.mav.set_attitude_target_encode(0, 1, 1, 0b111, list(qq), 0, 0, 0, thrust))

    send(q, 0.3)
    gcs.command(SET_MODE, CUSTOM, MainMode.OFFBOARD, 0)
    assert gcs.ack(SET_MODE).result == mavlink.MAV_RESULT_ACCEPTED
    send((math.nan, 0.0, 0.0, 0.0), 0.9)
    gcs.statustext("non-finite quaternion")
    first = stack.arm()
    assert first.controls[0] == pytest.approx(0.3, abs=1e-6)
    assert first.controls[1] > 0.0  # rolling toward the target
    att = gcs.expect_type("ATTITUDE_TARGET", lambda m: m.thrust > 0.0)
    assert att.thrust == pytest.approx(0.3, abs=1e-6)
    r, _, _ = frames.euler_from_quat(tuple(att.q))
    assert r == pytest.approx(roll + 0.1, abs=1e-5)


def test_an_older_hil_gps_than_the_fix_reported_is_counted_and_ignored(stack: Stack) -> None:
    """A duplicated or reordered datagram's HIL_GPS (its time not after the latest fix's) must not replace the
    fix GPS_RAW_INT reports; it is counted (stale_gps on fc's exit line)."""
    plant, api = stack.plant, stack.api

    def with_fix(t_us: int, fix_t_us: int, lat_deg: float) -> bytes:
        return plant.datagram(t_us) + plantlink.encode_gps(
            plant.enc, time_usec=fix_t_us, fix_type=3, lat_deg=lat_deg, lon_deg=8.5, alt_m=490.0,
            vel_ned_mps=(0.0, 0.0, 0.0), eph_cm=50, epv_cm=80, cog_cdeg=0, satellites=10)

    plant.exchange(10_000, datagram=with_fix(10_000, 10_000, 47.0))
    plant.exchange(12_000, datagram=with_fix(12_000, 8_000, 1.0))  # an older fix, in a new state's datagram
    plant.exchange(14_000, datagram=with_fix(14_000, 10_000, 2.0))  # the same fix time again
    api.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert api.ack(mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED
    api.expect_type("GPS_RAW_INT", lambda m: m.eph == 50)  # the requested one (streamed ones may precede it)
    from_fix = [m for m in api.seen if m.get_type() == "GPS_RAW_INT" and m.eph == 50]  # not from the state
    assert from_fix and {(m.lat, m.fix_type, m.satellites_visible) for m in from_fix} == {(470_000_000, 3, 10)}
    plant.exchange(16_000, datagram=with_fix(16_000, 16_000, 48.0))  # a newer one is taken
    api.command(mavlink.MAV_CMD_REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_GPS_RAW_INT)
    assert api.expect_type("GPS_RAW_INT", lambda m: m.lat != 470_000_000).lat == 480_000_000
    assert stack.terminate() == 0
    stop = next(line for line in stack.stderr if line.startswith("fc: stopped;"))
    assert re.search(r"\bstale_gps=2\b", stop), stop


def test_every_plant_datagram_class_through_the_run_loop(stack: Stack) -> None:
    """fc's one run loop (poll, ``recvfrom_into`` into the exchange kernel's buffer, the kernel or the general
    path) over a steady stream, disarmed and then armed in a hold, with each kind of plant datagram among the
    states: repeated (answered from the cache, byte for byte), stale, damaged (a flipped ODOMETRY byte),
    truncated, non-finite, GPS-bearing, from a stranger, and GCS requests between two states. Every reply is
    decoded by pymavlink (CRC, HIL_ACTUATOR_CONTROLS, its time, consecutive sequence numbers); the exit line's
    counters equal what the plant sent; the log holds one ``/fc/tick`` record per armed state answered."""
    plant, gcs = stack.plant, stack.gcs
    plant.wait_heartbeat()
    decoder = mavlink.MAVLink(None, 1, 200)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sent = {"states": 0, "repeats": 0, "stale": 0, "bad_crc": 0, "truncated": 0, "bad_state": 0, "foreign": 0}
    replies: list[Any] = []
    seqs: list[int] = []  # of every frame fc sent to the plant port (the cached replies aside)
    answered_armed: list[int] = []

    def answer(t_us: int, data: bytes) -> Any:
        """Send ``data`` (the state at ``t_us``) until its reply arrives; every resend is a repeat to fc."""
        plant.send(data)
        deadline = time.monotonic() + TIMEOUT_S
        resend = time.monotonic() + 5.0
        while True:
            now = time.monotonic()
            assert now < deadline, f"no reply for t={t_us}"
            if now >= resend:
                plant.send(data)
                sent["repeats"] += 1
                resend = now + 5.0
            plant.sock.settimeout(max(0.001, min(deadline, resend) - now))
            try:
                raw = plant.sock.recv(65536)
            except TimeoutError:
                continue
            msgs = decoder.parse_buffer(raw) or []
            assert msgs and all(m.get_type() in ("HIL_ACTUATOR_CONTROLS", "HEARTBEAT") for m in msgs), msgs
            if replies and raw == replies[-1][1]:
                continue  # the cached reply to a resend
            seqs.extend(m.get_seq() for m in msgs)
            controls = [m for m in msgs if m.get_type() == "HIL_ACTUATOR_CONTROLS"]
            if controls:
                assert len(controls) == 1 and len(msgs) == 1, msgs
                replies.append((controls[0], raw))
                if controls[0].time_usec == t_us:
                    return controls[0], raw

    def gps(t_us: int) -> bytes:
        return plantlink.encode_gps(plant.enc, time_usec=t_us, fix_type=3, lat_deg=47.0, lon_deg=8.5, alt_m=490.0,
                                    vel_ned_mps=(0.0, 0.0, 0.0), eph_cm=50, epv_cm=80, cog_cdeg=0, satellites=10)

    t = 0
    armed_at = 150
    try:
        for k in range(400):
            t += STEP_US
            data = plant.datagram(t)
            if k == armed_at:
                stack.gcs.command(ARM, 1.0)  # a GCS datagram between two states: read before the next one
            if k % 40 == 39:
                data += gps(t)
            msg, raw = answer(t, data)
            sent["states"] += 1
            armed = bool(msg.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
            assert msg.time_usec == t and (armed or k < armed_at + 5) and (not armed or k >= armed_at)
            assert armed or not answered_armed  # armed once, armed to the end
            if armed:
                answered_armed.append(t)
            kind = k % 10
            if kind == 1:  # the same state again: the cached reply, byte for byte
                plant.send(data)
                sent["repeats"] += 1
                plant.sock.settimeout(TIMEOUT_S)
                again = plant.sock.recv(65536)
                while again != raw:  # only fc's link-down heartbeat (after a stall of a wall second) may come first
                    beat = decoder.parse_buffer(again) or []
                    assert [m.get_type() for m in beat] == ["HEARTBEAT"], beat
                    seqs.append(beat[0].get_seq())
                    again = plant.sock.recv(65536)
            elif kind == 3:
                plant.send(plant.datagram(t - 2 * STEP_US))
                sent["stale"] += 1
            elif kind == 5:  # a flipped byte in ODOMETRY's payload: that frame's CRC fails
                bad = bytearray(plant.datagram(t + STEP_US))
                bad[-10] ^= 0x40
                plant.send(bytes(bad))
                sent["bad_crc"] += 1
            elif kind == 6:
                plant.send(plant.datagram(t + STEP_US)[:-4])
                sent["truncated"] += 1
            elif kind == 7:
                plant.send(plant.datagram(t + STEP_US, (math.nan,) * 12))
                sent["bad_state"] += 1
            elif kind == 8:  # a stranger's state for the next time: ignored, the next state answered as usual
                stranger.sendto(plant.datagram(t + STEP_US), plant.fc_addr)
                sent["foreign"] += 1
        assert gcs.ack(ARM).result == mavlink.MAV_RESULT_ACCEPTED
    finally:
        stranger.close()
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs)), "a frame skipped or reused a sequence"
    assert [m.time_usec for m, _ in replies] == [STEP_US * (k + 1) for k in range(400)]
    assert len(answered_armed) > 200
    assert stack.terminate() == 0
    stop = next(line for line in stack.stderr if line.startswith("fc: stopped;"))
    c = {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", stop)}
    assert (c["states"], c["repeats"], c["stale"], c["bad_state"], c["foreign"]) == \
        (sent["states"], sent["repeats"], sent["stale"], sent["bad_state"], sent["foreign"]), c
    assert (c["plant_bad_crc"], c["plant_truncated"], c["restarts"], c["internal_errors"]) == \
        (sent["bad_crc"], sent["truncated"], 0, 0), c
    assert c["fast_exchanges"] > sent["states"] // 2, c  # the steady states took the exchange kernel
    ticks = [r["t_us"] for _, _, r in read_messages(stack.log, topics=["/fc/tick"])]
    assert [x for x in ticks if x >= answered_armed[0]] == answered_armed
