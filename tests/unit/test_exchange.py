"""fc's exchange kernel (fc.exchange) held to the general path: two FlightControllers, one with the fast path and
one without, fed the same datagrams and GCS requests over a flight (disarmed, takeoff, hold, a parameter change,
OFFBOARD, hold again, land, auto-disarm, a plant restart) with damaged, repeated, stale, foreign, non-finite and
GPS-bearing datagrams among the states. Every reply, every GCS datagram, every log byte, every counter and the
final status must be the same; the plant is the paper's model in the loop (simlink's Simulator), driven by the
general controller's replies."""

from __future__ import annotations

import io
import math
import struct
from functools import partial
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
from fc import exchange as fx
from fc.app import FlightController, Options
from fc.commander import AIRBORNE, LAND, LANDED, LOITER, OFFBOARD, TAKEOFF, LandDetector, land_step, px4_custom_mode
from fc.config import load_config
from fc.mavlink.plant import ZERO_CONTROLS
from fc.mavlink.signing import VehicleSigning, signing_timestamp
from fc.params import ParamStore
from fc.state import TASK_GENERAL, new_state
from mavlean import Encoder, Parser
from simlink.plant import VehicleParams
from simlink.world.contact import apply_ground
from sitl_common import plantlink

SIM = ("127.0.0.1", 45999)
STEP_US = 2000
GCS_PEER = ("127.0.0.1", 45998)
API_PEER = ("127.0.0.1", 45995)
UNIX_S = 1_765_000_000.0  # the signing clock of both controllers
INT_ONE = struct.unpack("<f", struct.pack("<i", 1))[0]  # PARAM_SET of an INT32 1, bytewise as PX4


class Tap:
    """A socket stand-in: what is sent is kept, what is received comes from ``inbox``."""

    def __init__(self, local: tuple[str, int]) -> None:
        self.sent: list[tuple[bytes, Any]] = []
        self.inbox: list[tuple[bytes, Any]] = []
        self.local = local

    def sendto(self, data: Any, dest: Any) -> int:
        self.sent.append((bytes(data), dest))
        return len(data)

    def recvfrom(self, _n: int) -> tuple[bytes, Any]:
        if not self.inbox:
            raise BlockingIOError
        return self.inbox.pop(0)

    def getsockname(self) -> tuple[str, int]:
        return self.local

    def close(self) -> None:
        pass


