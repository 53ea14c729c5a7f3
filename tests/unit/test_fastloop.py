"""fc.fastloop (run's steady loop, compiled) == run's Python loop, over real loopback sockets.

Two FlightControllers over the same script, one with the compiled loop and one without (``fast_loop=False``:
run's Python loop, the exchange kernel on in both), each run in a thread of this process against a scripted fake
simlink (the paper's model stepped on fc's replies: a closed loop) and a GCS on loopback UDP: disarmed on the
ground, armed, a takeoff to a hold, the helix streamed on the API link (whose peer asked for ATTITUDE and
LOCAL_POSITION_NED at 50 Hz) in OFFBOARD, with damaged, truncated, non-finite, stale, repeated, GPS-bearing and
foreign plant datagrams among the states and GCS datagrams arriving mid-stream (each is read before the next
state is sent, as fc's single loop orders them). They must agree on every datagram simlink received, every
datagram each GCS link sent, the log's byte stream (what the pipe to the writer carries), every counter but
``plant_early_reads`` (whether the next state is queued already when looked for is the scheduler's) and the
vehicle's state. A second test stops a controller blocked in the compiled loop's wait through its wake-up
socket (what a signal does).
"""

from __future__ import annotations

import io
import math
import socket
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pipe_log import PipeLog
from pymavlink.dialects.v20 import common as mavlink
from reference.sim import Simulator

import fc.app
import fc.log
import fc.mavlink.assembly
from fc import fastloop
from fc.app import FlightController, Options
from fc.commander import AIRBORNE, LOITER, OFFBOARD, px4_custom_mode
from fc.config import load_config
from fc.params import ParamStore
from mavlean import Encoder, Parser
from simlink.plant import VehicleParams
from simlink.world.contact import apply_ground
from sitl_common import plantlink

pytestmark = pytest.mark.skipif(fastloop.available() is None, reason="the compiled loop needs Linux's libc")

STEP_US = 2000
WAIT_S = 10.0


def _socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


