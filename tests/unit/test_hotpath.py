"""simlink.link.hotpath (the accepted-reply path as one compiled call) == LinkServer's general path, bit for bit.

Two LinkServers over the same scenario are fed the same datagrams as ``_serve`` hands them over: one through
``on_datagram`` on the receive buffer (the hot path, and the general path for what it declines), the reference
through ``on_general`` (every datagram takes the parser, the lockstep's classification and ``World.exchange``)
- fc's replies on the ground and in the
air, held and released, with damaged, duplicate, stale, future, NaN, foreign and doubled datagrams among them,
across the noise and wind blocks' refills, a disturbance pulse and GPS fixes - and must agree after every
datagram: the state datagram's bytes, the World's float and integer state, the /sim/state records and events,
every counter.
"""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest

from mavlean import Encoder
from simlink import app
from simlink.app import LinkServer
from simlink.config import load_config, load_scenario
from simlink.link import hotpath
from sitl_common import plantlink

PEER = ("127.0.0.1", 45001)
STRANGER = ("127.0.0.1", 45002)


class RecordingLog:
    """What LinkServer hands its log, kept in order: records (bytes as the pipe carries them) and events."""

    def __init__(self) -> None:
        self.items: list[tuple] = []

    def record_channel(self, topic: str, fmt: object) -> int:
        return {"/sim/state": 0, "/sim/gps": 2}[topic]

    def channel(self, topic: str, schema: object) -> int:
        return 1

    def write_packed(self, packed: memoryview, count: int = 1) -> None:
        data, pos = bytes(packed), 0
        for _ in range(count):
            kind, channel_id, t_ns, n = struct.unpack_from("<cHqH", data, pos)
            assert kind == b"R"
            self.items.append(("state", channel_id, t_ns, data[pos + 13:pos + 13 + 8 * n]))
            pos += 13 + 8 * n
        assert pos == len(data)

    def write_record(self, channel_id: int, t_ns: int, values: tuple) -> None:
        self.items.append(("record", channel_id, t_ns, struct.pack(f"<{len(values)}d", *values)))

    def write(self, channel_id: int, t_ns: int, record: dict) -> None:
        self.items.append(("event", channel_id, t_ns, repr(sorted(record.items()))))


SCENARIOS = {
    # The default world, on the ground: held, released, lift-off and landings (the ground contact's events).
    "ideal-ground": dict(world="ideal", overrides={"ground": True}),
    # Every model the hot path takes (no compute delay: that world is the general path's), with GPS fixes and a
    # disturbance pulse (the general path over its window), in the air.
    "noisy-gps-pulse": dict(world="ideal", overrides={
        "initial_position_m": [0.0, 0.0, 2.0],
        "disturbance": [{"kind": "pulse", "channel": "z", "start_s": 0.5, "end_s": 0.6, "amplitude": 2.0}],
        "world": {"seed": 7, "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.02],
                                                      "bias_walk_sigma": [0.001, 0.001, 0.001]},
                                         "rates": {"noise_sigma": [0.02, 0.02, 0.02]},
                                         "delay_steps": 3, "dropout_prob": 0.05},
                  "actuators": {"tau_s": [0.02, 0.02, 0.02, 0.03]},
                  "wind": {"mean_mps": [3.0, 1.0, 0.0], "turbulence": "light", "altitude_m": 10.0},
                  "gps": {"enabled": True, "rate_hz": 10}}}),
    # The realistic world: a compute delay, so every exchange takes the general path (still equal).
    "realistic": dict(world="realistic", overrides={"initial_position_m": [0.0, 0.0, 2.0]}),
}


def make_server(name: str, *, log: bool) -> tuple[LinkServer, RecordingLog | None, socket.socket]:
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    rec = RecordingLog() if log else None
    server = LinkServer(config=load_config(None), scenario=load_scenario(None, **SCENARIOS[name]), sock=sock,
                        quiet=True, log=rec)  # type: ignore[arg-type]
    server.peer = PEER
    server.lockstep.heard(0.0)
    return server, rec, sock


def thrust(k: int, name: str) -> float:
    """Hover-ish thrust; on the ground hops: lift-off and landing again every 100 exchanges."""
    if name == "ideal-ground":
        return 0.9 if k % 100 < 10 else 0.0
    return 0.5 + 0.05 * math.sin(0.01 * k)


