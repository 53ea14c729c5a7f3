"""An MCAP log written by a child process, so the loops that log pay ~1 us per record instead of ~15 us.

``AsyncMcapLog`` (in the logging process) packs records as raw 8-byte values into a buffer and hands them to a
child through a pipe (a fork of the logging process, which has the writer's imports already; where that process
runs a second Python thread, ``python -m sitl_common.logwriter PATH`` exec'd); the child writes the MCAP file with
``McapLog``: a binary channel's message is the CDR header and the bytes the pipe carried (``sitl_common.mcaplog``,
"Binary records"), a JSON channel's is formatted by ``RecordFormat``. The child finishes the file when the pipe
closes, whichever way the parent ends (``close()``, SIGTERM, even SIGKILL: at most the unflushed buffer is lost),
and ignores SIGINT so a Ctrl-C in the terminal cannot cut the file short.

Pipe protocol, little-endian: ``b"C" u16 channel u32 n <n bytes JSON {topic, schema, format}>``
registers a channel (``format.encoding`` ``"cdr"``: binary records, ``"json"``: formatted as JSON);
``b"R" u16 channel i64 t_ns u16 count <count f64>`` is a record of a formatted channel (integer fields as
doubles too: the values are a binary record's body as they are, ``RecordFormat.struct``);
``b"J" u16 channel i64 t_ns u32 n <n bytes JSON>`` an already encoded message.

The records of ``/sim/state`` and ``/fc/tick`` (and fc's ``/fc/status``) also feed ``sitl_common.foxglove_out``
in the child: Foxglove well-known-schema channels in the same file, and, if ``SITL_FOXGLOVE_LIVE`` names a live
server, datagrams to it. The lockstep processes pay nothing for either (the child's optional second argument,
JSON, carries the configuration values those messages need).
"""

from __future__ import annotations

import contextlib
import fcntl
import gc
import json
import math
import os
import select
import signal
import struct
import subprocess
import sys
import threading
import time
import traceback
from pathlib import Path
from typing import Any, BinaryIO

from mcap.writer import CompressionType

from sitl_common import foxglove_out
from sitl_common.mcaplog import CDR, CDR_HEADER, CHUNK_BYTES, COMPRESSION, McapLog, RecordFormat
from sitl_common.startup import mark

_C = struct.Struct("<cHI")
_R = struct.Struct("<cHqH")
_J = struct.Struct("<cHqI")
_R_BODY = struct.Struct("<HqH")  # the "R" header after its kind byte
_J_BODY = struct.Struct("<HqI")
_C_BODY = struct.Struct("<HI")
#: The parent hands its buffer to the child when it holds this much (~300 /fc/tick records, 0.6 s of simulated
#: time): each hand-off wakes the child, which then runs with its caches cold, so fewer, larger hand-offs cost
#: less CPU per record (docs/performance.md, "Log writers").
FLUSH_BYTES = 128 * 1024
#: The buffer's size: a hand-off and the record that reaches FLUSH_BYTES (longer records grow it).
BUFFER_BYTES = FLUSH_BYTES + 64 * 1024
LIVE_FLUSH_S = 0.01
NICE = 10
PIPE_BYTES = 1 << 20  # Linux's default pipe-max-size for unprivileged processes
READ_BYTES = 2 * FLUSH_BYTES  # the child's reads from the pipe: a hand-off in one read, two if it fell behind
_HEAD = [struct.Struct(f"<{n}d") for n in range(8)]
#: The child's MCAP writer (``McapLog``'s ``writer``): foxglove-sdk's Rust writer, ~1 us a message against the
#: mcap package's ~3-5 us (bench/bench_logwriter.py --writer).
WRITER = "foxglove"


def channel_bytes(ch: int, topic: str, schema: dict[str, Any], fmt: RecordFormat | None) -> bytes:
    """The ``C`` message registering pipe channel ``ch`` (``AsyncMcapLog``; bench/bench_logwriter.py)."""
    spec = None if fmt is None else {"title": fmt.title, "fields": fmt.fields, "exact": fmt.exact,
                                     "encoding": fmt.encoding}
    body = json.dumps({"topic": topic, "schema": schema, "format": spec}).encode()
    return _C.pack(b"C", ch, len(body)) + body