class Pair:
    """The two controllers, the plant and the clock."""

    def __init__(self, tmp: Path, signing_key: bytes | None = None) -> None:
        """``signing_key``: MAVLink 2 signing on the GCS and API links, every request signed with it."""
        self.wall = [100.0]
        self.signing_key = signing_key
        self.fcs = [self._make(tmp / f"fc{k}.mcap", fast) for k, fast in enumerate((False, True))]
        self.general, self.fast = self.fcs
        self.vp = VehicleParams()
        self.sim = Simulator(params=self.vp, physics_hz=500, compiled=True)
        self.sim.release()
        self.enc = Encoder(1, 200)
        self.gps_enc = Encoder(1, 200)
        self.mav = mavlink.MAVLink(None, 255, 190)
        if signing_key is not None:
            sig = self.mav.signing
            sig.secret_key, sig.sign_outgoing, sig.link_id = signing_key, True, 3
            sig.timestamp = signing_timestamp(UNIX_S)
        self.t = 1_000_000
        self.parser = Parser()
        self.exchanges = 0
        self.stream: tuple[float, float, float] | None = None
        self.helix_t0: int | None = None  # a helix streamed 200 ms ahead, full samples (interpolated, queued)
        self.helix_api = False  # the helix on the API link (else the GCS link)

    def _make(self, log_path: Path, fast: bool) -> FlightController:
        config = load_config()
        store = ParamStore(config)
        opts = Options(sim=SIM, gcs_bind=("127.0.0.1", 0), gcs_remote=("127.0.0.1", 45997),
                       api_bind=("127.0.0.1", 0), api_remote=None, system_id=1, log_path=log_path, quiet=True,
                       signing_key=self.signing_key)
        fcn = FlightController(store.to_config(), opts, params=store, wall_clock=lambda: self.wall[0],
                               err=io.StringIO(), fast_path=fast)
        fcn.plant.sock.close()
        fcn.plant.sock = Tap(("127.0.0.1", 0))
        for link in fcn.links:
            link.udp.sock.close()
            link.udp.sock = Tap(link.udp.local)
        fcn._housekeeping(self.wall[0])
        return fcn

    # ---- inputs ---------------------------------------------------------------------------------------------
    def datagram(self, data: bytes, addr: tuple[str, int] = SIM) -> None:
        for f in self.fcs:
            f.plant_side.data[:len(data)] = np.frombuffer(data, dtype=np.uint8)
            f.plant_side.received(len(data), addr)

    def gcs(self, msg: Any) -> None:
        data = msg.pack(self.mav)
        for f in self.fcs:
            f.gcs.udp.sock.inbox.append((data, GCS_PEER))
            f._read_gcs(f.gcs)

    def api(self, *msgs: Any) -> None:
        """``msgs`` in one datagram on the API link, from its peer."""
        data = b"".join(msg.pack(self.mav) for msg in msgs)
        for f in self.fcs:
            f.api.udp.sock.inbox.append((data, API_PEER))
            f._read_gcs(f.api)

    def housekeeping(self) -> None:
        for f in self.fcs:
            f._housekeeping(self.wall[0])

    def state_datagram(self, t: int, state: tuple[float, ...] | None = None) -> bytes:
        s = self.sim.state if state is None else state
        return plantlink.encode_state(self.enc, time_usec=t, state=tuple(s), accel_enu=(0.01, -0.02, 0.03),
                                      gravity_mps2=9.81)

    # ---- the loop -------------------------------------------------------------------------------------------
    def step(self, extra: bytes = b"") -> None:
        """One exchange at the next t: the state (plus ``extra``), the plant stepped on the general reply."""
        t = self.t
        if self.stream is not None and t % 20_000 == 0:
            x, y, z = self.stream
            self.gcs(self.mav.set_position_target_local_ned_encode(
                0, 1, 1, 1, 0b0000_1111_1111_1000, x, y, z, 0, 0, 0, 0, 0, 0, 0, 0))
        if self.helix_t0 is not None and t % 20_000 == 0:
            (self.api if self.helix_api else self.gcs)(self.helix_sample(t + 200_000))
        n_before = len(self.general.plant.sock.sent)
        self.datagram(self.state_datagram(t) + extra)
        self.exchanges += 1
        sent = self.general.plant.sock.sent
        controls = ZERO_CONTROLS
        if len(sent) > n_before:
            (frame,) = self.parser.feed(sent[-1][0])
            t_reply, controls, _armed = plantlink.decode_controls(frame)
            assert t_reply == t
        self.sim.step(controls)
        self.sim.state, _ = apply_ground(self.sim.state, self.sim.applied, params=self.vp)
        self.t += STEP_US
        self.wall[0] += 0.0005  # 4x real time
        if self.exchanges % 200 == 0:
            self.housekeeping()

    def run(self, n: int, *, damage: bool = False) -> None:
        rng = np.random.default_rng(self.exchanges)
        for k in range(n):
            if damage and k % 7 == 3:  # a damaged copy of this exchange's state first
                good = bytearray(self.state_datagram(self.t))
                kind = k % 5
                if kind == 0:
                    good[int(rng.integers(1, len(good)))] ^= 1 << int(rng.integers(0, 8))
                elif kind == 1:
                    good = good[:int(rng.integers(1, len(good)))]
                elif kind == 2:
                    good += b"\x00garbage"
                elif kind == 3:
                    good = bytearray(self.state_datagram(self.t, (math.nan, *self.sim.state[1:])))
                else:
                    good = bytearray(self.state_datagram(self.t - 4 * STEP_US))  # stale
                self.datagram(bytes(good))
            if damage and k % 11 == 5:
                self.datagram(self.state_datagram(self.t), ("127.0.0.1", 1234))  # foreign
            extra = b""
            if k % 50 == 25:  # the receiver's fixes (10 Hz): a flight with them silent lands (no global position)
                extra = plantlink.encode_gps(self.gps_enc, time_usec=self.t, fix_type=3, lat_deg=47.39, lon_deg=8.54,
                                             alt_m=490.0, vel_ned_mps=(0.1, 0.0, 0.0), eph_cm=80, epv_cm=120,
                                             cog_cdeg=0, satellites=10)
            self.step(extra)
            if damage and k % 13 == 6:  # the same state again: a repeat
                self.datagram(self.state_datagram(self.t - STEP_US))

    def helix_sample(self, stamp_us: int) -> Any:
        """SET_POSITION_TARGET_LOCAL_NED of the paper's helix (r 1 m, 3 rad/s, 0.2 m/s up) at ``stamp_us``:
        position, velocity, acceleration and yaw (NED)."""
        assert self.helix_t0 is not None
        tau = (stamp_us - self.helix_t0) * 1e-6
        w = 3.0
        c, s = math.cos(w * tau), math.sin(w * tau)
        return self.mav.set_position_target_local_ned_encode(
            stamp_us // 1000, 1, 1, 1, 2048, 1.0 + c - 1.0, s, -3.0 - 0.2 * tau, -w * s, w * c, -0.2,
            -w * w * c, -w * w * s, 0.0, 0.3 * tau, 0.0)

    def command(self, command: int, *params: float) -> None:
        p = (*params, *(0.0,) * (7 - len(params)))
        self.gcs(self.mav.command_long_encode(1, 1, command, 0, *p))

    def set_mode(self, mode: tuple[int, int]) -> None:
        self.gcs(self.mav.set_mode_encode(1, 1, px4_custom_mode(*mode)))

    # ---- the comparison -------------------------------------------------------------------------------------
    def assert_same(self) -> None:
        g, f = self.general, self.fast
        assert f.plant.sock.sent == g.plant.sock.sent
        for lg, lf in zip(g.links, f.links):
            assert lf.udp.sock.sent == lg.udp.sock.sent
        sg, sf = g.stats(), f.stats()
        assert sg.pop("fast_exchanges") == 0
        sf.pop("fast_exchanges")
        assert sf == sg
        assert repr(f.vehicle.status()) == repr(g.vehicle.status())
        fs, gs = f.plant_side, g.plant_side
        assert (fs.last_t, fs.reply, f.periodic.due_us) == (gs.last_t, gs.reply, g.periodic.due_us)
        assert f.vehicle.record["seq"] == g.vehicle.record["seq"]
        cf, cg = f.vehicle.cascade, g.vehicle.cascade
        assert np.array_equal(cf._s, cg._s) and np.array_equal(cf._io, cg._io)
        assert [d.next_us for d in (cf.pos_div, cf.att_div, cf.obs_div)] == \
            [d.next_us for d in (cg.pos_div, cg.att_div, cg.obs_div)]
        assert (f.vehicle.land.state, f.vehicle.land.since_us) == (g.vehicle.land.state, g.vehicle.land.since_us)
        assert f.vehicle.failsafe.landed_since == g.vehicle.failsafe.landed_since
        assert f.log is not None and g.log is not None
        assert f.log._log.bytes() == g.log._log.bytes()  # type: ignore[attr-defined]

    def close(self) -> None:
        for f in self.fcs:
            f.close()