def script(name: str, count: int) -> list[tuple]:
    """(kind, k) per datagram for ``count`` exchanges: mostly fc's reply, now and then something unusual first."""
    out: list[tuple] = []
    rng = np.random.default_rng(11)
    for k in range(count):
        r = rng.integers(40)
        if r < 8:
            out.append((["damaged", "truncated", "garbage", "duplicate", "stale", "future", "nan", "foreign"][r], k))
        elif r == 8:
            out.append(("double", k))  # the reply and a duplicate in one datagram: the parser's
            continue
        out.append(("reply", k))
    return out


def datagram(kind: str, k: int, t_us: int, period_us: int, enc: Encoder, name: str, rng: np.random.Generator
             ) -> tuple[bytes, tuple]:
    armed = k >= 30  # held, unarmed, for 30 exchanges, then released
    controls = (thrust(k, name), 0.01 * math.sin(0.1 * k), -0.01, 0.002)

    def reply(t: int, c: tuple = controls) -> bytes:
        return plantlink.encode_controls(enc, time_usec=t, controls=c, armed=armed)

    if kind == "reply":
        return reply(t_us), PEER
    if kind == "damaged":
        data = bytearray(reply(t_us))
        data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
        return bytes(data), PEER
    if kind == "truncated":
        data = reply(t_us)
        return data[:int(rng.integers(1, len(data)))], PEER
    if kind == "garbage":
        return bytes(rng.integers(0, 256, int(rng.integers(1, 100)), dtype=np.uint8)), PEER
    if kind == "duplicate":
        return reply(t_us - period_us), PEER
    if kind == "stale":
        return reply(max(0, t_us - 5 * period_us)), PEER
    if kind == "future":
        return reply(t_us + period_us), PEER
    if kind == "nan":
        return reply(t_us, (math.nan, *controls[1:])), PEER
    if kind == "foreign":
        return reply(t_us), STRANGER
    assert kind == "double"
    return reply(t_us) + reply(t_us - period_us), PEER


def feed(server: LinkServer, data: bytes, addr: tuple, pending_send: bool, *, general: bool = False) -> bool:
    """What _serve does with one datagram: it lands in the receive buffer, on_datagram takes it; ``general``:
    the general path takes it, whatever it is (the reference)."""
    rx = server.hot.rx
    rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
    if general:
        return server.on_general(data, addr, pending_send)
    return server.on_datagram(len(data), addr, pending_send)


def snapshot(server: LinkServer) -> tuple:
    sim = server.sim
    return (bytes(server.state_bytes), sim.arena.tobytes(), sim.int_state.tolist(), sim.wind_block.tobytes(),
            sim.noise.block.tobytes(), server.seq, server.counters(), server.landed, server.stopping,
            server.lockstep.record.tobytes(), sim.t_us, sim.released, sim.dropped, sim.measurement, sim.state)