#: Bytes of an ``R`` record's header: kind, u16 channel, i64 t_ns, u16 count (``_R``); the values follow as float64.
RECORD_HEAD_BYTES = _R.size


def put_record_head(out, pos, ch, t_ns, count):
    """``_R.pack(b"R", ch, t_ns, count)`` written into the byte array ``out`` at ``pos`` (the ``count`` values,
    little-endian float64, are the caller's to put after it). Plain Python; a compiled kernel that packs its own
    records (fc.exchange) compiles it in (``register_jitable``)."""
    out[pos] = 0x52  # "R"
    out[pos + 1] = ch & 0xFF
    out[pos + 2] = (ch >> 8) & 0xFF
    for k in range(8):
        out[pos + 3 + k] = t_ns & 0xFF
        t_ns >>= 8
    out[pos + 11] = count & 0xFF
    out[pos + 12] = (count >> 8) & 0xFF


def _check_record_head() -> None:
    probe = bytearray(RECORD_HEAD_BYTES)
    put_record_head(probe, 0, 0x1234, 0x0102030405060708, 0x0A0B)
    if bytes(probe) != _R.pack(b"R", 0x1234, 0x0102030405060708, 0x0A0B):
        raise ImportError("sitl_common.logwriter: put_record_head does not write the R header as _R packs it")


_check_record_head()


def record_bytes(ch: int, t_ns: int, fmt: RecordFormat, values: tuple[float, ...]) -> bytes:
    """The ``R`` message of one record (what ``write_record`` appends)."""
    return _R.pack(b"R", ch, t_ns, fmt.width) + fmt.pack(values)


