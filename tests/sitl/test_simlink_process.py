"""The plant process (``python -m simlink``) over real UDP against a fake flight controller written with mavlean.

Every process binds port 0 and prints its port; waits are on conditions with timeouts (a datagram, a line, an
exit), never sleeps; no assertion depends on how fast the machine is.
"""

from __future__ import annotations

import itertools
import math
import os
import random
import re
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from mavlean import Encoder, Parser
from sitl_common import plantlink
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

G = 9.8
U_M = 39.2
HOVER = math.atanh(G / U_M)  # normalised thrust whose tanh image is exactly g
PERIOD = 2000
WAIT_S = 10.0  # generous upper bound for any single wait; never reached when things work


class SimProcess:
    """``python -m simlink --bind 127.0.0.1:0 ...``; collects stderr lines; ``port`` from the listening line."""

    def __init__(self, *args: str) -> None:
        cmd = [sys.executable, "-m", "simlink", "--bind", "127.0.0.1:0", *args]
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env)
        self._lines: list[str] = []
        self._cond = threading.Condition()
        self._reader = threading.Thread(target=self._read_stderr, daemon=True)
        self._reader.start()
        self.port = self._read_port()

    def _read_port(self) -> int:
        box: list[str] = []
        reader = threading.Thread(target=lambda: box.append(self.proc.stdout.readline()), daemon=True)
        reader.start()
        reader.join(30.0)
        line = box[0] if box else ""
        match = re.fullmatch(r"simlink: listening on udp://127\.0\.0\.1:(\d+)\n", line)
        if not match:
            self.proc.kill()
            raise AssertionError(f"no listening line, got {line!r}; stderr: {self.stderr()}")
        return int(match.group(1))

    def _read_stderr(self) -> None:
        for line in self.proc.stderr:
            with self._cond:
                self._lines.append(line.rstrip("\n"))
                self._cond.notify_all()
        with self._cond:
            self._lines.append("<eof>")
            self._cond.notify_all()

    def stderr(self) -> str:
        with self._cond:
            return "\n".join(self._lines)

    def wait_line(self, pattern: str, timeout: float = WAIT_S) -> str:
        """The first stderr line matching ``pattern`` (waits for it)."""
        rx = re.compile(pattern)

        def found() -> str | None:
            return next((ln for ln in self._lines if rx.search(ln)), None)

        with self._cond:
            ok = self._cond.wait_for(lambda: found() is not None or "<eof>" in self._lines, timeout)
            line = found()
        assert ok and line is not None, f"no stderr line matching {pattern!r}; stderr:\n{self.stderr()}"
        return line

    def stop(self, sig: int = signal.SIGTERM) -> dict[str, int]:
        """Signal, wait for the exit, return the counters from the exit line."""
        self.proc.send_signal(sig)
        return self.wait_exit()

    def wait_exit(self) -> dict[str, int]:
        rc = self.proc.wait(WAIT_S)
        self._reader.join(WAIT_S)
        assert rc == 0, f"exit code {rc}; stderr:\n{self.stderr()}"
        return counters(self.wait_line(r"^simlink: exchanges="))

    def close(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait(WAIT_S)
        for stream in (self.proc.stdout, self.proc.stderr):
            if stream is not None:
                stream.close()


def counters(line: str) -> dict[str, int]:
    return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", line)}


class FakeFc:
    """The flight controller's side of the plant link, as plainly as possible."""

    def __init__(self, port: int) -> None:
        self.sim = ("127.0.0.1", port)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.enc = Encoder(1, 1)
        self.parser = Parser()

    def hello(self) -> None:
        self.send(self.enc.encode_fields("HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=0,
                                         system_status=3, mavlink_version=3))

    def send(self, data: bytes) -> None:
        self.sock.sendto(data, self.sim)

    def recv_state(self, timeout: float = WAIT_S) -> tuple[int, plantlink.PlantState, bytes]:
        """The next state datagram: (t, decoded ODOMETRY, raw datagram)."""
        self.sock.settimeout(timeout)
        data = self.sock.recv(65536)
        frames = self.parser.feed(data)
        assert [f.msg_id for f in frames] == [plantlink.ID_SENSOR, plantlink.ID_STATE]
        assert frames[0].fields.time_usec == frames[1].fields.time_usec
        state = plantlink.decode_state(frames[1])
        return state.time_usec, state, data

    def next_state(self, after: int) -> tuple[int, plantlink.PlantState, bytes]:
        """The first state newer than ``after``; resends of ``after`` in between are skipped."""
        while True:
            t, state, raw = self.recv_state()
            if t != after:
                return t, state, raw

    def reply(self, t: int, controls: tuple[float, float, float, float], *, armed: bool) -> None:
        self.send(plantlink.encode_controls(self.enc, time_usec=t, controls=controls, armed=armed))

    def run(
        self, n: int, controls: tuple[float, float, float, float], *, armed: bool, t: int
    ) -> tuple[int, plantlink.PlantState, bytes]:
        """Answer state ``t`` and the next n - 1 states; returns the state received last (unanswered)."""
        for _ in range(n):
            self.reply(t, controls, armed=armed)
            t_next, state, raw = self.next_state(t)
            assert t_next == t + PERIOD
            t = t_next
        return t, state, raw

    def close(self) -> None:
        self.sock.close()


@pytest.fixture
def tmp_cfg(tmp_path: Path) -> Path:
    path = tmp_path / "sim.yaml"
    path.write_text("link:\n  peer_timeout_s: 0.3\n  resend_timeout_ms: 20.0\n", encoding="utf-8")
    return path


@pytest.fixture
def procs():
    made: list[SimProcess | FakeFc] = []
    yield made
    for p in made:
        p.close()


def _start(procs: list, *args: str) -> tuple[SimProcess, FakeFc]:
    sim = SimProcess(*args)
    procs.append(sim)
    fc = FakeFc(sim.port)
    procs.append(fc)
    return sim, fc


def _scenario(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "scenario.yaml"
    path.write_text(text, encoding="utf-8")
    return path


def test_lockstep_states_come_only_after_replies(procs: list, tmp_cfg: Path) -> None:
    sim, fc = _start(procs, "--config", str(tmp_cfg))
    fc.hello()
    t, _, first = fc.recv_state()
    assert t == 0
    # Unanswered, the same state comes again (a resend), byte for byte, and nothing newer.
    t_again, _, again = fc.recv_state()
    assert (t_again, again) == (0, first)
    for k in range(50):
        fc.reply(t, (0.0, 0.0, 0.0, 0.0), armed=False)
        t_next, _, _ = fc.next_state(t)
        assert t_next == (k + 1) * PERIOD
        t = t_next
    c = sim.stop()
    assert c["exchanges"] == 50 and c["resends"] >= 1 and c["t_us"] == 50 * PERIOD


def test_held_until_armed_then_hover_stays_and_zero_thrust_falls(procs: list, tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, "initial_position_m: [1.0, 2.0, 10.0]\ninitial_yaw_deg: 30.0\n")
    log = tmp_path / "sim.mcap"
    sim, fc = _start(procs, "--scenario", str(scenario), "--log", str(log))
    fc.hello()
    t, s, _ = fc.recv_state()
    assert s.pos == pytest.approx((1.0, 2.0, 10.0), abs=1e-6) and s.att[2] == pytest.approx(math.radians(30), abs=1e-6)
    # Disarmed zero thrust: held (a released vehicle would fall).
    t, s, _ = fc.run(20, (0.0, 0.0, 0.0, 0.0), armed=False, t=t)
    assert s.pos == pytest.approx((1.0, 2.0, 10.0), abs=1e-6) and s.vel == pytest.approx((0, 0, 0), abs=1e-9)
    t_release = t
    t, s, _ = fc.run(50, (HOVER, 0.0, 0.0, 0.0), armed=True, t=t)  # released by the first armed controls
    assert s.pos == pytest.approx((1.0, 2.0, 10.0), abs=1e-5) and s.vel == pytest.approx((0, 0, 0), abs=1e-5)
    t_drop, z_drop = t, s.pos[2]
    t, s, _ = fc.run(100, (0.0, 0.0, 0.0, 0.0), armed=True, t=t)  # 0.2 s of free fall
    fall_s = (t - t_drop) * 1e-6
    assert z_drop - s.pos[2] == pytest.approx(0.5 * G * fall_s**2, rel=0.01)
    assert s.vel[2] == pytest.approx(-G * fall_s, rel=0.01)
    assert s.pos[:2] == pytest.approx((1.0, 2.0), abs=1e-6)
    c = sim.stop()
    assert c["exchanges"] == 170 and c["case_t_us"] == 150 * PERIOD
    rows = [r for _, _, r in read_messages(log, topics=["/sim/state"])]
    assert [r["t_us"] for r in rows] == [k * PERIOD for k in range(170)]
    first = next(r for r in rows if r["released"])
    assert first["t_us"] == t_release and first["case_t_us"] == 0
    assert all(r["case_t_us"] == r["t_us"] - t_release for r in rows if r["released"])
    assert all(r["applied"] == [0.0] * 4 for r in rows if not r["released"])
    assert first["applied"][0] == pytest.approx(G, rel=1e-6)  # float32 controls on the wire
    events = [r for _, _, r in read_messages(log, topics=["/sim/event"])]
    assert [e["t_us"] for e in events if e["event"] == "released"] == [t_release]


def test_lost_duplicate_stale_future_and_nan_replies(procs: list, tmp_cfg: Path) -> None:
    sim, fc = _start(procs, "--config", str(tmp_cfg))
    fc.hello()
    t, _, _ = fc.recv_state()
    t, _, sent = fc.run(5, (HOVER, 0.0, 0.0, 0.0), armed=True, t=t)
    # The reply to t is lost: simlink sends the same state again.
    t2, _, resent = fc.recv_state()
    assert t2 == t and resent == sent
    fc.reply(t, (HOVER, 0.0, 0.0, 0.0), armed=True)
    fc.reply(t, (HOVER, 0.0, 0.0, 0.0), armed=True)  # duplicate
    fc.reply(t - 2 * PERIOD, (0.0, 0.0, 0.0, 0.0), armed=True)  # stale
    fc.reply(t + 10 * PERIOD, (0.0, 0.0, 0.0, 0.0), armed=True)  # future
    t_next, _, _ = fc.next_state(t)
    assert t_next == t + PERIOD
    fc.reply(t_next, (math.nan, 0.0, 0.0, 0.0), armed=True)  # refused: the state comes again
    t_again, s, _ = fc.recv_state()
    assert t_again == t_next
    t, s, _ = fc.run(5, (HOVER, 0.0, 0.0, 0.0), armed=True, t=t_next)
    assert all(math.isfinite(v) for v in (*s.pos, *s.vel)) and s.pos[2] == pytest.approx(0.0, abs=1e-5)
    c = sim.stop()
    assert (c["duplicate"], c["stale"], c["future"], c["invalid_controls"]) == (1, 1, 1, 1)
    assert c["exchanges"] == 11 and c["resends"] >= 2


def test_garbage_does_not_break_it(procs: list, tmp_cfg: Path) -> None:
    sim, fc = _start(procs, "--config", str(tmp_cfg))
    stranger = FakeFc(sim.port)
    procs.append(stranger)
    good = plantlink.encode_controls(Encoder(1, 1), time_usec=0, controls=(0.0,) * 4, armed=False)
    corrupt = bytearray(good)
    corrupt[12] ^= 0xFF
    noise = random.Random(7).randbytes(8000)
    junk = [b"", b"\x00", b"\xfd", b"\xfe\xff", bytes(range(256)) * 4, b"\xfd" * 300, bytes(corrupt), good[:-3],
            noise, b"\xfd\x09\x00\x00\x00\x01\x01\xff\xff\xff" + bytes(11)]
    assert not any(Parser().feed(data) for data in junk)
    for data in junk:  # before any peer: no valid frame, so nobody becomes the peer
        stranger.send(data)
    fc.hello()
    t, _, _ = fc.recv_state()
    assert t == 0
    for data in junk:  # from the peer and from a stranger, mid-run
        fc.send(data)
        stranger.send(data)
    fc.send(fc.enc.encode_fields("SYSTEM_TIME", time_unix_usec=1, time_boot_ms=2))  # valid, not for the plant
    t, _, _ = fc.run(10, (0.0, 0.0, 0.0, 0.0), armed=False, t=t)
    assert t == 10 * PERIOD
    c = sim.stop()
    assert c["exchanges"] == 10 and c["peer_changes"] == 0
    assert c["bad_datagrams"] == 3 * len(junk) and c["bad_crc"] >= 3 and c["truncated"] >= 3
    assert c["other_frames"] == 1


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_leaves_a_complete_log(procs: list, tmp_path: Path, sig: int) -> None:
    log = tmp_path / "run.mcap"
    sim, fc = _start(procs, "--log", str(log), "--quiet")
    fc.hello()
    t, _, _ = fc.recv_state()
    t, _, _ = fc.run(10, (0.0, 0.0, 0.0, 0.0), armed=False, t=t)
    fc.run(40, (HOVER, 0.01, 0.0, 0.0), armed=True, t=t)  # state 50 received: 50 replies accepted
    c = sim.stop(sig)
    assert c["exchanges"] == 50 and sim.stderr().splitlines()[:-1] == [sim.wait_line("^simlink: exchanges=")]
    msgs = list(read_messages(log))
    states = [r for topic, _, r in msgs if topic == "/sim/state"]
    assert len(states) == 50 and [r["t_us"] for r in states] == [k * PERIOD for k in range(50)]
    assert {len(states[-1][k]) for k in ("state", "d", "controls", "applied")} == {12, 6, 4}
    assert states[-1]["controls"][1] == pytest.approx(0.01, rel=1e-6) and states[-1]["state"][9] > 0.0
    assert [r["event"] for topic, _, r in msgs if topic == "/sim/event"] == ["peer", "released"]


def test_a_new_flight_controller_takes_over(procs: list, tmp_cfg: Path) -> None:
    sim, fc = _start(procs, "--config", str(tmp_cfg))
    fc.hello()
    t, _, _ = fc.recv_state()
    t, _, _ = fc.run(10, (HOVER, 0.0, 0.0, 0.0), armed=True, t=t)
    fc.close()  # the fc dies without answering state t
    sim.wait_line(r"flight controller not responding for \d+\.\d s")
    fc2 = FakeFc(sim.port)
    procs.append(fc2)
    fc2.hello()
    t2, _, _ = fc2.recv_state()
    assert t2 == t  # simlink carries on where it was, with the new peer
    t2, _, _ = fc2.run(10, (HOVER, 0.0, 0.0, 0.0), armed=True, t=t2)
    assert t2 == t + 10 * PERIOD
    sim.wait_line(r"flight controller moved from 127\.0\.0\.1:\d+ to 127\.0\.0\.1:\d+")
    sim.wait_line(r"flight controller back")
    c = sim.stop()
    assert c["exchanges"] == 20 and c["peer_changes"] == 1


def _fly_scripted(procs: list, tmp_path: Path, speed: str, name: str,
                  stranger: bool = False) -> tuple[dict[int, bytes], list, float]:
    scenario = _scenario(tmp_path, (
        "initial_position_m: [0.0, 1.0, 2.0]\n"
        "disturbance:\n"
        "  - {kind: pulse, channel: z, start_s: 0.05, end_s: 0.12, amplitude: 3.0}\n"
        "  - {kind: half_sine, channel: yaw, start_s: 0.02, end_s: 0.15, amplitude: 3.0}\n"
    ))
    log = tmp_path / f"{name}.mcap"
    sim, fc = _start(procs, "--scenario", str(scenario), "--speed", speed, "--duration", "0.2", "--log", str(log))
    intruder = FakeFc(sim.port) if stranger else None
    if intruder is not None:
        procs.append(intruder)
    start = time.monotonic()  # before hello: the pacer's anchor (the first send) is later than this
    fc.hello()
    seen: dict[int, bytes] = {}
    t, _, raw = fc.recv_state()
    while True:
        assert seen.setdefault(t, raw) == raw  # a resend is the same bytes
        armed = t >= 5 * PERIOD
        u = (HOVER + 0.3 * math.sin(t * 1e-4), 2.0 * math.cos(t * 3e-5), -1.5, 0.5 * math.sin(t * 2e-5))
        if intruder is not None:  # valid controls for the state being waited for, just before fc's own reply
            intruder.reply(t, (1.0, -1.0, 1.0, -1.0), armed=True)
        fc.reply(t, u, armed=armed)
        if t == 200_000 - PERIOD:
            break
        t, _, raw = fc.next_state(t)
        elapsed = time.monotonic() - start  # state t arrived: it was sent no earlier than anchor + t / speed
    c = sim.wait_exit()  # --duration: exits by itself after 0.2 simulated seconds
    assert c["exchanges"] == 100 and c["foreign"] == (100 if stranger else 0) and c["peer_changes"] == 0
    return seen, [r for _, _, r in read_messages(log, topics=["/sim/state"])], elapsed


def test_results_do_not_depend_on_speed(procs: list, tmp_path: Path) -> None:
    fast_states, fast_log, _ = _fly_scripted(procs, tmp_path, "max", "fast")
    paced_states, paced_log, paced_s = _fly_scripted(procs, tmp_path, "2", "paced")
    assert sorted(fast_states) == [k * PERIOD for k in range(100)]
    assert paced_states == fast_states  # every datagram bit for bit
    assert paced_log == fast_log and len(fast_log) == 100  # the exact (repr) state, d, applied records
    assert any(r["d"][2] == 3.0 for r in fast_log) and any(r["d"][5] != 0.0 for r in fast_log)
    # d is the disturbance at the row's instant as its exchange samples it (what the in-process runner records
    # there): the pulse, 3 for start <= t < end, at t = case_t_us * 1e-6 (50_000 * 1e-6 is just below 0.05)
    released = [r for r in fast_log if r["released"]]
    assert [r["d"][2] for r in released] == [3.0 if 0.05 <= r["case_t_us"] * 1e-6 < 0.12 else 0.0 for r in released]
    # --speed 2 paces: state 0.198 s cannot arrive earlier than 0.099 s (wall) after the hello (a lower bound
    # that holds however slow the machine is).
    assert paced_s >= 0.198 / 2 - 1e-6


def test_a_stranger_injecting_controls_changes_nothing(procs: list, tmp_path: Path) -> None:
    clean_states, clean_log, _ = _fly_scripted(procs, tmp_path, "max", "clean")
    hit_states, hit_log, _ = _fly_scripted(procs, tmp_path, "max", "hit", stranger=True)
    assert hit_states == clean_states and hit_log == clean_log  # counted as foreign (above), bit for bit the same


def test_ground_holds_a_landed_vehicle_until_thrust_exceeds_weight(procs: list, tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, "initial_position_m: [0.0, 0.0, 0.0]\nground: true\n")
    sim, fc = _start(procs, "--scenario", str(scenario))
    fc.hello()
    t, _, _ = fc.recv_state()
    t, s, raw = fc.run(50, (0.1, 0.05, 0.0, 0.0), armed=True, t=t)  # armed, thrust below weight, a roll command
    assert s.pos == pytest.approx((0.0, 0.0, 0.0), abs=1e-6) and s.pos[2] == 0.0
    assert s.vel == (0.0, 0.0, 0.0) and s.att[:2] == (0.0, 0.0)
    sensor = Parser().feed(raw)[0].fields
    assert sensor.zacc == pytest.approx(-G, rel=1e-6)  # FRD specific force of a vehicle resting on the ground
    t, s, _ = fc.run(50, (math.atanh(1.5 * G / U_M), 0.0, 0.0, 0.0), armed=True, t=t)  # 0.1 s at 0.5 g up
    assert s.pos[2] == pytest.approx(0.5 * 0.5 * G * 0.1**2, rel=0.05) and s.vel[2] > 0.0
    sim.wait_line(r"lifted off")
    sim.stop()


def test_bad_scenario_is_refused_with_exit_code_2(tmp_path: Path) -> None:
    scenario = _scenario(tmp_path, "initial_position_m: [0.0, 0.0, -1.0]\nground: true\n")
    cmd = [sys.executable, "-m", "simlink", "--bind", "127.0.0.1:0", "--scenario", str(scenario)]
    done = subprocess.run(cmd, capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "initial_position_m[2] = -1.0: must be >= 0" in done.stderr
    bad = _scenario(tmp_path, "disturbance:\n  - {kind: pulse, channel: z, start_s: 2.0, end_s: 1.0, amplitude: 1}\n")
    done = subprocess.run([*cmd[:-1], str(bad)], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "end_s (1.0) must be greater than start_s (2.0)" in done.stderr


def test_every_reply_class_through_the_serve_loop(procs: list, tmp_path: Path) -> None:
    """simlink's one serve loop (poll, ``recvfrom_into`` into the hot path's buffer, the hot path's step or the
    general path) at ``--speed max`` with its log and GPS fixes, over a long run with each kind of reply among
    fc's: lost and NaN (each costs a resend, byte for byte), duplicate, stale, future, damaged, garbage, from a
    stranger and two replies in one datagram. Every datagram simlink sends is decoded by pymavlink (CRCs,
    HIL_SENSOR + ODOMETRY at one time, HIL_GPS when a fix is due, consecutive sequence numbers); the exit line's
    counters equal what was sent; the log holds one ``/sim/state`` record per exchange, with the controls that
    were sent."""
    cfg = tmp_path / "sim.yaml"
    cfg.write_text("link:\n  resend_timeout_ms: 300.0\n  resend_timeout_min_ms: 300.0\n", encoding="utf-8")
    scenario = _scenario(tmp_path, "initial_position_m: [0.0, 0.0, 2.0]\n"
                                   "world: {gps: {enabled: true, rate_hz: 10}}\n")
    log = tmp_path / "sim.mcap"
    sim, fc = _start(procs, "--config", str(cfg), "--scenario", str(scenario), "--log", str(log), "--quiet")
    stranger = FakeFc(sim.port)
    procs.append(stranger)
    decoder = mavlink.MAVLink(None, 1, 1)
    rng = random.Random(5)
    sent = {"duplicate": 0, "stale": 0, "future": 0, "invalid_controls": 0, "bad_datagrams": 0, "foreign": 0,
            "resends": 0}
    seqs: list[int] = []
    gps_times: list[int] = []
    controls_sent: dict[int, tuple[float, float, float, float]] = {}

    def receive(t_expected: int, last: bytes | None) -> tuple[int, bytes]:
        """The next state datagram, decoded by pymavlink: (its time, its bytes); a resend of ``last`` counted."""
        while True:
            fc.sock.settimeout(WAIT_S)
            raw = fc.sock.recv(65536)
            if raw == last:
                sent["resends"] += 1
                continue
            msgs = decoder.parse_buffer(raw) or []
            names = [m.get_type() for m in msgs]
            assert names in (["HIL_SENSOR", "ODOMETRY"], ["HIL_SENSOR", "ODOMETRY", "HIL_GPS"]), names
            assert msgs[0].time_usec == msgs[1].time_usec == t_expected
            seqs.extend(m.get_seq() for m in msgs)
            if len(msgs) == 3:
                gps_times.append(msgs[2].time_usec)
            return t_expected, raw

    def reply(t: int, k: int, c0: float | None = None) -> bytes:
        c = (0.5 + 0.05 * math.sin(0.01 * k) if c0 is None else c0, 0.01, -0.01, 0.002)
        return plantlink.encode_controls(fc.enc, time_usec=t, controls=c, armed=True)

    kinds = ["reply"] * 900  # ~350 KB of /sim/state records: past two of the log writer's 128 KiB hand-offs
    for k, kind in enumerate(["lose", "nan", "duplicate", "stale", "future", "damaged", "garbage", "foreign",
                              "double"] * 3):
        kinds[40 + 30 * k] = kind
    fc.hello()
    t, raw = receive(0, None)
    for k, kind in enumerate(kinds):
        if kind in ("lose", "nan"):
            if kind == "nan":
                fc.send(reply(t, k, math.nan))
                sent["invalid_controls"] += 1
            fc.sock.settimeout(WAIT_S)
            assert fc.sock.recv(65536) == raw  # the resend, after the fixed timeout
            sent["resends"] += 1
        elif kind == "stale":
            fc.send(reply(max(0, t - 2 * PERIOD), k))
            sent["stale"] += 1
        elif kind == "future":
            fc.send(reply(t + PERIOD, k))
            sent["future"] += 1
        elif kind == "damaged":
            bad = bytearray(reply(t, k))
            bad[12 + rng.randrange(20)] ^= 0x10  # in the payload: the CRC fails
            fc.send(bytes(bad))
            sent["bad_datagrams"] += 1
        elif kind == "garbage":
            fc.send(bytes(rng.randrange(256) for _ in range(40)))
            sent["bad_datagrams"] += 1
        elif kind == "foreign":
            stranger.send(reply(t, k))
            sent["foreign"] += 1
        if kind == "double":  # two frames, the second for the state before: stale once the first is accepted
            fc.send(reply(t, k) + reply(t - PERIOD, k))
            sent["stale"] += 1
        else:
            fc.send(reply(t, k))
        controls_sent[t] = (0.5 + 0.05 * math.sin(0.01 * k), 0.01, -0.01, 0.002)
        if kind == "duplicate":
            fc.send(reply(t, k))
            sent["duplicate"] += 1
        t, raw = receive(t + PERIOD, raw)
    c = sim.stop()
    assert c["exchanges"] == len(kinds) and c["t_us"] == len(kinds) * PERIOD
    assert {k: c[k] for k in sent} == sent
    assert c["other_frames"] == 0 and c["peer_changes"] == 0 and c["send_errors"] == c["recv_errors"] == 0
    assert all((b - a) % 256 == 1 for a, b in itertools.pairwise(seqs)), "a frame skipped or reused a sequence"
    # 10 Hz of simulated time: a fix in the first exchanged state's datagram, then every 100 ms of state time.
    assert gps_times == [PERIOD] + [k * 100_000 for k in range(1, len(kinds) * PERIOD // 100_000 + 1)]
    rows = [r for _, _, r in read_messages(log, topics=["/sim/state"])]
    assert [r["t_us"] for r in rows] == [k * PERIOD for k in range(len(kinds))]
    assert all(r["controls"] == pytest.approx(controls_sent[r["t_us"]], rel=1e-6) for r in rows)


def test_serves_on_an_inherited_socket_and_refuses_a_descriptor_that_is_not_one() -> None:
    """``--socket-fd``: the launcher binds simlink's socket and hands it over (fc then knows the port at once)."""
    listen = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listen.bind(("127.0.0.1", 0))
    port = listen.getsockname()[1]
    proc = subprocess.Popen([sys.executable, "-m", "simlink", "--socket-fd", str(listen.fileno())],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, pass_fds=(listen.fileno(),))
    listen.close()
    try:
        assert proc.stdout is not None
        assert proc.stdout.readline() == f"simlink: listening on udp://127.0.0.1:{port}\n"
    finally:
        proc.terminate()
        proc.communicate(timeout=WAIT_S)
    read_end, write_end = os.pipe()
    try:
        done = subprocess.run([sys.executable, "-m", "simlink", "--socket-fd", str(read_end)], capture_output=True,
                              text=True, pass_fds=(read_end,), timeout=120)
    finally:
        os.close(read_end)
        os.close(write_end)
    assert done.returncode == 1 and f"simlink: cannot bind --socket-fd {read_end}" in done.stderr, done.stderr
    assert "listening" not in done.stdout
