"""The log-writer child's cost per record, with and without the Foxglove channels it derives.

    python bench/bench_logwriter.py [--seconds 30] [--repeat 5] [--writer foxglove|mcap]
                                    [--compression lz4|zstd|none] [--chunk-kib 256]

Builds the byte stream a flight's processes send their writers (``--seconds`` of simulated flight: one
``/sim/state`` and one ``/fc/tick`` record per 2 ms exchange, the vehicle flying a helix so trails and the
reference path grow), then runs ``sitl_common.logwriter.serve`` on it in this process, alternately with the
Foxglove channels off (``SITL_FOXGLOVE_LOGS=0``, the baseline), in the file, and in the file and live (datagrams
to a local socket nobody reads). Prints the best of ``--repeat`` per mode in microseconds of CPU per record and
the ratio to the baseline. This is the work the writers do on the CPUs away from the lockstep pair; the pair
itself does the same with or without Foxglove (it packs the same records).
"""

from __future__ import annotations

import argparse
import io
import math
import os
import socket
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from fc.log import TICK_FORMAT
from simlink.link.fastlink import STATE_FORMAT
from sitl_common import foxglove_out, logwriter
from sitl_common.mcaplog import CHUNK_BYTES, COMPRESSION, WRITERS, CompressionType, RecordFormat

_FC_WIDTH = TICK_FORMAT.width


def stream(fmt: RecordFormat, topic: str, records: list[tuple[float, ...]]) -> bytes:
    """What an ``AsyncMcapLog`` writes into the pipe for ``records`` on one channel of ``fmt``."""
    out = bytearray(logwriter.channel_bytes(0, topic, fmt.schema, fmt))
    for k, values in enumerate(records):
        out += logwriter.record_bytes(0, k * 2_000_000, fmt, values)
    return bytes(out)


def helix(k: int) -> tuple[float, float, float, float]:
    t = k * 0.002
    return math.cos(0.5 * t), math.sin(0.5 * t), 0.2 * t, 0.5 * t


def sim_records(n: int) -> list[tuple[float, ...]]:
    out = []
    for k in range(n):
        x, y, z, psi = helix(k)
        head = (k * 2000, k * 2000, 1, 0, x, y, z, 0.01, -0.01, psi, *(0.1,) * 6, *(0.0,) * 6, *(0.25,) * 4,
                *(9.8,) * 4)
        out.append((*head, *(0.0,) * (STATE_FORMAT.width - len(head))))  # the rest (the world's fields): zeros
    return out


def fc_records(n: int) -> list[tuple[float, ...]]:
    out = []
    for k in range(n):
        x, y, z, psi = helix(k)
        meas = (x, y, z, 0.1, 0.1, 0.1, 0.01, -0.01, psi, 0.0, 0.0, 0.0)
        sp = (x + 0.01, y, z, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, psi, 0.0)
        head = (k * 2000, k * 2000, 1, *meas, *sp, *(0.1,) * 8, *(0.2,) * 18)
        out.append((*head, *(0.0,) * (_FC_WIDTH - len(head))))
    return out


def run(data: bytes, env: dict[str, str | None], live: foxglove_out.LiveSender | None, *, writer: str,
        compression: CompressionType, chunk_size: int) -> float:
    """CPU seconds of one ``serve`` over ``data``."""
    saved = {k: os.environ.get(k) for k in env}
    for k, v in env.items():
        if v is None:
            os.environ.pop(k, None)
        else:
            os.environ[k] = v
    try:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.process_time()
            logwriter.serve(str(Path(tmp) / "bench.mcap"), io.BufferedReader(io.BytesIO(data)), live=live,
                            writer=writer, compression=compression, chunk_size=chunk_size)
            return time.process_time() - t0
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--seconds", type=float, default=30.0, help="simulated seconds of records")
    parser.add_argument("--repeat", type=int, default=5, help="runs per mode; the best counts")
    parser.add_argument("--writer", choices=WRITERS, default=logwriter.WRITER, help="the MCAP writer (McapLog)")
    parser.add_argument("--compression", choices=[c.name.lower() for c in CompressionType],
                        default=COMPRESSION.name.lower(), help="chunk compression")
    parser.add_argument("--chunk-kib", type=int, default=CHUNK_BYTES // 1024, help="chunk size (uncompressed)")
    args = parser.parse_args()
    options = {"writer": args.writer, "compression": CompressionType[args.compression.upper()],
               "chunk_size": args.chunk_kib * 1024}
    n = round(args.seconds * 500)
    streams = {"/sim/state": stream(STATE_FORMAT, "/sim/state", sim_records(n)),
               "/fc/tick": stream(TICK_FORMAT, "/fc/tick", fc_records(n))}
    sink = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sink.bind(("127.0.0.1", 0))
    address = f"127.0.0.1:{sink.getsockname()[1]}"
    modes = {"off": ({foxglove_out.LOGS_ENV: "0"}, False), "logs": ({foxglove_out.LOGS_ENV: None}, False),
             "logs+live": ({foxglove_out.LOGS_ENV: None, foxglove_out.LIVE_PREFIX_ENV: ""}, True)}
    print(f"{n} records per channel ({args.seconds:g} s simulated), writer {args.writer}, {args.compression} "
          f"chunks of {args.chunk_kib} KiB, best of {args.repeat}:")
    for topic, data in streams.items():
        best: dict[str, float] = {m: math.inf for m in modes}
        for _ in range(args.repeat):
            for mode, (env, with_live) in modes.items():
                live = foxglove_out.LiveSender(address) if with_live else None
                best[mode] = min(best[mode], run(data, env, live, **options))
                if live is not None:
                    live.close()
                while True:  # nobody reads the sink: empty it between runs, it is not the writer's cost
                    sink.setblocking(False)
                    try:
                        sink.recv(65536)
                    except BlockingIOError:
                        break
        base = best["off"]
        print(f"  {topic}: " + ", ".join(f"{m} {best[m] / n * 1e6:.1f} us/record ({best[m] / base:.2f}x)"
                                         for m in modes))
    sink.close()


if __name__ == "__main__":
    main()
