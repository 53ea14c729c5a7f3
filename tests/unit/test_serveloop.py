"""simlink.serveloop (the steady serve loop, compiled) == LinkServer's Python loop, over real sockets.

Two LinkServers over the same scenario, one with the compiled loop and one without (``_loop = None``: the Python
loop of ``_serve``, with the hot path), each run in a thread of this process against the same scripted fake
flight controller on loopback UDP: fc's replies on the ground and in the air, held and released, with lost
replies (a resend), NaN controls (refused: a resend), duplicate, stale, future, damaged, garbage and foreign
datagrams and doubled replies among them, across landings, GPS fixes and log flushes. The resend timeout is
fixed (floor = ceiling) so the resends are the script's. They must agree on every datagram fc received (the
resends included), the World's state, the log's byte stream (what the pipe to the writer carries), and every
counter but ``early_reads`` (when a reply is already queued is the scheduler's). A third test stops a server
blocked in the compiled loop's wait through its wake-up socket (what a signal does).
"""

from __future__ import annotations

import math
import socket
import struct
import threading
import time

import numpy as np
import pytest
from pipe_log import PipeLog

from mavlean import Encoder
from simlink import serveloop
from simlink.app import LinkServer
from simlink.config import load_config, load_scenario
from sitl_common import plantlink
from sitl_common.logwriter import FLUSH_BYTES

pytestmark = pytest.mark.skipif(serveloop.libc_functions() is None, reason="the compiled loop needs Linux's libc")

RESEND_MS = 300.0  # fixed (floor = ceiling): a resend only where the script withholds a reply
WAIT_S = 10.0


SCENARIOS = {
    # On the ground: held, released, lift-offs and landings (the landed events end compiled calls).
    "ground": dict(world="ideal", overrides={"ground": True}),
    # In the air with noise, wind and GPS fixes (each fix ends a compiled call: Python appends it).
    "gps": dict(world="ideal", overrides={
        "initial_position_m": [0.0, 0.0, 2.0],
        "world": {"seed": 3, "sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.02]}},
                  "wind": {"mean_mps": [2.0, 1.0, 0.0], "turbulence": "light", "altitude_m": 10.0},
                  "gps": {"enabled": True, "rate_hz": 10}}}),
}
KINDS = ["lose", "nan", "duplicate", "stale", "future", "damaged", "garbage", "foreign", "double"]


def script(count: int) -> list[str]:
    """What fc does with each state: mostly answer it, now and then something unusual (each kind at least once)."""
    rng = np.random.default_rng(4)
    out = ["reply"] * count
    for k, kind in enumerate(KINDS):
        out[40 + 25 * k] = kind
    for k in rng.choice(np.arange(300, count), size=12, replace=False):
        out[int(k)] = KINDS[2 + int(rng.integers(len(KINDS) - 2))]  # not lose / nan: each costs a resend wait
    return out