class AsyncMcapLog:
    """Same calls as ``McapLog`` plus ``record_channel``/``write_record``; the writing happens in a child."""

    def __init__(self, path: str | Path, *, cpus: set[int] | None = None, meta: dict[str, Any] | None = None) -> None:
        """``cpus``: run the writer on these CPUs only (``sitl_common.cpus``: away from the lockstep pair).
        ``meta``: what the child's Foxglove messages need from the configuration (``arm_length_m``; ``home``,
        a geodetic origin: ``sitl_common.foxglove_out``)."""
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        mark("log:spawn")
        read_fd, write_fd = os.pipe()
        if hasattr(fcntl, "F_SETPIPE_SZ"):
            # Room for ~2400 records (8 hand-offs): the loop does not block on the pipe while the child starts.
            with contextlib.suppress(OSError):
                fcntl.fcntl(write_fd, fcntl.F_SETPIPE_SZ, PIPE_BYTES)
        try:
            self._proc: Any = _fork_writer(str(self.path), meta, read_fd)
        except ForkUnsafeError:
            argv = [sys.executable, "-m", "sitl_common.logwriter", str(self.path)]
            if meta:
                argv.append(json.dumps(meta))
            self._proc = subprocess.Popen(argv, stdin=read_fd, start_new_session=False)
        finally:
            os.close(read_fd)
        if cpus:
            with contextlib.suppress(OSError):  # a writer on any CPU still writes the log
                os.sched_setaffinity(self._proc.pid, cpus)
        self._pipe: BinaryIO = os.fdopen(write_fd, "wb")
        # The hand-off buffer, allocated once: records are copied in at ``_n`` (a growing bytearray would be
        # reallocated and copied as it fills, for every hand-off).
        self._buf = bytearray(BUFFER_BYTES)
        self._n = 0
        self._structs: dict[int, struct.Struct] = {}
        self._next = 0
        # Feeding a live view (SITL_FOXGLOVE_LIVE), records also go to the child within LIVE_FLUSH_S of wall time,
        # so the view does not lag by a FLUSH_BYTES buffer (~0.6 s of records at real time); at 20x real time the
        # buffer fills faster than that anyway.
        self._live_flush_s = LIVE_FLUSH_S if os.environ.get(foxglove_out.LIVE_ENV) else 0.0
        self._next_flush_s = 0.0
        self.closed = False
        self.messages = 0

    def _register(self, topic: str, schema: dict[str, Any], fmt: RecordFormat | None) -> int:
        ch = self._next
        self._next += 1
        self._put(channel_bytes(ch, topic, schema, fmt))
        return ch

    def _put(self, data: bytes | memoryview) -> None:
        """``data`` at the end of the buffer (grown for a record longer than its room)."""
        n = self._n
        end = n + len(data)
        buf = self._buf
        if end > len(buf):
            buf.extend(bytes(end - len(buf)))
        buf[n:end] = data
        self._n = end

    def channel(self, topic: str, schema: dict[str, Any]) -> int:
        """A channel for JSON dict records (``write``/``write_raw``)."""
        return self._register(topic, schema, None)

    def record_channel(self, topic: str, fmt: RecordFormat) -> int:
        """A channel of fixed-shape records (``write_record``/``write_record_bytes``), written as ``fmt.encoding``
        says: ``"cdr"`` binary records (ros2msg schema, the bytes as they came), ``"json"`` formatted by the
        child (``RecordFormat.encode``)."""
        ch = self._register(topic, fmt.schema, fmt)
        self._structs[ch] = struct.Struct(f"<{fmt.width}d")
        return ch

    def write_record(self, channel_id: int, t_ns: int, values: tuple[float, ...]) -> None:
        st = self._structs[channel_id]
        self._put(_R.pack(b"R", channel_id, t_ns, len(values)) + st.pack(*values))
        self.messages += 1
        if self._n >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def write_record_bytes(self, channel_id: int, t_ns: int, head: tuple[float, ...], body: bytes) -> None:
        """``write_record`` of ``(*head, *values)`` where ``body`` is the values already packed as little-endian
        float64 (e.g. a numpy array's ``tobytes()``): no Python floats in between."""
        st = self._structs[channel_id]
        count = st.size // 8
        if len(head) * 8 + len(body) != st.size:
            raise ValueError(f"record of {len(head)} + {len(body) // 8} values for a channel of {count}")
        self._put(_R.pack(b"R", channel_id, t_ns, count) + _HEAD[len(head)].pack(*head) + body)
        self.messages += 1
        if self._n >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    @property
    def live(self) -> bool:
        """Records also go to the child within ``LIVE_FLUSH_S`` of wall time (a live view is fed): a caller that
        packs records in a buffer of its own hands each over at once."""
        return bool(self._live_flush_s)

    def write_packed(self, record: bytes | memoryview, count: int = 1) -> None:
        """``count`` records already packed as the pipe carries them (``b"R"`` header and values: fc.exchange's
        kernel packs its ``/fc/tick`` records itself, simlink.link.hotpath its ``/sim/state`` ones)."""
        n = self._n
        end = n + len(record)
        if end <= BUFFER_BYTES:
            self._buf[n:end] = record
            self._n = end
        else:
            self._put(record)
        self.messages += count
        if self._n >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def write(self, channel_id: int, t_ns: int, record: dict[str, Any]) -> None:
        self.write_raw(channel_id, t_ns, json.dumps(record, default=str).encode())

    def write_raw(self, channel_id: int, t_ns: int, data: bytes) -> None:
        self._put(_J.pack(b"J", channel_id, t_ns, len(data)) + data)
        self.messages += 1
        if self._n >= FLUSH_BYTES or (self._live_flush_s and time.monotonic() >= self._next_flush_s):
            self.flush()

    def flush(self) -> None:
        if self._live_flush_s:
            self._next_flush_s = time.monotonic() + self._live_flush_s
        if self._n and not self.closed:
            try:
                with memoryview(self._buf) as view, view[:self._n] as data:
                    self._pipe.write(data)
                self._pipe.flush()
            except (BrokenPipeError, OSError):
                self.closed = True
            self._n = 0

    def close(self, timeout_s: float = 30.0) -> None:
        """Flush, close the pipe and wait for the child to finish the file. Idempotent."""
        if self.closed and self._proc.poll() is not None:
            return
        self.flush()
        self.closed = True
        with contextlib.suppress(OSError):
            self._pipe.close()
        mark("log:close")
        try:
            self._proc.wait(timeout=timeout_s)
        except subprocess.TimeoutExpired:
            self._proc.kill()
            self._proc.wait()
        mark("log:closed")