@pytest.mark.parametrize("log", [False, True], ids=["no-log", "log"])
@pytest.mark.parametrize("name", list(SCENARIOS))
def test_hot_path_is_the_general_path_bit_for_bit(name: str, log: bool, monkeypatch: pytest.MonkeyPatch) -> None:
    taken = []
    step = hotpath.step

    def counting(*args):  # type: ignore[no-untyped-def]
        code = step(*args)
        taken.append(code[0])
        return code

    monkeypatch.setattr(hotpath, "step", counting)
    clock = [0.0]  # the wall clock both servers read (the lockstep's RTT samples, peer silence)
    monkeypatch.setattr(app, "_monotonic", lambda: clock[0])
    monkeypatch.setattr(app.time, "monotonic", lambda: clock[0])
    hot, hot_log, hot_sock = make_server(name, log=log)
    ref, ref_log, ref_sock = make_server(name, log=log)
    try:
        # Past the noise block (1024 exchanges) and the turbulent wind block's (2048 steps) first refills.
        n_exchanges = 1100 if name == "noisy-gps-pulse" else 400
        period = hot.period_us
        rng_hot, rng_ref = np.random.default_rng(5), np.random.default_rng(5)
        enc_hot, enc_ref = Encoder(1, 1), Encoder(1, 1)
        for server in (hot, ref):
            server.lockstep.sent_state(0.5)  # _serve sends state 0 and waits for its reply
        for kind, k in script(name, n_exchanges):
            for server, enc, rng in ((hot, enc_hot, rng_hot), (ref, enc_ref, rng_ref)):
                clock[0] = 1.0 + k + 0.0001 * (1 + k % 7)
                data, addr = datagram(kind, k, server.lockstep.t_us, period, enc, name, rng)
                if feed(server, data, addr, False, general=server is ref):
                    # _serve sends the next state at once and waits for its reply (the step started that wait).
                    server.lockstep.sent_state(clock[0])
            assert snapshot(hot) == snapshot(ref), (kind, k)
        if log:
            assert hot_log is not None and ref_log is not None
            hot.events.flush()
            ref.events.flush()
            assert hot_log.items == ref_log.items
            assert sum(item[0] == "state" for item in hot_log.items) == hot.lockstep.exchanges
        counters = hot.counters()
        for key in ("duplicate", "stale", "future", "invalid_controls", "bad_datagrams", "foreign"):
            assert counters[key] > 0, key  # every unusual kind was seen (and counted alike)
        assert counters["exchanges"] > 0.9 * n_exchanges
        accepted = sum(code >= 0 for code in taken)
        if name == "realistic":
            assert accepted == 30  # the held exchanges only: with a compute delay the flight is the general path's
        else:
            assert accepted > 0.8 * counters["exchanges"]  # the hot path took the ordinary replies
        if name == "ideal-ground":
            assert any(code >= hotpath.LANDED_CHANGED for code in taken)  # landings and lift-offs on the hot path
    finally:
        for server, sock in ((hot, hot_sock), (ref, ref_sock)):
            server.close()
            sock.close()


def test_hot_path_refuses_without_changing_anything() -> None:
    """Each unusual reply returns GENERAL and leaves the World, the record and the datagram buffer alone."""
    server, _, sock = make_server("noisy-gps-pulse", log=True)
    try:
        sim, hp = server.sim, server.hot
        enc = Encoder(1, 1)
        t = server.lockstep.t_us

        def before() -> tuple:
            return (sim.arena.tobytes(), sim.int_state.tolist(), hp.values.tobytes(), hp.out.tobytes(),
                    hp.state.tobytes(), hp.log_area.tobytes())

        def code_of(data: bytes) -> int:
            hp.rx[:len(data)] = np.frombuffer(data, dtype=np.uint8)
            return hotpath.step(hp.arena, len(data), 2.0, 0)[0]

        server.lockstep.sent_state(1.0)

        unarmed = plantlink.encode_controls(enc, time_usec=t, controls=(0.5, 0.0, 0.0, 0.0), armed=False)
        armed = plantlink.encode_controls(enc, time_usec=t, controls=(0.5, 0.0, 0.0, 0.0), armed=True)
        nan = plantlink.encode_controls(enc, time_usec=t, controls=(0.5, math.nan, 0.0, 0.0), armed=False)
        cases = {
            "release": armed,
            "nan": nan,
            "other time": plantlink.encode_controls(enc, time_usec=t + 1, controls=(0.5, 0.0, 0.0, 0.0),
                                                    armed=False),
            "bad crc": unarmed[:-1] + bytes([unarmed[-1] ^ 1]),
            "two frames": unarmed + unarmed,
            "truncated": unarmed[:20],
        }
        for what, data in cases.items():
            seen = before()
            assert code_of(data) == hotpath.GENERAL, what
            assert before() == seen, what
        assert code_of(unarmed) > 0  # held and unarmed: the hot path's
        assert server.lockstep.awaiting  # unpaced, the step started the next state's wait
        server.lockstep.on_timeout(1e3)  # the peer reported lost: the first reply after is the general path's
        seen = before()
        assert code_of(plantlink.encode_controls(enc, time_usec=server.lockstep.t_us, controls=(0.5, 0.0, 0.0, 0.0),
                                                 armed=False)) == hotpath.GENERAL
        assert before() == seen
    finally:
        server.close()
        sock.close()