@pytest.fixture
def pair(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, request: pytest.FixtureRequest) -> Any:
    monkeypatch.setattr(fc.log, "AsyncMcapLog", PipeLog)
    monkeypatch.setattr(fc.mavlink.assembly.time, "time", lambda: 1.8e9)  # SYSTEM_TIME's Unix time: the same
    # The signing time stamps of both controllers from one clock (their signed frames the same bytes).
    monkeypatch.setattr(fc.app, "VehicleSigning", partial(VehicleSigning, unix_clock=lambda: UNIX_S))
    p = Pair(tmp_path, getattr(request, "param", None))
    yield p
    p.close()


def test_fast_path_gives_the_general_paths_bytes_counters_and_state_over_a_flight(pair: Pair) -> None:
    b = pair
    b.run(300, damage=True)  # disarmed on the ground
    b.assert_same()
    disarmed_fast = b.fast.fast_exchanges
    assert disarmed_fast > 250  # the disarmed exchanges took the kernel (damaged ones did not)
    b.command(400, 1.0)  # arm
    b.command(22, *(math.nan,) * 7)  # NAV_TAKEOFF: AUTO.TAKEOFF, then a hold (AUTO.LOITER) at its altitude
    b.run(2500)
    assert b.general.vehicle.commander.mode == LOITER and b.general.vehicle.land.state == AIRBORNE
    assert b.general.vehicle.st is not None and b.general.vehicle.st.pos[2] > 2.0
    b.assert_same()
    before = b.fast.fast_exchanges
    b.run(1000, damage=True)  # the hold, with damage among the states
    b.assert_same()
    assert b.fast.fast_exchanges - before > 800
    b.gcs(b.mav.param_set_encode(1, 1, b"POS_KP_Z", 6.0, mavlink.MAV_PARAM_TYPE_REAL32))
    b.run(300, damage=True)
    b.assert_same()
    b.stream = (1.0, 0.5, -3.0)  # NED: OFFBOARD to 3 m up, 1 m north, 0.5 m east
    b.run(50)
    b.set_mode(OFFBOARD)
    b.run(700)
    assert b.general.vehicle.commander.offboard
    b.assert_same()
    b.stream = None
    b.helix_t0 = b.t  # the stream a script flies a case with: samples queued ahead, interpolated, SIM_OF_WAIT
    b.gcs(b.mav.param_set_encode(1, 1, b"SIM_OF_WAIT", INT_ONE, mavlink.MAV_PARAM_TYPE_INT32))
    assert b.general.vehicle.of_wait and b.fast.vehicle.of_wait
    before = b.fast.fast_exchanges
    b.run(1500, damage=True)
    b.gcs(b.mav.param_set_encode(1, 1, b"SIM_OF_WAIT", 0.0, mavlink.MAV_PARAM_TYPE_INT32))
    assert b.general.vehicle.commander.offboard and b.general.vehicle.of_wait is False
    assert len(b.general.vehicle.setpoints.pending) >= 8
    b.assert_same()
    assert b.fast.fast_exchanges - before > 1000
    b.set_mode(LOITER)  # a hold where the vehicle is
    b.helix_t0 = None
    b.run(500, damage=True)
    b.assert_same()
    b.set_mode(LAND)
    b.run(6000)
    assert not b.general.vehicle.commander.armed and b.general.vehicle.land.state == LANDED  # auto-disarmed
    b.run(200, damage=True)
    b.assert_same()
    b.t = 0  # simlink restarted
    b.run(200, damage=True)
    b.assert_same()
    assert b.general.plant.restarts == 1 and b.general.plant.repeats > 0 and b.general.plant.stale > 0
    assert b.general.plant.foreign > 0 and b.general.plant.bad_state > 0
    assert b.general.vehicle.gps is not None
    assert b.fast.fast_exchanges > 0.4 * b.exchanges  # the takeoff, OFFBOARD and the landing are general