def _derivers(log: McapLog, topic: str, fmt: RecordFormat, meta: dict[str, Any],
              live: foxglove_out.LiveSender | None) -> list[foxglove_out.Deriver]:
    """The Foxglove messages derived from ``topic``'s records (none for other topics): into the file, and to the
    live server if there is one (the file's messages themselves, at most ``LIVE_MAX_HZ`` per channel in simulated
    and in wall time, when the names are the same; a deriver of their own for a prefixed vehicle)."""
    if topic not in (foxglove_out.SIM_SOURCE, foxglove_out.FC_SOURCE):
        return []
    arm = float(meta.get("arm_length_m", foxglove_out.DEFAULT_ARM_LENGTH_M))
    home = foxglove_out.GeodeticHome.from_meta(meta)
    if home is not None:
        home.origin()  # pymap3d and numpy imported here (or earlier: serve), not at the first LocationFix
    to_file = os.environ.get(foxglove_out.LOGS_ENV) != "0"
    prefix = os.environ.get(foxglove_out.LIVE_PREFIX_ENV, "") if live is not None else ""
    tee = live is not None and to_file and not prefix
    derivers = []
    if to_file:
        ids: list[int] = []
        specs: list[foxglove_out.ChannelSpec] = []
        limits: list[foxglove_out.Every] = []
        appends: list[Any] = []  # McapLog.appender of each channel: the writer's own call

        def write(index: int, t_ns: int, data: bytes) -> None:
            appends[index](data, t_ns)
            if tee and limits[index].due(t_ns) and live.due(specs[index]):
                live.send(specs[index], t_ns, data)

        out = foxglove_out.Deriver(topic, fmt.fields, write, arm_length_m=arm, home=home)
        specs.extend(out.channels())
        limits.extend(foxglove_out.Every(foxglove_out.LIVE_MAX_HZ) for _ in specs)
        ids.extend(log.schema_channel(c.topic, schema_name=c.schema_name, schema_encoding=c.schema_encoding,
                                      schema_data=c.schema_data, message_encoding=c.message_encoding)
                   for c in specs)
        appends.extend(log.appender(i) for i in ids)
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


class _Channel:
    """A pipe channel in the child: its MCAP channel, how its records are written, what derives from them."""

    __slots__ = ("append", "cdr", "derivers", "fmt", "status", "unpack", "width")

    def __init__(self, append: Any, fmt: RecordFormat | None, cdr: bool) -> None:
        self.append = append  # McapLog.appender: append(data, t_ns)
        self.fmt = fmt
        self.cdr = cdr
        self.width = -1 if fmt is None else fmt.width
        self.unpack = None if fmt is None else fmt.struct.unpack_from
        self.derivers: list[foxglove_out.Deriver] = []
        self.status: list[foxglove_out.StatusDeriver] = []


