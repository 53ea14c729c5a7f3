"""Log download speed from a running stack, and what it costs the lockstep and the telemetry.

    python bench/bench_log_download.py [--mbytes 2] [--speeds 1,max]

A stack on the ground (simlink + fc, free ports, fc's logs in a scratch directory that also holds a log file of
``--mbytes`` MB of random bytes); a ground station on fc's GCS link (mavlean's parser, ATTITUDE and LOG_DATA
decoded in it: the client is not the bottleneck). Per speed: for as long as the download takes, first without a
download (the baseline, same run), then downloading the file whole (LOG_REQUEST_DATA ofs 0, count 0xFFFFFFFF,
gaps re-requested): wall time, simulated time (ATTITUDE ``time_boot_ms``), kB/s of each, ATTITUDE messages per
simulated second (the GCS link streams it at 50 Hz), simulated seconds per wall second (the lockstep's pace).
"""

from __future__ import annotations

import argparse
import re
import socket
import tempfile
import time
from pathlib import Path

import numpy as np

from fc.mavlink.log_download import CHUNK_BYTES, TO_END
from gcs_scripts.station.launch import Stack
from mavlean import Encoder, Parser, get_layout

_ATTITUDE = get_layout("ATTITUDE").msg_id
_LOG_DATA = get_layout("LOG_DATA").msg_id
_LOG_ENTRY = get_layout("LOG_ENTRY").msg_id
_LIST = get_layout("LOG_REQUEST_LIST")
_DATA = get_layout("LOG_REQUEST_DATA")


class Station:
    """fc's GCS link's peer: the vehicle's clock from ATTITUDE, the LOG_DATA bytes received."""

    def __init__(self) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 8 << 20)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.parser = Parser(hot_ids=(_ATTITUDE, _LOG_DATA))
        self.enc = Encoder(255, 190)
        self.fc: tuple[str, int] | None = None
        self.ms = 0
        self.attitudes = 0
        self.entries: list[int] = []  # LOG_ENTRY sizes by id
        self.chunks: dict[int, bytes] = {}  # LOG_DATA by offset

    def send(self, layout: object, **fields: int) -> None:
        assert self.fc is not None
        self.sock.sendto(self.enc.encode_payload(layout.msg_id, layout.pack_fields(**fields)), self.fc)  # type: ignore[attr-defined]

    def pump(self, timeout_s: float) -> None:
        self.sock.settimeout(timeout_s)
        try:
            data = self.sock.recv(65536)
        except TimeoutError:
            return
        for f in self.parser.feed(data):
            if f.msg_id == _ATTITUDE:
                self.ms = max(self.ms, f.fields.time_boot_ms)
                self.attitudes += 1
            elif f.msg_id == _LOG_DATA:
                self.chunks[f.fields.ofs] = bytes(f.fields.data[:f.fields.count])
            elif f.msg_id == _LOG_ENTRY:
                entry = get_layout(_LOG_ENTRY).unpack_payload(f.raw[10:10 + f.raw[1]])
                self.entries.append(entry.size)


def phase(st: Station, seconds: float | None, size: int = 0, log_id: int = 0) -> tuple[float, float, int]:
    """(wall s, simulated s, ATTITUDE count) of a phase: ``seconds`` of wall time, or the download of ``size``
    bytes of log ``log_id``."""
    st.chunks.clear()
    a0, ms0, t0 = st.attitudes, st.ms, time.monotonic()
    last_progress, seen = t0, 0
    if seconds is None:
        st.send(_DATA, target_system=1, target_component=1, id=log_id, ofs=0, count=TO_END)
    while True:
        st.pump(0.05)
        now = time.monotonic()
        if seconds is not None:
            if now - t0 >= seconds:
                break
            continue
        if sum(len(c) for c in st.chunks.values()) >= size:
            break
        if len(st.chunks) != seen:
            last_progress, seen = now, len(st.chunks)
        elif now - last_progress > 0.3:  # lost datagrams: ask again from the first gap
            ofs = 0
            while ofs in st.chunks:
                ofs += CHUNK_BYTES
            st.send(_DATA, target_system=1, target_component=1, id=log_id, ofs=ofs, count=TO_END)
            last_progress = now
    return time.monotonic() - t0, (st.ms - ms0) / 1000.0, st.attitudes - a0


def run(speed: str, blob: bytes, root: Path) -> str:
    logdir = root / f"logs_{speed}"
    logdir.mkdir()
    (logdir / "big.mcap").write_bytes(blob)
    scenario = root / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    st = Station()
    stack = Stack(speed=speed, scenario=scenario, sim_port=0, gcs_bind=0, api_bind=0, log_dir=logdir,
                  gcs_remote=f"127.0.0.1:{st.port}", api_remote="127.0.0.1:9")
    try:
        stack.start()
        m = re.search(r"gcs udp://[\d.]+:(\d+)->", stack.fc_banner)
        assert m, stack.fc_banner
        st.fc = ("127.0.0.1", int(m.group(1)))
        deadline = time.monotonic() + 30.0
        while len(st.entries) < 3 or st.ms == 0:  # the big file, sim.mcap and fc.mcap once both exist
            assert time.monotonic() < deadline, f"no listing of 3 logs: {st.entries}, vehicle ms {st.ms}"
            st.entries.clear()
            st.send(_LIST, target_system=1, target_component=1, start=0, end=0xFFFF)
            for _ in range(5):
                st.pump(0.1)
        assert st.entries[0] == len(blob), st.entries
        wall_d, sim_d, att_d = phase(st, None, len(blob))
        data = b"".join(st.chunks[o] for o in sorted(st.chunks))
        assert data == blob, "the download differs from the file"
        wall_b, sim_b, att_b = phase(st, wall_d)
    finally:
        stack.stop()
        st.sock.close()
    kb = len(blob) / 1000.0
    return (f"| {speed} | {sim_b / wall_b:.2f} | {att_b / sim_b:.1f} | {sim_d / wall_d:.2f} | {att_d / sim_d:.1f} | "
            f"{wall_d:.2f} | {sim_d:.2f} | {kb / wall_d:.0f} | {kb / sim_d:.0f} |")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--mbytes", type=float, default=2.0)
    ap.add_argument("--speeds", default="1,max")
    args = ap.parse_args()
    blob = np.random.default_rng(21).integers(0, 256, int(args.mbytes * 1e6), dtype=np.uint8).tobytes()
    print(f"download of {len(blob)} bytes from fc's GCS link, stack on the ground; baseline: the same wall time "
          "without a download")
    print()
    print("| speed | sim s / wall s, baseline | ATTITUDE / sim s, baseline | sim s / wall s, downloading | "
          "ATTITUDE / sim s, downloading | wall s | sim s | kB / wall s | kB / sim s |")
    print("|---|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for speed in args.speeds.split(","):
            print(run(speed, blob, Path(tmp)), flush=True)


if __name__ == "__main__":
    main()