class Flight:
    """One controller in a thread, the fake simlink and GCS peers around it (their sockets), the plant model."""

    def __init__(self, tmp: Path, *, compiled: bool) -> None:
        self.sim_sock, self.stranger, self.gcs_peer, self.api_peer, self.gcs_sink = (_socket() for _ in range(5))
        self.sim_sock.settimeout(WAIT_S)
        for s in (self.gcs_peer, self.api_peer, self.gcs_sink):
            s.setblocking(False)
        config = load_config()
        store = ParamStore(config)
        opts = Options(sim=self.sim_sock.getsockname(), gcs_bind=("127.0.0.1", 0),
                       gcs_remote=self.gcs_sink.getsockname(), api_bind=("127.0.0.1", 0), api_remote=None,
                       system_id=1, log_path=tmp / f"fc{int(compiled)}.mcap", quiet=True)
        self.fc = FlightController(store.to_config(), opts, params=store, err=io.StringIO(), fast_loop=compiled)
        self.wake_r, self.wake_w = socket.socketpair()
        self.wake_r.setblocking(False)
        self.thread = threading.Thread(target=self.fc.run, kwargs={"wake": self.wake_r}, daemon=True)
        self.vp = VehicleParams()
        self.sim = Simulator(params=self.vp, physics_hz=500, compiled=True)
        self.sim.release()
        warm = Simulator(params=self.vp, physics_hz=500, compiled=True)  # compiled before fc runs (a first
        warm.step((0.0, 0.0, 0.0, 0.0))  # step that compiles would stall the flight)
        apply_ground(warm.state, warm.applied, params=self.vp)
        self.enc = Encoder(1, 200)
        self.gps_enc = Encoder(1, 200)
        self.mav = mavlink.MAVLink(None, 255, 190)
        self.parser = Parser()
        self.t = 1_000_000
        self.fc_addr: tuple[str, int] | None = None
        self.got: list[bytes] = []  # every datagram simlink received
        self.telemetry: dict[str, list[bytes]] = {"gcs": [], "api": [], "gcs_peer": []}  # what each peer got
        self.helix_t0: int | None = None
        self.rng = np.random.default_rng(7)

    # ---- the peers ------------------------------------------------------------------------------------------
    def start(self) -> None:
        self.thread.start()
        _, self.fc_addr = self.sim_sock.recvfrom(65536)  # fc's HEARTBEAT: it is up, its plant address

    def drain(self) -> None:
        for name, s in (("gcs", self.gcs_sink), ("api", self.api_peer), ("gcs_peer", self.gcs_peer)):
            while True:
                try:
                    self.telemetry[name].append(s.recv(65536))
                except BlockingIOError:
                    break

    def link_send(self, name: str, *msgs: Any) -> None:
        """``msgs`` in one datagram to the GCS (or API) link; back once fc has read it (its next state after)."""
        link = self.fc.gcs if name == "gcs" else self.fc.api
        before = link.datagrams
        (self.gcs_peer if name == "gcs" else self.api_peer).sendto(b"".join(m.pack(self.mav) for m in msgs),
                                                                   link.udp.local)
        deadline = time.monotonic() + WAIT_S
        while link.datagrams == before:
            assert time.monotonic() < deadline, "fc did not read its GCS datagram"
            time.sleep(0.0002)

    def state_datagram(self, t: int, state: tuple[float, ...] | None = None) -> bytes:
        s = self.sim.state if state is None else state
        return plantlink.encode_state(self.enc, time_usec=t, state=tuple(s), accel_enu=(0.01, -0.02, 0.03),
                                      gravity_mps2=9.81)

    def send_state(self, data: bytes, *, answered: bool = True) -> bytes | None:
        assert self.fc_addr is not None
        self.sim_sock.sendto(data, self.fc_addr)
        if not answered:
            return None
        reply = self.sim_sock.recv(65536)
        self.got.append(reply)
        return reply

    def helix_sample(self, stamp_us: int) -> Any:
        assert self.helix_t0 is not None
        tau = (stamp_us - self.helix_t0) * 1e-6
        w = 3.0
        c, s = math.cos(w * tau), math.sin(w * tau)
        return self.mav.set_position_target_local_ned_encode(
            stamp_us // 1000, 1, 1, 1, 2048, c, s, -3.0 - 0.2 * tau, -w * s, w * c, -0.2, -w * w * c, -w * w * s,
            0.0, 0.3 * tau, 0.0)

    # ---- the script -----------------------------------------------------------------------------------------
    def step(self, extra: bytes = b"") -> None:
        """One exchange at the next t, the plant stepped on fc's reply."""
        t = self.t
        if self.helix_t0 is not None and t % 20_000 == 0:
            self.link_send("api", self.helix_sample(t + 200_000))
        reply = self.send_state(self.state_datagram(t) + extra)
        while True:  # (a damaged datagram whose state frame is whole was answered too: that reply first)
            (frame,) = [f for f in self.parser.feed(reply or b"") if f.msg_id == plantlink.ID_CONTROLS]
            t_reply, controls, _armed = plantlink.decode_controls(frame)
            if t_reply == t:
                break
            assert t_reply < t
            reply = self.sim_sock.recv(65536)
            self.got.append(reply)
        self.sim.step(controls)
        self.sim.state, _ = apply_ground(self.sim.state, self.sim.applied, params=self.vp)
        self.t += STEP_US
        if self.t % 100_000 == 0:
            self.drain()

    def run(self, n: int, *, damage: bool = False) -> None:
        for k in range(n):
            if damage and k % 7 == 3:  # a damaged copy of this exchange's state first
                good = bytearray(self.state_datagram(self.t))
                kind = k % 4
                if kind == 0:
                    good[int(self.rng.integers(1, len(good)))] ^= 1 << int(self.rng.integers(0, 8))
                elif kind == 1:
                    good = good[:int(self.rng.integers(1, len(good)))]
                elif kind == 2:
                    good = bytearray(self.state_datagram(self.t, (math.nan, *self.sim.state[1:])))
                else:
                    good = bytearray(self.state_datagram(self.t - 4 * STEP_US))  # stale
                self.send_state(bytes(good), answered=False)
            if damage and k % 11 == 5:  # the state from another address: ignored (foreign)
                assert self.fc_addr is not None
                self.stranger.sendto(self.state_datagram(self.t), self.fc_addr)
            extra = b""
            if damage and k % 50 == 25:
                extra = plantlink.encode_gps(self.gps_enc, time_usec=self.t, fix_type=3, lat_deg=47.39, lon_deg=8.54,
                                             alt_m=490.0, vel_ned_mps=(0.1, 0.0, 0.0), eph_cm=80, epv_cm=120,
                                             cog_cdeg=0, satellites=10)
            self.step(extra)
            if damage and k % 13 == 6:  # the last state again: a repeat, answered from the cache
                self.send_state(self.state_datagram(self.t - STEP_US))

    def command(self, command: int, *params: float) -> None:
        p = (*params, *(0.0,) * (7 - len(params)))
        self.link_send("gcs", self.mav.command_long_encode(1, 1, command, 0, *p))

    def fly(self) -> None:
        self.start()
        for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
            self.link_send("api", self.mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id,
                                                               20_000, 0, 0, 0, 0, 0))
        self.run(300, damage=True)  # disarmed on the ground
        self.command(400, 1.0)  # arm
        self.command(22, *(math.nan,) * 7)  # NAV_TAKEOFF, then a hold at its altitude
        self.run(2300)
        v = self.fc.vehicle
        assert v.commander.mode == LOITER and v.land.state == AIRBORNE
        self.run(400, damage=True)  # the hold
        self.helix_t0 = self.t
        self.run(20)
        self.link_send("gcs", self.mav.set_mode_encode(1, 1, px4_custom_mode(*OFFBOARD)))
        self.run(800, damage=True)
        assert v.commander.offboard
        self.drain()

    def finish(self) -> dict[str, Any]:
        fcn = self.fc
        fcn.stop()
        self.wake_w.send(b"\0")
        self.thread.join(WAIT_S)
        assert not self.thread.is_alive()
        self.drain()
        stats = fcn.stats()
        early = stats.pop("plant_early_reads")
        v = fcn.vehicle
        c = v.cascade
        log = fcn.log._log  # type: ignore[union-attr]
        out = {
            "got": self.got, "telemetry": self.telemetry, "stats": stats, "status": repr(v.status()),
            "seq": fcn.plant.outbox.encoder.seq, "frames": fcn.plant.parser.frames,
            "cache": (fcn._last_t, fcn._reply, fcn._due_us), "cascade": (c._s.tobytes(), c._io.tobytes()),
            "land": (v.land.state, v.land._since_us),
            "log": (log.flushed(), bytes(log._buf), log.messages),  # flushed where the Python loop flushes
        }
        self.early = early
        self.calls = 0 if fcn.plant_loop is None else fcn.plant_loop.calls
        fcn.close()
        for s in (self.sim_sock, self.stranger, self.gcs_peer, self.api_peer, self.gcs_sink, self.wake_r,
                  self.wake_w):
            s.close()
        return out