class FakeFc:
    """fc's side of the link, scripted; ``log`` keeps every datagram it received."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(WAIT_S)
        self.stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.stranger.bind(("127.0.0.1", 0))

    def close(self) -> None:
        self.sock.close()
        self.stranger.close()

    def fly(self, server_addr: tuple, kinds: list[str], name: str) -> list[bytes]:
        enc = Encoder(1, 1)
        rng = np.random.default_rng(9)
        got: list[bytes] = []
        send = self.sock.sendto

        def reply(t: int, k: int, c0: float | None = None) -> bytes:
            thrust = (0.9 if k % 100 < 10 else 0.0) if name == "ground" else 0.5 + 0.05 * math.sin(0.01 * k)
            return plantlink.encode_controls(enc, time_usec=t, controls=(thrust if c0 is None else c0, 0.01, -0.01,
                                                                        0.002), armed=k >= 30)

        send(reply(0, 0), server_addr)  # hello: any valid frame makes fc the peer
        for k, kind in enumerate(kinds):
            data = self.sock.recv(65536)
            got.append(data)
            t = struct.unpack_from("<Q", data, 10)[0]  # HIL_SENSOR's time_usec: the datagram's first frame
            if kind in ("lose", "nan"):
                if kind == "nan":
                    send(reply(t, k, math.nan), server_addr)
                again = self.sock.recv(65536)  # the resend, after the (fixed) timeout
                assert again == data
                got.append(again)
            elif kind == "stale":
                send(reply(max(0, t - 4000), k), server_addr)
            elif kind == "future":
                send(reply(t + 2000, k), server_addr)
            elif kind == "damaged":
                bad = bytearray(reply(t, k))
                bad[int(rng.integers(len(bad)))] ^= 0x10
                send(bytes(bad), server_addr)
            elif kind == "garbage":
                send(bytes(rng.integers(0, 256, 40, dtype=np.uint8)), server_addr)
            elif kind == "foreign":
                self.stranger.sendto(reply(t, k), server_addr)
            if kind == "double":
                send(reply(t, k) + reply(t - 2000, k), server_addr)  # the parser's: two frames
            else:
                send(reply(t, k), server_addr)
            if kind == "duplicate":
                send(reply(t, k), server_addr)
        got.append(self.sock.recv(65536))  # the state after the last reply
        return got


def serve(name: str, *, compiled: bool, log: bool, busy_poll: bool, fc: FakeFc, kinds: list[str]) -> tuple:
    config = load_config(None, overrides={"link": {"resend_timeout_ms": RESEND_MS,
                                                   "resend_timeout_min_ms": RESEND_MS}})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    rec = PipeLog("sim.mcap") if log else None
    server = LinkServer(config=config, scenario=load_scenario(None, **SCENARIOS[name]), sock=sock, quiet=True,
                        log=rec, busy_poll=busy_poll)
    if not compiled:
        server._loop = None
    assert (server._loop is not None) == compiled
    thread = threading.Thread(target=server.run, daemon=True)
    thread.start()
    try:
        got = fc.fly(sock.getsockname(), kinds, name)
    finally:
        server.stop()
        server._wake_w.send(b"\0")
        thread.join(WAIT_S)
    assert not thread.is_alive()
    sim = server.sim
    counters = server.counters()
    counters.pop("early_reads")
    result = (got, sim._f.tobytes(), sim._iv.tolist(), counters, server.landed, server.encoder.seq,
              None if rec is None else (rec.bytes(), rec.messages), server.parser.frames, server._state_bytes)
    server.close()
    sock.close()
    return result, server


@pytest.mark.parametrize(("name", "log", "busy_poll"), [("ground", True, False), ("gps", True, True),
                                                       ("ground", False, True)],
                         ids=["ground-log-pinned", "gps-log-spin", "ground-nolog-spin"])
def test_compiled_loop_is_the_python_loop_on_the_wire(name: str, log: bool, busy_poll: bool) -> None:
    kinds = script(900)  # > 2 FLUSH_BYTES of records
    fc = FakeFc()
    try:
        (compiled, server), (python, _) = (serve(name, compiled=c, log=log, busy_poll=busy_poll, fc=fc,
                                                 kinds=kinds) for c in (True, False))
    finally:
        fc.close()
    assert compiled[0] == python[0]  # every datagram fc received, resends included, byte for byte
    assert compiled[1:] == python[1:]  # world state, counters, landed, encoder, log bytes, frames, state bytes
    c = compiled[3]
    assert c["resends"] == 2 and c["invalid_controls"] == 1 and c["foreign"] >= 1 and c["bad_datagrams"] >= 1
    assert c["duplicate"] >= 2 and c["stale"] >= 1 and c["future"] >= 1 and c["other_frames"] == 0
    assert c["exchanges"] == len(kinds)
    # The compiled loop served the steady exchanges: far fewer calls than exchanges.
    assert 0 < server.loop_calls < c["exchanges"] / 4
    if log:
        assert compiled[6][1] > c["exchanges"]  # a record per exchange, and the events
        assert len(compiled[6][0]) > 2 * FLUSH_BYTES  # the pipe got flushes from the compiled loop's records


def test_stop_wakes_the_compiled_wait() -> None:
    """Blocked in the compiled loop's wait for a reply that does not come (the resend 10 s away), a stop with
    the wake-up socket written (what the signal handler's wake-up fd does) ends the run at once."""
    config = load_config(None, overrides={"link": {"resend_timeout_ms": 10_000.0,
                                                   "resend_timeout_min_ms": 10_000.0, "peer_timeout_s": 60.0}})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    fc = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    fc.bind(("127.0.0.1", 0))
    fc.settimeout(WAIT_S)
    server = LinkServer(config=config, scenario=load_scenario(None), sock=sock, quiet=True, busy_poll=False)
    thread = threading.Thread(target=server.run, daemon=True)
    try:
        thread.start()
        fc.sendto(plantlink.encode_controls(Encoder(1, 1), time_usec=0, controls=(0.0,) * 4, armed=False),
                  sock.getsockname())
        fc.recv(65536)  # state 0: the server is now waiting for its reply
        deadline = time.monotonic() + WAIT_S
        while server.loop_calls == 0 and time.monotonic() < deadline:
            time.sleep(0.001)
        assert server.loop_calls == 1  # in the compiled loop, awaiting the reply
        start = time.monotonic()
        server.stop()
        server._wake_w.send(b"\0")
        thread.join(WAIT_S)
        assert not thread.is_alive() and time.monotonic() - start < 2.0
        assert server.lockstep.resends == 0 and server.counters()["exchanges"] == 0
    finally:
        server.close()
        sock.close()
        fc.close()
