"""fc's telemetry per exchange, amortised: the status snapshots, the streams' schedule and the encoding of every
due message of both GCS links, as ``fc.app``'s ``_after_tick`` does it, in-process (no sockets).

    python bench/bench_telemetry.py [--seconds 20] [--repeat 3]

The core (``fc.vehicle.Vehicle``) holds one plant state (an ODOMETRY frame decoded as fc decodes it) and flies
nothing; the GCS link streams ``GCS_RATES_HZ``, the API link ``API_RATES_HZ`` with ATTITUDE and
LOCAL_POSITION_NED set to 50 Hz a few exchanges apart (what ``Vehicle.fly`` asks for), 500 exchanges per
simulated second. Prints CPU time
per exchange and per message (best of ``--repeat``); under ``valgrind --tool=callgrind`` the difference of two
``--seconds`` gives instructions per exchange.
"""

from __future__ import annotations

import argparse
import time
from types import SimpleNamespace
from typing import Any

from fc.config import load_config
from fc.mavlink import telemetry as tm
from fc.mavlink.assembly import stream_frame
from fc.mavlink.telemetry import API_RATES_HZ, GCS_RATES_HZ, Outbox, Streams
from fc.vehicle import Vehicle
from mavlean import Encoder, Parser
from mavlean.codec import MSG_ID_ODOMETRY
from sitl_common import plantlink

EXCHANGE_US = 2000
STATE = (0.5, -1.0, 2.0, 0.1, -0.2, 0.3, 0.05, -0.02, 0.4, 0.01, 0.02, -0.03)


def core(t_us: int) -> Vehicle:
    """A core with one plant state at ``t_us`` (home set, estimate valid)."""
    v = Vehicle(load_config())
    gram = plantlink.encode_state(Encoder(1, 200), time_usec=t_us, state=STATE, accel_enu=(0.0, 0.0, 0.0),
                                  gravity_mps2=9.81)
    (frame,) = [f for f in Parser(hot_ids=(MSG_ID_ODOMETRY,)).feed(gram) if f.msg_id == MSG_ID_ODOMETRY]
    v.plant_link(True, first=True)
    v.on_state(t_us, plantlink.decode_state(frame), frame.fields)
    v.take_replies()
    return v


def links() -> list[Any]:
    """The two GCS links as ``stream_frame`` sees them, with their schedules."""
    gcs = SimpleNamespace(name="gcs", outbox=Outbox(1), system_id=1, malformed=0, streams=Streams(GCS_RATES_HZ))
    api = SimpleNamespace(name="api", outbox=Outbox(1), system_id=1, malformed=0, streams=Streams(API_RATES_HZ))
    return [gcs, api]


#: Exchange index -> the API stream fly() sets to 50 Hz then (its two SET_MESSAGE_INTERVAL, a round trip apart).
FLY_INTERVALS = {3: tm.LOCAL_POSITION_NED, 7: tm.ATTITUDE}


def run(seconds: float, t0_us: int = 2_000_000) -> tuple[float, int, int]:
    """(CPU seconds, messages, datagrams) of ``seconds`` of telemetry ticks."""
    v = core(t0_us)
    ls = links()
    n = round(seconds * 1e6 / EXCHANGE_US)
    messages = grams = 0
    c0 = time.process_time()
    for k in range(n):
        t = t0_us + k * EXCHANGE_US
        v.t_now = t
        if k in FLY_INTERVALS:
            ls[1].streams.set_interval(FLY_INTERVALS[k], 20_000)
        status = None
        for link in ls:  # fc.app's _after_tick
            due = link.streams.due(t)
            if due:
                if status is None:
                    status = v.status()
                data = b"".join([stream_frame(status, link, msg_id, links=ls) for msg_id in due])
                messages += len(due)
                grams += bool(data)
    return time.process_time() - c0, messages, grams


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    best = None
    for _ in range(max(1, args.repeat)):
        cpu, messages, grams = run(args.seconds)
        best = cpu if best is None else min(best, cpu)
    assert best is not None
    exchanges = args.seconds * 1e6 / EXCHANGE_US
    print(f"{args.seconds:g} s: {messages} messages in {grams} datagrams on the two links; "
          f"{best / exchanges * 1e6:.2f} us CPU per exchange, {best / messages * 1e6:.2f} us per message")


if __name__ == "__main__":
    main()