@pytest.fixture
def flights(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> Any:
    monkeypatch.setattr(fc.log, "AsyncMcapLog", PipeLog)
    monkeypatch.setattr(fc.mavlink.assembly.time, "time", lambda: 1.8e9)  # SYSTEM_TIME's Unix time: the same
    # The wall-paced plant link (lost after 1 s without a state, HEARTBEATs to simlink while down) out of reach:
    # one HEARTBEAT at the start, whatever stalls a loaded host gives the script.
    monkeypatch.setattr(fc.app, "LINK_TIMEOUT_S", 60.0)
    monkeypatch.setattr(fc.app, "WALL_HEARTBEAT_S", 60.0)
    made: list[Flight] = []

    def make(compiled: bool) -> Flight:
        f = Flight(tmp_path, compiled=compiled)
        made.append(f)
        return f

    yield make
    for f in made:
        if f.thread.is_alive():
            f.fc.stop()
            f.wake_w.send(b"\0")
            f.thread.join(WAIT_S)


def test_compiled_loop_is_the_python_loop_on_the_wire(flights: Any) -> None:
    results = {}
    for compiled in (True, False):
        f = flights(compiled)
        assert (f.fc._loop_fns is not None) == compiled
        f.fly()
        results[compiled] = (f.finish(), f)
    (fast, ff), (slow, fs) = results[True], results[False]
    assert fast["got"] == slow["got"]  # every reply simlink received, byte for byte
    assert fast["telemetry"] == slow["telemetry"]  # every datagram of each GCS link
    assert fast["log"] == slow["log"]  # the log's pipe bytes and its message count
    assert fast["stats"] == slow["stats"]
    for key in ("status", "seq", "frames", "cache", "cascade", "land"):
        assert fast[key] == slow[key], key
    s = fast["stats"]
    assert s["foreign"] > 0 and s["bad_state"] > 0 and s["stale"] > 0 and s["repeats"] > 0
    assert s["plant_bad_crc"] > 0 and s["plant_truncated"] > 0 and s["stale_gps"] == 0
    assert s["fast_exchanges"] > 0.4 * s["states"] and s["setpoints"] >= 35
    assert len(fast["telemetry"]["api"]) > 50 and len(fast["telemetry"]["gcs"]) > 100
    assert len(fast["log"][0]) > 4 * 32 * 1024  # flushes of records the compiled loop packed
    # The compiled loop served the steady exchanges: far fewer calls than exchanges; the Python loop none.
    assert 0 < ff.calls < s["fast_exchanges"] / 3 and fs.calls == 0


def test_stop_wakes_the_compiled_wait(flights: Any, monkeypatch: pytest.MonkeyPatch) -> None:
    """Blocked in the compiled loop's wait for a state that does not come (disarmed, the kernel loaded; the
    housekeeping deadline 30 s away), a stop with the wake-up socket written (what the signal handler's wake-up
    fd does) ends the run at once."""
    monkeypatch.setattr(fc.app, "HOUSEKEEPING_S", 30.0)
    f = flights(True)
    f.start()
    f.run(20)
    loop = f.fc.plant_loop
    assert loop is not None and loop.calls > 0 and f.fc._fx_ready
    calls = loop.calls
    start = time.monotonic()
    f.fc.stop()
    f.wake_w.send(b"\0")
    f.thread.join(WAIT_S)
    assert not f.thread.is_alive() and time.monotonic() - start < 5.0
    assert loop.calls == calls or loop.calls == calls + 1
    f.finish()
