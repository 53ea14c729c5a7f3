"""simlink.link.fastlink (the compiled state datagram) == the Python reference path, byte for byte."""

from __future__ import annotations

import math
import socket
import struct

import numpy as np
import pytest
from reference.link import measured_fields, world_datagram

from mavlean import Encoder, Parser
from simlink.app import LinkServer
from simlink.config import load_config, load_scenario
from simlink.link import fastlink
from simlink.link.fastlink import DATAGRAM_BYTES, SCRATCH_F32, write_datagram
from simlink.world import kernel as wk
from sitl_common import plantlink


def reference(meas, x, u, dist, wind, damping, gravity, supported, dropped, t_us, seq, sysid, compid) -> bytes:
    """What simlink sent before the compiled path: measured_fields + encode_state_fields with an Encoder."""
    d = (0.0,) * 6 if supported else (float(dist[0] + damping[0] * wind[0]), float(dist[1] + damping[1] * wind[1]),
                                      float(dist[2] + damping[2] * wind[2]), float(dist[3]), float(dist[4]),
                                      float(dist[5]))
    fields = measured_fields(tuple(meas.tolist()), tuple(x.tolist()), tuple(u.tolist()), d,
                             damping=tuple(damping.tolist()), gravity_mps2=gravity, supported=supported)
    return plantlink.encode_state_fields(Encoder(sysid, compid, seq=seq), t_us, fields, dropped)


class StateDatagram:
    """The buffers ``write_datagram`` writes: ``out`` and its float32 scratch."""

    def __init__(self) -> None:
        self.out = np.zeros(DATAGRAM_BYTES, dtype=np.uint8)
        self.scratch = np.zeros(SCRATCH_F32, dtype=np.float32)


def compiled(dg: StateDatagram, meas, x, u, dist, wind, damping, gravity, supported, dropped, t_us, seq, sysid,
             compid) -> int:
    s = np.full(wk.S_SIZE, 1e300)  # the world's float state; what is not read is poison
    s[wk.S_MEAS:wk.S_MEAS + 12] = meas
    s[wk.S_X:wk.S_X + 12] = x
    s[wk.S_APPLIED:wk.S_APPLIED + 4] = u
    return write_datagram(dg.out, dg.scratch, dg.scratch.view(np.uint8), s, dist, wind, damping, gravity, supported,
                          dropped, t_us, seq, sysid, compid)


def random_case(rng: np.random.Generator, k: int) -> tuple:
    meas = rng.normal(0.0, [1.0, 10.0, 100.0, 1e4][k % 4], 12)
    x = meas + rng.normal(0.0, 0.01, 12)
    if k % 7 == 0:
        meas[rng.integers(12)] = 0.0  # exact zeros: truncation of the payload's tail
        meas[:] = 0.0 if k % 14 == 0 else meas
    if k % 11 == 0:
        meas[rng.integers(12)] = rng.choice([math.nan, math.inf, -math.inf])
    u = rng.normal(0.0, 5.0, 4)
    dist = rng.normal(0.0, 0.5, 6)
    wind = rng.normal(0.0, 3.0, 3)
    damping = rng.uniform(0.0, 0.3, 6)
    return (meas, x, u, dist, wind, damping, float(rng.uniform(1.0, 20.0)), bool(k % 5 == 0), bool(k % 3 == 0),
            int(rng.integers(0, 2**63)) if k % 2 else 2000 * k, int(rng.integers(256)), int(rng.integers(256)),
            int(rng.integers(256)))


def test_state_datagram_is_the_reference_bytes_on_random_inputs() -> None:
    rng = np.random.default_rng(3)
    dg = StateDatagram()
    for k in range(600):
        case = random_case(rng, k)
        n = compiled(dg, *case)
        assert n > 0
        assert dg.out[:n].tobytes() == reference(*case), k


def test_state_datagram_parses_as_two_valid_frames_with_consecutive_seq() -> None:
    rng = np.random.default_rng(4)
    dg = StateDatagram()
    case = list(random_case(rng, 1))
    case[10] = 255  # the second frame's seq wraps to 0
    n = compiled(dg, *case)
    parser = Parser(hot_ids=(plantlink.ID_STATE, plantlink.ID_SENSOR))
    frames = parser.feed(dg.out[:n].tobytes())
    assert [(f.msg_id, f.seq) for f in frames] == [(plantlink.ID_SENSOR, 255), (plantlink.ID_STATE, 0)]
    assert parser.garbage_bytes == 0 and parser.bad_crc == 0
    assert frames[1].fields.time_usec == case[9]
    assert frames[1].fields.quality == (-1 if case[8] else 0)