def serve(path: str, stream: BinaryIO, *, meta: dict[str, Any] | None = None,
          live: foxglove_out.LiveSender | None = None, chunk_size: int | None = None,
          compression: CompressionType | None = None, writer: str = WRITER) -> int:
    """The child: read the protocol from ``stream`` until EOF, write ``path`` (``writer``, ``chunk_size``,
    ``compression``: ``McapLog``'s, ``sitl_common.mcaplog``'s defaults if None). The records of ``/sim/state`` and
    ``/fc/tick`` also feed ``sitl_common.foxglove_out`` (Foxglove channels in the same file; ``live``: and to
    the live server), decoded only when a deriver's rate gate lets one through. Returns 0, or 1 if the stream
    was corrupt (the file is finished with what came before)."""
    log = McapLog(path, chunk_size=CHUNK_BYTES if chunk_size is None else chunk_size,
                  compression=COMPRESSION if compression is None else compression, writer=writer)
    chans: dict[int, _Channel] = {}
    meta = meta or {}
    home = foxglove_out.GeodeticHome.from_meta(meta)
    if home is not None:  # its one-time import (~0.15-0.3 s of CPU) while the parent starts, before any record
        home.origin()
    readinto = getattr(stream, "readinto1", None) or stream.readinto  # one read of the pipe at most
    r_unpack = _R_BODY.unpack_from
    j_unpack = _J_BODY.unpack_from
    header = CDR_HEADER
    # One buffer for the whole stream: each read lands after the bytes of an incomplete message left by the one
    # before (moved to the front), so no read allocates (a fresh 256 KiB object per read cost the child a page
    # fault per 4 KiB as the pipe's bytes were copied in).
    data = bytearray(READ_BYTES)
    view = memoryview(data)
    kept = 0
    corrupt = ""
    try:
        while not corrupt:
            if kept == len(data):  # one message longer than the buffer (a large JSON record): room for it
                view.release()
                data.extend(bytes(len(data)))
                view = memoryview(data)
            got = readinto(view[kept:])
            if not got:
                break
            n = kept + got
            pos = 0
            while pos < n:
                kind = data[pos]
                if kind == 82:  # b"R": a record of a formatted channel
                    a = pos + 13
                    if a > n:
                        break
                    ch, t_ns, count = r_unpack(data, pos + 1)
                    end = a + 8 * count
                    if end > n:
                        break
                    c = chans.get(ch)
                    if c is None or count != c.width:
                        corrupt = f"record of {count} values on channel {ch}"
                        break
                    if c.cdr:
                        c.append(header + view[a:end], t_ns)
                    else:
                        c.append(c.fmt.encode(c.fmt.restore(c.unpack(data, a))), t_ns)
                    if c.derivers:
                        values = None
                        for deriver in c.derivers:
                            if deriver.due(t_ns):  # most records: nothing is due, nothing is decoded
                                if values is None:
                                    values = c.fmt.restore(c.unpack(data, a))
                                deriver.derive(t_ns, values)
                    pos = end
                elif kind == 74:  # b"J": an encoded JSON message
                    a = pos + 15
                    if a > n:
                        break
                    ch, t_ns, size = j_unpack(data, pos + 1)
                    end = a + size
                    if end > n:
                        break
                    c = chans.get(ch)
                    if c is None:
                        corrupt = f"message on unknown channel {ch}"
                        break
                    body = bytes(view[a:end])
                    c.append(body, t_ns)
                    for sd in c.status:
                        sd.feed_json(t_ns, body)
                    pos = end
                elif kind == 67:  # b"C": a channel
                    a = pos + 7
                    if a > n:
                        break
                    ch, size = _C_BODY.unpack_from(data, pos + 1)
                    end = a + size
                    if end > n:
                        break
                    try:
                        chans[ch] = _open_channel(log, json.loads(view[a:end].tobytes()), meta, live)
                    except (ValueError, KeyError, TypeError) as exc:
                        corrupt = f"bad channel {ch}: {exc}"
                        break
                    pos = end
                else:
                    corrupt = f"record kind {bytes([kind])!r}"
                    break
            kept = n - pos
            if kept and pos:
                data[:kept] = bytes(view[pos:n])  # the incomplete message to the front (same length: no resize)
        view.release()
        if corrupt:
            print(f"logwriter: corrupt stream ({corrupt}); closing {path}", file=sys.stderr)
    finally:
        log.close()
    return 1 if corrupt else 0


def _open_channel(log: McapLog, spec: dict[str, Any], meta: dict[str, Any],
                  live: foxglove_out.LiveSender | None) -> _Channel:
    """Register the MCAP channel a ``C`` message describes, and its Foxglove derivers."""
    topic = spec["topic"]
    fmt = None
    if spec["format"] is not None:
        f = spec["format"]
        fmt = RecordFormat(f["title"], [tuple(x) for x in f["fields"]], exact=f["exact"],
                           encoding=f.get("encoding", "json"))
    cdr = fmt is not None and fmt.encoding == CDR
    real = log.record_channel(topic, fmt) if cdr else log.channel(topic, spec["schema"])
    c = _Channel(log.appender(real), fmt, cdr)
    if fmt is not None:
        c.derivers = _derivers(log, topic, fmt, meta, live)
    elif topic == foxglove_out.STATUS_SOURCE:
        c.status = _status_derivers(log, live)
    return c


