"""An MCAP log written by a child process, so the loops that log pay ~1 us per record instead of ~15 us.

``AsyncMcapLog`` (in the logging process) packs records as raw doubles into a buffer and hands them to a
child (``python -m sitl_common.logwriter PATH``) through a pipe; the child formats JSON (``RecordFormat``) and
writes the MCAP file with ``McapLog``. The child finishes the file when the pipe closes, whichever way the
parent ends (``close()``, SIGTERM, even SIGKILL: at most the unflushed buffer is lost), and ignores SIGINT so
a Ctrl-C in the terminal cannot cut the file short.

Pipe protocol, little-endian: ``b"C" u16 channel u32 n <n bytes JSON {topic, schema, format}>`` registers a
channel; ``b"R" u16 channel i64 t_ns u16 count <count f64>`` is a record of a formatted channel;
``b"J" u16 channel i64 t_ns u32 n <n bytes JSON>`` an already encoded message.

The records of ``/sim/state`` and ``/fc/tick`` (and fc's ``/fc/status``) also feed ``sitl_common.foxglove_out``
in the child: Foxglove well-known-schema channels in the same file, and, if ``SITL_FOXGLOVE_LIVE`` names a live
server, datagrams to it. The lockstep processes pay nothing for either (the child's optional second argument,
JSON, carries the configuration values those messages need).
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
import signal
import struct
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, BinaryIO

from sitl_common import foxglove_out
from sitl_common.mcaplog import McapLog, RecordFormat

_C = struct.Struct("<cHI")
_R = struct.Struct("<cHqH")
_J = struct.Struct("<cHqI")
FLUSH_BYTES = 32 * 1024
LIVE_FLUSH_S = 0.01
NICE = 10
PIPE_BYTES = 1 << 20  # Linux's default pipe-max-size for unprivileged processes
_HEAD = [struct.Struct(f"<{n}d") for n in range(8)]


class AsyncMcapLog:
    """Same calls as ``McapLog`` plus ``record_channel``/``write_record``; the writing happens in a child."""

    def __init__(self, path: str | Path, *, cpus: set[int] | None = None, meta: dict[str, Any] | None = None) -> None:
        """``cpus``: run the writer on these CPUs only (``sitl_common.cpus``: away from the lockstep pair).
        ``meta``: what the child's Foxglove messages need from the configuration (``arm_length_m``; ``home``,
        a geodetic origin: ``sitl_common.foxglove_out``)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        argv = [sys.executable, "-m", "sitl_common.logwriter", str(self.path)]
        if meta:
            argv.append(json.dumps(meta))
        self._proc = subprocess.Popen(argv, stdin=subprocess.PIPE, start_new_session=False)
        if cpus:
            with contextlib.suppress(OSError):  # a writer on any CPU still writes the log
                os.sched_setaffinity(self._proc.pid, cpus)
        assert self._proc.stdin is not None
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            # Room for ~2000 records: the loop does not block on the pipe while the child is still importing.
            with contextlib.suppress(OSError):
                fcntl.fcntl(self._proc.stdin.fileno(), fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        self._pipe: BinaryIO = self._proc.stdin
        self._buf = bytearray()
        self._structs: dict[int, struct.Struct] = {}
        self._next = 0
        # Feeding a live view (SITL_FOXGLOVE_LIVE), records also go to the child within LIVE_FLUSH_S of wall time,
        # so the view does not lag by a 32 KB buffer (~0.26 s of records at real time); at 20x real time the
        # buffer fills faster than that anyway.
        self._live_flush_s = LIVE_FLUSH_S if os.environ.get(foxglove_out.LIVE_ENV) else 0.0
        self._next_flush_s = 0.0
        self.closed = False
        self.messages = 0

    def _register(self, topic: str, schema: dict[str, Any], fmt: RecordFormat | None) -> int:
        ch = self._next
        self._next += 1
        spec = None if fmt is None else {"title": fmt.schema["title"], "fields": fmt.fields, "exact": fmt.exact}
        body = json.dumps({"topic": topic, "schema": schema, "format": spec}).encode()
        self._buf += _C.pack(b"C", ch, len(body)) + body
        return ch

    def channel(self, topic: str, schema: dict[str, Any]) -> int:
        """A channel for JSON dict records (``write``/``write_raw``)."""
        return self._register(topic, schema, None)

    def record_channel(self, topic: str, fmt: RecordFormat) -> int:
        """A channel of fixed-shape records (``write_record``), formatted by the child with ``fmt``."""
        ch = self._register(topic, fmt.schema, fmt)
        self._structs[ch] = struct.Struct(f"<{fmt.width}d")
        return ch

    def write_record(self, channel_id: int, t_ns: int, values: tuple[float, ...]) -> None:
        st = self._structs[channel_id]
        buf = self._buf
        buf += _R.pack(b"R", channel_id, t_ns, len(values))
        buf += st.pack(*values)
        self.messages += 1
        if len(buf) >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def write_record_bytes(self, channel_id: int, t_ns: int, head: tuple[float, ...], body: bytes) -> None:
        """``write_record`` of ``(*head, *values)`` where ``body`` is the values already packed as little-endian
        float64 (e.g. a numpy array's ``tobytes()``): no Python floats in between."""
        st = self._structs[channel_id]
        count = st.size // 8
        if len(head) * 8 + len(body) != st.size:
            raise ValueError(f"record of {len(head)} + {len(body) // 8} values for a channel of {count}")
        buf = self._buf
        buf += _R.pack(b"R", channel_id, t_ns, count)
        buf += _HEAD[len(head)].pack(*head)
        buf += body
        self.messages += 1
        if len(buf) >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def write_packed(self, record: bytes | memoryview) -> None:
        """One record already packed as the pipe carries it (``b"R"`` header and values: fc.exchange's kernel
        packs its ``/fc/tick`` records itself)."""
        buf = self._buf
        buf += record
        self.messages += 1
        if len(buf) >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def write(self, channel_id: int, t_ns: int, record: dict[str, Any]) -> None:
        self.write_raw(channel_id, t_ns, json.dumps(record, default=str).encode())

    def write_raw(self, channel_id: int, t_ns: int, data: bytes) -> None:
        self._buf += _J.pack(b"J", channel_id, t_ns, len(data)) + data
        self.messages += 1
        if len(self._buf) >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def flush(self) -> None:
        if self._live_flush_s:
            self._next_flush_s = time.monotonic() + self._live_flush_s
        if self._buf and not self.closed:
            try:
                self._pipe.write(self._buf)
                self._pipe.flush()
            except (BrokenPipeError, OSError):
                self.closed = True
            self._buf = bytearray()

    def close(self, timeout_s: float = 30.0) -> None:
        """Flush, close the pipe and wait for the child to finish the file. Idempotent."""
        if self.closed and self._proc.poll() is not None:
            return
        self.flush()
        self.closed = True
        with contextlib.suppress(OSError):
            self._pipe.close()
        try:
            self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()


def _read_exact(stream: BinaryIO, n: int) -> bytes | None:
    data = stream.read(n)
    if data is None or len(data) < n:
        return None
    return data


def _derivers(log: McapLog, topic: str, fmt: RecordFormat, meta: dict[str, Any],
              live: foxglove_out.LiveSender | None) -> list[foxglove_out.Deriver]:
    """The Foxglove messages derived from ``topic``'s records (none for other topics): into the file, and to the
    live server if there is one (the file's messages themselves, at most ``LIVE_MAX_HZ`` per channel in simulated
    and in wall time, when the names are the same; a deriver of their own for a prefixed vehicle)."""
    if topic not in (foxglove_out.SIM_SOURCE, foxglove_out.FC_SOURCE):
        return []
    arm = float(meta.get("arm_length_m", foxglove_out.DEFAULT_ARM_LENGTH_M))
    home = foxglove_out.GeodeticHome.from_meta(meta)
    to_file = os.environ.get(foxglove_out.LOGS_ENV) != "0"
    prefix = os.environ.get(foxglove_out.LIVE_PREFIX_ENV, "") if live is not None else ""
    tee = live is not None and to_file and not prefix
    derivers = []
    if to_file:
        ids: list[int] = []
        specs: list[foxglove_out.ChannelSpec] = []
        limits: list[foxglove_out.Every] = []

        def write(index: int, t_ns: int, data: bytes) -> None:
            log.write_raw(ids[index], t_ns, data)
            if tee and limits[index].due(t_ns) and live.due(specs[index]):
                live.send(specs[index], t_ns, data)

        out = foxglove_out.Deriver(topic, fmt.fields, write, arm_length_m=arm, home=home)
        specs.extend(out.channels())
        limits.extend(foxglove_out.Every(foxglove_out.LIVE_MAX_HZ) for _ in specs)
        ids.extend(log.schema_channel(c.topic, schema_name=c.schema_name, schema_encoding=c.schema_encoding,
                                      schema_data=c.schema_data, message_encoding=c.message_encoding)
                   for c in specs)
        derivers.append(out)
    if live is not None and not tee:
        live_specs: list[foxglove_out.ChannelSpec] = []

        def send(index: int, t_ns: int, data: bytes) -> None:
            if live.due(live_specs[index]):
                live.send(live_specs[index], t_ns, data)

        remote = foxglove_out.Deriver(topic, fmt.fields, send, arm_length_m=arm, rates=foxglove_out.LIVE_RATES,
                                      prefix=prefix, home=home)
        live_specs.extend(remote.channels())
        derivers.append(remote)
    return derivers


def _status_derivers(log: McapLog, live: foxglove_out.LiveSender | None) -> list[foxglove_out.StatusDeriver]:
    """``/fc/status_log`` from fc's ``/fc/status`` records: into the file, and to the live server if any."""
    out = []
    if os.environ.get(foxglove_out.LOGS_ENV) != "0":
        ids: list[int] = []

        def write(index: int, t_ns: int, data: bytes) -> None:
            log.write_raw(ids[index], t_ns, data)

        to_file = foxglove_out.StatusDeriver(write)
        ids.extend(log.schema_channel(c.topic, schema_name=c.schema_name, schema_encoding=c.schema_encoding,
                                      schema_data=c.schema_data, message_encoding=c.message_encoding)
                   for c in to_file.channels())
        out.append(to_file)
    if live is not None:
        prefix = os.environ.get(foxglove_out.LIVE_PREFIX_ENV, "")
        specs: list[foxglove_out.ChannelSpec] = []

        def send(index: int, t_ns: int, data: bytes) -> None:
            live.send(specs[index], t_ns, data)  # status changes are few: no rate limit

        remote = foxglove_out.StatusDeriver(send, prefix=prefix)
        specs.extend(remote.channels())
        out.append(remote)
    return out


def serve(path: str, stream: BinaryIO, *, meta: dict[str, Any] | None = None,
          live: foxglove_out.LiveSender | None = None) -> int:
    """The child: read the protocol from ``stream`` until EOF, write ``path``. The records of ``/sim/state``
    and ``/fc/tick`` also feed ``sitl_common.foxglove_out`` (Foxglove channels in the same file; ``live``: and
    to the live server)."""
    log = McapLog(path)
    formats: dict[int, tuple[int, RecordFormat | None, struct.Struct | None]] = {}
    derived: dict[int, list[foxglove_out.Deriver]] = {}
    status_derived: dict[int, list[foxglove_out.StatusDeriver]] = {}
    meta = meta or {}
    try:
        while True:
            kind = stream.read(1)
            if not kind:
                break
            if kind == b"C":
                head = _read_exact(stream, _C.size - 1)
                if head is None:
                    break
                ch, n = struct.unpack("<HI", head)
                body = _read_exact(stream, n)
                if body is None:
                    break
                spec = json.loads(body)
                fmt = None
                if spec["format"] is not None:
                    f = spec["format"]
                    fmt = RecordFormat(f["title"], [tuple(x) for x in f["fields"]], exact=f["exact"])
                real = log.channel(spec["topic"], spec["schema"])
                formats[ch] = (real, fmt, None if fmt is None else struct.Struct(f"<{fmt.width}d"))
                if fmt is not None:
                    derivers = _derivers(log, spec["topic"], fmt, meta, live)
                    if derivers:
                        derived[ch] = derivers
                elif spec["topic"] == foxglove_out.STATUS_SOURCE:
                    status_derived[ch] = _status_derivers(log, live)
            elif kind == b"R":
                head = _read_exact(stream, _R.size - 1)
                if head is None:
                    break
                ch, t_ns, count = struct.unpack("<HqH", head)
                real, fmt, st = formats[ch]
                body = _read_exact(stream, 8 * count)
                if body is None or fmt is None or st is None:
                    break
                values = fmt.restore(st.unpack(body))
                log.write_raw(real, t_ns, fmt.encode(values))
                if ch in derived:
                    for deriver in derived[ch]:
                        deriver.feed(t_ns, values)
            elif kind == b"J":
                head = _read_exact(stream, _J.size - 1)
                if head is None:
                    break
                ch, t_ns, n = struct.unpack("<HqI", head)
                body = _read_exact(stream, n)
                if body is None:
                    break
                log.write_raw(formats[ch][0], t_ns, body)
                for sd in status_derived.get(ch, ()):
                    sd.feed_json(t_ns, body)
            else:
                print(f"logwriter: corrupt stream (record kind {kind!r}); closing {path}", file=sys.stderr)
                break
    finally:
        log.close()
    return 0


def main() -> int:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # finish on EOF, not on the terminal's Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the parent's close() (or its death) ends us via EOF
    with contextlib.suppress(OSError):
        os.nice(NICE)  # bulk work: a ground station sharing the CPU answers first; the 1 MB pipe absorbs the lag
    meta = json.loads(sys.argv[2]) if len(sys.argv) > 2 else None
    live_addr = os.environ.get(foxglove_out.LIVE_ENV)
    live = foxglove_out.LiveSender(live_addr) if live_addr else None
    return serve(sys.argv[1], os.fdopen(sys.stdin.fileno(), "rb", buffering=1 << 16), meta=meta, live=live)


if __name__ == "__main__":
    sys.exit(main())