@pytest.mark.parametrize("big", [4e38, -1e39, 1e300])
def test_a_value_beyond_float32_is_refused_as_struct_refuses_it(big: float) -> None:
    rng = np.random.default_rng(5)
    case = list(random_case(rng, 1))
    case[0] = case[0].copy()
    case[0][0] = big  # the measured x: ODOMETRY's north... (through state_fields, still far beyond float32)
    assert compiled(StateDatagram(), *case) == -1
    with pytest.raises(OverflowError, match=fastlink.OVERFLOW):  # what the sender raises on -1
        reference(*case)



def replies(rng: np.random.Generator, count: int) -> list[bytes]:
    out = []
    for k in range(count):
        enc = Encoder(int(rng.integers(256)), int(rng.integers(256)), seq=int(rng.integers(256)))
        controls = tuple(float(v) for v in rng.uniform(-1.0, 1.0, 4))
        if k % 4 == 0:  # trailing zeros: truncated payloads (disarmed: the mode byte is zero too)
            keep = int(rng.integers(4))
            controls = controls[:keep] + (0.0,) * (4 - keep)
        if k % 13 == 0:
            controls = (math.nan, *controls[1:])
        out.append(plantlink.encode_controls(enc, time_usec=int(rng.integers(0, 2**63)), controls=controls,
                                             armed=bool(k % 2)))
    return out


def read_controls(data: bytes) -> tuple | None:
    """``fastlink.controls_frame`` of one datagram as the general path takes it: ``(t_us, controls, armed)`` or
    None (the parser's datagram)."""
    scratch = np.zeros(8, dtype=np.float32)
    ok, t_us, c0, c1, c2, c3, armed = fastlink.controls_frame(data, len(data), scratch, scratch.view(np.uint8))
    return (int(t_us), (c0, c1, c2, c3), armed) if ok else None


def check_reply(datagram: bytes) -> None:
    parser = Parser(hot_ids=(plantlink.ID_CONTROLS,))
    frames = parser.feed(datagram)
    got = read_controls(datagram)
    if got is None:
        return  # the parser's datagram: LinkServer gives it to the parser
    # Fast path only for what the parser reads as exactly one controls frame and nothing else.
    assert [f.msg_id for f in frames] == [plantlink.ID_CONTROLS]
    assert parser.garbage_bytes == 0
    assert repr(got) == repr(plantlink.decode_controls(frames[0]))


def test_controls_frame_is_the_parsers_decode_on_fcs_replies() -> None:
    rng = np.random.default_rng(21)
    for datagram in replies(rng, 400):
        assert read_controls(datagram) is not None
        check_reply(datagram)


def test_controls_frame_leaves_every_damaged_reply_to_the_parser_or_reads_it_identically() -> None:
    rng = np.random.default_rng(22)
    good = replies(rng, 100)
    seen_fast = 0
    for k in range(2000):
        data = bytearray(good[k % len(good)])
        kind = k % 5
        if kind == 0:
            data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
        elif kind == 1:
            del data[int(rng.integers(1, len(data))):]
        elif kind == 2:
            data += bytes(rng.integers(0, 256, int(rng.integers(1, 12)), dtype=np.uint8))
        elif kind == 3:
            data[2] = 1  # signed flag (no signature: the parser calls it truncated or a bad CRC)
        else:
            data += good[(k + 1) % len(good)]  # two replies in one datagram
        seen_fast += read_controls(bytes(data)) is not None
        check_reply(bytes(data))
    assert seen_fast == 0  # every kind of damage above leaves the fast path