def run(path: str, meta: dict[str, Any] | None, stream: BinaryIO) -> int:
    """The writer child's life: ``serve`` ``stream`` into ``path``, deaf to SIGINT and SIGTERM (it ends on the
    pipe's EOF), niced."""
    mark("logchild:imported")
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # finish on EOF, not on the terminal's Ctrl-C
    signal.signal(signal.SIGTERM, signal.SIG_IGN)  # the parent's close() (or its death) ends us via EOF
    with contextlib.suppress(OSError):
        os.nice(NICE)  # bulk work: a ground station sharing the CPU answers first; the 1 MB pipe absorbs the lag
    live_addr = os.environ.get(foxglove_out.LIVE_ENV)
    live = foxglove_out.LiveSender(live_addr) if live_addr else None
    code = serve(path, stream, meta=meta, live=live)
    mark("logchild:done")
    gc.freeze()  # the file is complete: the exit's collections need not walk the writer's objects
    return code


class ForkUnsafeError(RuntimeError):
    """This process runs more than one Python thread: its writer is exec'd instead of forked."""


class ForkedWriter:
    """The writer child forked from this process: ``pid``, ``poll``, ``wait``, ``kill`` as ``subprocess.Popen``'s."""

    def __init__(self, pid: int) -> None:
        self.pid = pid
        self.returncode: int | None = None
        try:
            self._pidfd: int | None = os.pidfd_open(pid)  # (not reaped yet: the pid is still this child's)
        except OSError:  # no pidfd_open (valgrind's Linux emulation, say): wait by polling the pid instead
            self._pidfd = None

    def poll(self) -> int | None:
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
                if self._pidfd is not None:
                    os.close(self._pidfd)
        return self.returncode

    def wait(self, timeout: float | None = None) -> int:
        fds = [] if self._pidfd is None else [self._pidfd]
        deadline = math.inf if timeout is None else time.monotonic() + timeout
        while self.poll() is None:  # the pidfd readable: it has exited (reaping it returns at once)
            left = deadline - time.monotonic()
            if left <= 0.0:
                raise subprocess.TimeoutExpired(["sitl_common.logwriter"], timeout or 0.0)
            select.select(fds, [], [], min(left, 0.01 if not fds else left))
        assert self.returncode is not None
        return self.returncode

    def kill(self) -> None:
        if self.returncode is None:
            os.kill(self.pid, signal.SIGKILL)


def _fork_writer(path: str, meta: dict[str, Any] | None, read_fd: int) -> ForkedWriter:
    """Fork the writer child (it has what it runs imported already: this module's imports) reading ``read_fd``;
    it keeps its standard output and error and closes every other descriptor, as an exec'd child would."""
    if threading.active_count() != 1:
        raise ForkUnsafeError("another thread may hold a lock the child would need")
    sys.stdout.flush()
    sys.stderr.flush()
    pid = os.fork()
    if pid:
        return ForkedWriter(pid)
    code = 1
    try:
        gc.freeze()  # the parent's objects are never collected here: none closes a descriptor reused below
        with contextlib.suppress(ValueError):
            signal.set_wakeup_fd(-1)
        os.dup2(read_fd, 0)
        os.closerange(3, os.sysconf("SC_OPEN_MAX"))
        code = run(path, meta, os.fdopen(0, "rb", buffering=0, closefd=False))
    except BaseException:
        traceback.print_exc()
    finally:
        os._exit(code)  # the parent's atexit work and buffers are its own


def main() -> int:
    """``python -m sitl_common.logwriter PATH [META_JSON]``: the writer exec'd, reading its stdin."""
    meta = json.loads(sys.argv[2]) if len(sys.argv) > 2 else None
    return run(sys.argv[1], meta, os.fdopen(sys.stdin.fileno(), "rb", buffering=0))


if __name__ == "__main__":
    sys.exit(main())