@pytest.mark.parametrize("pair", [None, bytes(range(32))], ids=["unsigned", "signed"], indirect=True)
def test_setpoints_taken_while_the_kernel_flies_the_stream_give_the_general_paths_bytes(pair: Pair) -> None:
    """The helix on the API link, whose peer asked for ATTITUDE and LOCAL_POSITION_NED at 50 Hz (as a GCS script
    does): the samples join the store's ring in the record the kernel flies from, and the kernel goes on; a sample
    for now, one out of order, a refused one, one with a velocity axis, a burst of two and a stream stamped too far
    ahead still end as on the general path. Signed (MAVLink 2 signing on both links, the
    requests signed): the same, each link's telemetry its own (signed frames are not shared)."""
    b = pair
    for msg_id in (mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED, mavlink.MAVLINK_MSG_ID_ATTITUDE):
        b.api(b.mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, msg_id, 20_000, 0, 0, 0, 0, 0))
    b.run(100)
    b.command(400, 1.0)
    b.command(22, *(math.nan,) * 7)
    b.run(2200)
    b.stream = (0.0, 0.0, -3.0)
    b.run(50)
    b.set_mode(OFFBOARD)
    b.run(100)
    assert b.general.vehicle.commander.offboard
    b.stream = None
    b.helix_t0 = b.t
    b.helix_api = True
    fast = b.fast.fast_exchanges
    b.run(600)
    b.assert_same()
    assert b.fast.fast_exchanges - fast > 550
    assert b.general.api.udp.sock.sent and len(b.general.vehicle.setpoints.pending) >= 8
    assert b.fast.api.udp.sock.sent[-1][0][2] == (1 if b.signing_key else 0)  # the incompat flag: signed

    def sample(stamp_ms: int, mask: int = 2048, frame: int = 1, vx: float = 0.0) -> Any:
        return b.mav.set_position_target_local_ned_encode(stamp_ms, 1, 1, frame, mask, 0.5, 0.2, -3.0, vx, 0.0, 0.0,
                                                          0.0, 0.0, 0.0, 0.1, 0.0)

    now_ms = b.t // 1000
    b.api(sample(now_ms + 150, frame=7))  # refused (frame not supported): nothing queued
    b.run(3)
    b.api(sample(now_ms + 5))  # out of order: sorted to the queue's front, one of the kernel's slots
    b.run(30)
    b.api(sample(now_ms + 400), sample(now_ms + 420))  # two in one datagram
    b.run(30)
    b.assert_same()
    b.api(sample(0))  # stamped now (time_boot_ms 0): the queue cleared
    b.run(3)
    b.api(sample(b.t // 1000 + 3, mask=0b0000_1111_1100_0111, vx=0.3))  # by velocity, into a slot: general
    b.run(100)
    b.assert_same()
    b.api(sample(b.t // 1000 + 9_000))  # beyond STAMP_AHEAD_US: taken as now
    b.run(200)
    b.assert_same()
    assert b.general.vehicle.commander.offboard and b.general.stats()["setpoints_refused"] == 1


def test_fast_path_off_at_the_arm_tick_and_while_a_task_needs_the_general_path(pair: Pair) -> None:
    b = pair
    b.run(20)
    f = b.fast
    taken = f.fast_exchanges
    b.run(1)
    assert f.fast_exchanges == taken + 1  # disarmed: the exchange's
    b.command(400, 1.0)  # armed: the arm tick (t_arm, the cascade's reset) is the general path's
    taken = f.fast_exchanges
    b.run(1)
    assert f.fast_exchanges == taken and f.vehicle.t_arm is not None
    b.run(5)
    b.command(22, *(math.nan,) * 7)
    b.run(200)
    assert f.vehicle.commander.mode == TAKEOFF and f.vehicle.record["task"] == TASK_GENERAL  # a leg: Python's
    taken = f.fast_exchanges
    b.run(100)
    assert f.fast_exchanges == taken
    b.assert_same()


def test_land_step_is_the_land_detectors_arithmetic() -> None:
    det = LandDetector(contact_s=0.01, landed_s=0.015)
    det.reset(AIRBORNE)
    states = []
    for k in range(40):
        thrust = 1.0 if k < 30 else 9.0
        states.append(det.update(k * 1000, thrust, 9.81, (0.0, 0.0, 0.0)))
    assert states[:10] == [AIRBORNE] * 10 and states[10] != AIRBORNE and LANDED in states[:30]
    assert states[30:] == [AIRBORNE] * 10  # a thrust no longer low leaves LANDED
    assert land_step(AIRBORNE, -1, 5, 0.0, 9.81, 0.0, 0.0, 1.0, False, 0.3, 0.25, 0.5, 0.35, 1.0) == (AIRBORNE, -1)


def test_kernel_declines_what_it_does_not_take_and_changes_nothing() -> None:
    fx.warm_up()
    u8 = fx.new_arena()
    state = new_state()
    c = np.zeros(fx.C_SIZE)
    enc = Encoder(1, 200)
    good = plantlink.encode_state(enc, time_usec=10_000, state=(0.0,) * 12, accel_enu=(0, 0, 0), gravity_mps2=9.81)
    state["plant_up"] = True
    state["last_t"] = 8000
    state["due_us"] = 1 << 40

    def run(data: bytes) -> int:
        u8[:len(data)] = np.frombuffer(data, dtype=np.uint8)
        return fx.exchange(u8, len(data), c, state)

    before = state.copy()
    for bad in (good[:-1], good + b"\x00", good[:5] + bytes([good[5] ^ 1]) + good[6:],
                bytes([0xFE]) + good[1:]):
        assert run(bad) == fx.DECLINED
        assert state.tobytes() == before.tobytes()
    ret = run(good)
    assert ret >= 0 and ret >> 12 == 10_000 and ret & fx.LOGGED and not ret & (fx.ARMED | fx.DUE)
    reply = bytes(u8[fx.U8_OUT:fx.U8_OUT + ((ret >> 4) & 0xFF)])
    assert reply == plantlink.encode_controls(Encoder(0, 0, seq=0), time_usec=10_000, controls=ZERO_CONTROLS,
                                              armed=False)
    assert run(good) == fx.DECLINED  # the same t again: a repeat is the shell's