@pytest.mark.parametrize("world", ["ideal", "realistic"])
def test_linkserver_sends_the_reference_bytes_while_the_world_flies(world: str) -> None:
    """LinkServer.general.encode (the compiled datagram over World.sensor_inputs) against the reference encoding of the
    World's tuples (tests/reference/link.py) for every exchange of a short flight: held, released, wind, drops."""
    config = load_config(None)
    scenario = load_scenario(None, world=world)
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        server = LinkServer(config=config, scenario=scenario, sock=sock, quiet=True)
        try:
            rng = np.random.default_rng(31)
            t = 0
            for k in range(400):
                armed = k >= 20
                controls = (0.5 + 0.05 * float(rng.normal()), *(0.02 * rng.normal(size=3)).tolist())
                server.sim.exchange(controls, armed)
                t += server.period_us
                seq = server.seq  # the link's sequence number (the encoder's is the GPS fixes')
                fast_bytes = bytes(server.hot.out[:server.general.encode(t)])
                server.encoder.seq = seq
                assert fast_bytes == world_datagram(server.sim, server.encoder, t, landed=server.landed,
                                                    gravity_mps2=config.vehicle.gravity_mps2), k
        finally:
            server.close()


class RecordingLog:
    """What LinkServer hands its log, kept: (t_ns, the record's bytes as the pipe carries them)."""

    def __init__(self) -> None:
        self.records: list[tuple[int, bytes]] = []

    def record_channel(self, topic: str, fmt: object) -> int:
        return 0 if topic == "/sim/state" else 2

    def channel(self, topic: str, schema: object) -> int:
        return 1

    def write_packed(self, packed: memoryview, count: int = 1) -> None:
        """Records as the pipe carries them: ``b"R" u16 channel i64 t_ns u16 count`` and the float64 values."""
        data, pos = bytes(packed), 0
        for _ in range(count):
            kind, channel_id, t_ns, n = struct.unpack_from("<cHqH", data, pos)
            assert kind == b"R" and channel_id == 0
            pos += 13
            self.records.append((t_ns, data[pos:pos + 8 * n]))
            pos += 8 * n
        assert pos == len(data)

    def write_record(self, channel_id: int, t_ns: int, values: tuple) -> None:
        assert channel_id != 0  # /sim/state comes packed (write_packed); the GPS's own records come here

    def write(self, channel_id: int, t_ns: int, record: dict) -> None:
        pass


@pytest.mark.parametrize("world", ["ideal", "realistic"])
def test_state_records_are_the_tuples_of_the_worlds_properties(world: str) -> None:
    """LinkServer's /sim/state records (simlink.link.fastlink.record_before / record_after over the world's arrays)
    against the tuple built from a second, identical World's properties, byte for byte, held and released."""
    config = load_config(None)
    # A pulse in z from 0.1 s of case time on: the injected disturbance is in the records too.
    scenario = load_scenario(None, world=world, overrides={"disturbance": [
        {"kind": "pulse", "channel": "z", "start_s": 0.1, "end_s": 0.3, "amplitude": 3.0}]})
    log = RecordingLog()
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sock:
        sock.bind(("127.0.0.1", 0))
        server = LinkServer(config=config, scenario=scenario, sock=sock, quiet=True, log=log)  # type: ignore[arg-type]
        twin = LinkServer(config=config, scenario=scenario, sock=sock, quiet=True).sim
        try:
            rng = np.random.default_rng(32)
            expected = []
            for k in range(300):
                t_us = k * server.period_us
                armed = k >= 30
                controls = (0.5 + 0.05 * float(rng.normal()), *(0.02 * rng.normal(size=3)).tolist())
                if armed and not twin.released:
                    twin.release(controls)
                case_t, released = twin.t_us, twin.released
                landed = twin.landed
                state = twin.state
                seen = (*twin.measurement, *twin.wind_now(), int(twin.dropped))
                env = np.zeros((twin.n_steps, 6))
                twin.exchange(controls, armed, env=env)
                before = (*state, *env[0].tolist())
                applied = twin.applied if released else (0.0,) * 4
                values = (t_us, case_t, released, landed, *before, *controls, *applied, *seen)
                expected.append((t_us * 1000, struct.pack(f"<{len(values)}d", *values)))
                server.exchange(t_us, controls, armed)
            server.events.flush()
            assert log.records == expected
            assert any(struct.unpack_from("<d", r, 8 * 18)[0] != 0.0 for _, r in log.records)  # d_z seen
        finally:
            server.close()
