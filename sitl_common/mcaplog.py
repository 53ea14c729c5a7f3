"""MCAP logs (Foxglove opens and plots them), written with the ``mcap`` library or foxglove-sdk's MCAP writer.

Channels are JSON (a JSON schema, ``message_encoding`` ``json``) or, for the fixed-shape records written every
exchange (``/sim/state``, ``/fc/tick``), binary: a ``ros2msg`` schema of float64 fields and CDR messages
(``RecordFormat``, "Binary records" below), which Foxglove decodes natively.

``McapLog`` writes; ``read_messages`` reads back ``(topic, log_time_ns, record)``, a binary record decoded into
the same dict a JSON one would be; ``read_records`` reads one binary channel as numpy arrays. ``close()``
finishes the file (summary and index); the processes call it from their SIGINT/SIGTERM handling so a log is
complete after Ctrl-C or a kill. Chunks are small so a crashed writer loses at most the last chunk:
``read_messages`` reads a file without its summary (its writer was killed) up to the last complete chunk and
stops there without an error; ``is_complete`` tells the two apart.

Binary records. A ``RecordFormat``'s values are all 8-byte IEEE 754 doubles, as the log writer's pipe carries
them (``sitl_common.logwriter``): a ``"float"`` field is a ``float64``, an int n a ``float64[n]`` (a fixed-size
array: no length prefix in CDR), and an ``"int"`` field a ``float64`` too, marked ``# integer`` (a whole number,
exact up to 2^53: simulated microseconds for 285 years; the reader makes it an int again). Its schema
(``RecordFormat.msgdef``, encoding ``ros2msg``, name ``quad_eso_sitl/msg/TITLE``) lists the fields in order, one a
line (``float64 t_us  # integer``, ``float64[12] meas``, ...). A message (``message_encoding`` ``cdr``) is the
4-byte CDR encapsulation header of little-endian plain CDR (``00 01 00 00``) and then every value in field order
as a little-endian float64, nothing between them (CDR aligns each primitive to its size counted from the end of
the header; every value here is 8 bytes at a multiple of 8): ``RecordFormat.struct`` (``<Nd``) after the header,
4 + 8 * ``width`` bytes. So the writer child copies the bytes the pipe carried, without looking at a value, and
the file keeps the exact doubles. Non-finite floats stay NaN / inf (a JSON record had null).
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer

CDR_HEADER = b"\x00\x01\x00\x00"  # CDR encapsulation: plain CDR, little-endian, no options
SCHEMA_PREFIX = "quad_eso_sitl/msg/"
ROS2MSG = "ros2msg"
CDR = "cdr"
ENCODINGS = ("json", CDR)
WRITERS = ("mcap", "foxglove")
INTEGER_MARK = "# integer"  # a ros2msg comment: this float64 field of a binary record holds a whole number
#: The chunking and compression of every log, either writer (bench/bench_logwriter.py measured the options:
#: docs/sitl.md "Logs and what a kill leaves").
CHUNK_BYTES = 256 * 1024
COMPRESSION = CompressionType.ZSTD
#: foxglove-sdk's writer's ZSTD level (the log-writer child's): zstd's fastest standard level, where the library's
#: default is 3. Its streaming compressor costs the child per record ~3,300 of ~35,500 instructions less (an fc
#: record with the Foxglove channels, bench/callgrind_logwriter.py) and keeps smaller tables in the cache between
#: the child's wake-ups; the files are ~4 % larger. The mcap package's writer compresses with zstandard's default.
ZSTD_LEVEL = 1


def number_schema(title: str, fields: dict[str, str]) -> dict[str, Any]:
    """A JSON schema for a flat record; ``fields`` maps name -> "number" | "integer" | "string" | "array"."""
    props: dict[str, Any] = {}
    for name, kind in fields.items():
        props[name] = {"type": "array", "items": {"type": "number"}} if kind == "array" else {"type": kind}
    return {"title": title, "type": "object", "properties": props}


class RecordFormat:
    """A fixed record shape: its JSON encoder (precompiled, far cheaper than ``json.dumps`` per message) and its
    binary form (``struct``, ``msgdef``, ``decode``: the module docstring's "Binary records").

    ``fields`` is a sequence of (name, kind): kind ``"int"`` or ``"float"`` is a scalar, an int n an array of n
    floats. ``exact=True`` writes JSON floats with ``repr`` (round-trips bit for bit); otherwise 9 significant
    digits. Values come flat, in field order. Non-finite floats fall back to ``json.dumps`` with null.
    ``title`` names the JSON schema and the ros2msg type (``quad_eso_sitl/msg/TITLE``), ``description`` goes in
    both (comment lines of the ros2msg text). ``encoding``: how a log
    channel of these records writes them (``AsyncMcapLog.record_channel``): ``"json"`` as JSON text, ``"cdr"``
    as binary records.
    """

    def __init__(self, title: str, fields: list[tuple[str, int | str]], *, exact: bool = False,
                 encoding: str = "json", description: str = "") -> None:
        if encoding not in ENCODINGS:
            raise ValueError(f"{title}: encoding must be one of {ENCODINGS}, not {encoding!r}")
        spec = "%r" if exact else "%.9g"
        parts = []
        kinds: dict[str, str] = {}
        for name, kind in fields:
            if "nan" in name.lower() or "inf" in name.lower() or not name.isidentifier():
                raise ValueError(f"field name {name!r} must be an identifier without 'nan'/'inf'")
            if kind == "int":
                parts.append(f'"{name}":%d')
                kinds[name] = "integer"
            elif kind == "float":
                parts.append(f'"{name}":{spec}')
                kinds[name] = "number"
            elif isinstance(kind, int) and kind > 0:
                parts.append(f'"{name}":[' + ",".join([spec] * kind) + "]")
                kinds[name] = "array"
            else:
                raise ValueError(f"field {name!r}: kind must be 'int', 'float' or a positive array length")
        self._template = "{" + ",".join(parts) + "}"
        self.title = title
        self.encoding = encoding
        self.fields = fields
        self.exact = exact
        self.width = sum(kind if isinstance(kind, int) else 1 for _, kind in fields)
        self.schema = number_schema(title, kinds)
        if description:
            self.schema["description"] = description
        self._int_positions = tuple(self._positions(fields, "int"))
        #: The binary record's layout: every value a little-endian float64, integer fields too (as the log pipe
        #: carries them: ``sitl_common.logwriter``).
        self.struct = struct.Struct(f"<{self.width}d")
        self.schema_name = SCHEMA_PREFIX + title
        lines = [f"# {title}: CDR little-endian, every field float64 in this order (sitl_common.mcaplog);",
                 f"# a field marked {INTEGER_MARK!r} holds a whole number (exact up to 2^53)"]
        lines += [f"# {text}" for text in description.splitlines()]
        for name, kind in fields:
            lines.append(f"float64 {name}  {INTEGER_MARK}" if kind == "int" else
                         f"float64 {name}" if kind == "float" else f"float64[{kind}] {name}")
        self.msgdef = "\n".join(lines) + "\n"
        self._slots: list[tuple[str, int, int, bool]] = []
        k = 0
        for name, kind in fields:
            n = kind if isinstance(kind, int) else 0
            self._slots.append((name, k, k + n, kind == "int"))
            k += n or 1

    def offset(self, name: str) -> int:
        """The index of field ``name``'s first value among the record's flat values."""
        for field, start, _, _ in self._slots:
            if field == name:
                return start
        raise KeyError(f"{self.title} has no field {name!r}")

    @staticmethod
    def _positions(fields: list[tuple[str, int | str]], wanted: str) -> list[int]:
        out, k = [], 0
        for _, kind in fields:
            if kind == wanted:
                out.append(k)
            k += kind if isinstance(kind, int) else 1
        return out

    def restore(self, values: tuple[float, ...]) -> tuple[float, ...]:
        """Values that crossed a pipe as doubles: make the integer fields ints again."""
        if not self._int_positions:
            return values
        out = list(values)
        try:
            for k in self._int_positions:
                out[k] = int(out[k])
        except (ValueError, OverflowError):  # a NaN or infinity sent for an integer: kept as the float it is
            for k in self._int_positions:
                out[k] = _whole(out[k])
        return tuple(out)

    @classmethod
    def from_msgdef(cls, schema_name: str, text: str) -> RecordFormat:
        """The format a ``msgdef`` describes (the reader's way back from a file's schema); ValueError if the text
        is not one (another ros2msg: nested types, other primitives, sequences)."""
        if not schema_name.startswith(SCHEMA_PREFIX):
            raise ValueError(f"schema {schema_name!r} is not a {SCHEMA_PREFIX}* record")
        fields: list[tuple[str, int | str]] = []
        for raw in text.splitlines():
            line, _, comment = raw.partition("#")
            parts = line.split()
            if not parts:
                continue
            if len(parts) != 2:
                raise ValueError(f"not a record field: {raw!r}")
            kind, name = parts
            if kind == "float64":
                fields.append((name, "int" if "#" + comment.rstrip() == INTEGER_MARK else "float"))
            elif kind.startswith("float64[") and kind.endswith("]") and kind[8:-1].isdigit():
                fields.append((name, int(kind[8:-1])))
            else:
                raise ValueError(f"not a record field type: {raw!r}")
        return cls(schema_name.removeprefix(SCHEMA_PREFIX), fields, encoding=CDR)

    def pack(self, values: tuple[float, ...]) -> bytes:
        """The values' binary record body (no CDR header): what the pipe carries and the message holds after
        ``CDR_HEADER``, every value as a little-endian float64."""
        return self.struct.pack(*values)

    def decode(self, data: bytes) -> dict[str, Any]:
        """A binary message (``CDR_HEADER`` + body) -> the record: integer fields as int, floats as float, arrays
        as lists of floats (the dict a JSON record of this format decodes to)."""
        if data[:4] != CDR_HEADER or len(data) != 4 + self.struct.size:
            raise ValueError(f"{self.title}: not a little-endian CDR record of {self.struct.size} bytes")
        values = self.struct.unpack_from(data, 4)
        try:
            return self._record(values, int)
        except (ValueError, OverflowError):  # a NaN or infinity in an integer field: left a float
            return self._record(values, _whole)

    def _record(self, values: tuple[float, ...], whole: Callable[[float], Any]) -> dict[str, Any]:
        """``decode``'s dict of the unpacked ``values``, integer fields through ``whole``."""
        return {name: (whole(values[a]) if is_int else values[a]) if b == a else list(values[a:b])
                for name, a, b, is_int in self._slots}

    def dtype(self) -> Any:
        """The numpy structured dtype of one binary message (header included): ``read_records``."""
        import numpy as np

        out: list[tuple[Any, ...]] = [("_cdr", "V4")]
        for name, kind in self.fields:
            out.append((name, "<f8") if not isinstance(kind, int) else (name, "<f8", (kind,)))
        return np.dtype(out)

    def encode(self, values: tuple[float, ...]) -> bytes:
        try:
            text = self._template % values
        except (ValueError, OverflowError):  # a NaN or infinity in an integer field (%d)
            return self._fallback(values)
        if "nan" in text or "inf" in text:
            return self._fallback(values)
        return text.encode()

    def _fallback(self, values: tuple[float, ...]) -> bytes:
        def clean(v: float) -> float | None:
            return v if math.isfinite(v) else None

        out: dict[str, Any] = {}
        k = 0
        for name, kind in self.fields:
            if isinstance(kind, int):
                out[name] = [clean(v) for v in values[k : k + kind]]
                k += kind
            else:
                v = values[k]
                out[name] = v if kind == "int" and not isinstance(v, float) else clean(v)
                k += 1
        return json.dumps(out).encode()


class McapLog:
    """One MCAP file. ``channel(...)`` registers a topic; ``write(channel, t_ns, record)`` appends a message.

    ``writer``: which implementation writes the container, both MCAP libraries of the field: ``"mcap"`` the
    ``mcap`` package's pure-Python ``Writer`` (~3-5 us and ~41,000 instructions a message here), ``"foxglove"``
    foxglove-sdk's (``foxglove.open_mcap``: the Rust ``mcap`` crate behind a private ``foxglove.Context``, ~1 us
    a message; the log-writer child's, ``sitl_common.logwriter.WRITER``). The files are the same to a reader but
    for details the format leaves to the writer: foxglove-sdk numbers a channel's messages from 1, writes a
    channel's schema and channel records with its first message (a channel without messages is not in the file)
    and names itself in the header. ``chunk_size`` and ``compression`` apply to both (foxglove-sdk's ZSTD at
    ``ZSTD_LEVEL``)."""

    def __init__(self, path: str | Path, *, chunk_size: int = CHUNK_BYTES,
                 compression: CompressionType = COMPRESSION, writer: str = "mcap") -> None:
        if writer not in WRITERS:
            raise ValueError(f"writer must be one of {WRITERS}, not {writer!r}")
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.writer = writer
        self._seq: dict[int, int] = {}
        self._fx_channels: list[Any] = []
        self.closed = False
        self.messages = 0
        if writer == "foxglove":
            import foxglove
            from foxglove import mcap as fx_mcap

            kinds = fx_mcap.MCAPCompression
            kind = {CompressionType.ZSTD: kinds.Zstd, CompressionType.LZ4: kinds.Lz4, CompressionType.NONE: None}[
                compression]
            self._fx = foxglove
            self._context = foxglove.Context()  # its own: no channel of this file reaches another sink
            options = fx_mcap.MCAPWriteOptions(compression=kind, chunk_size=chunk_size, compression_threads=0,
                                               compression_level=ZSTD_LEVEL if kind == kinds.Zstd else 0)
            self._fx_writer = foxglove.open_mcap(self.path, allow_overwrite=True, context=self._context,
                                                 writer_options=options)
        else:
            self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
            self._writer = Writer(self._stream, chunk_size=chunk_size, compression=compression)
            self._writer.start(profile="", library="quad-eso-sitl")

    def channel(self, topic: str, schema: dict[str, Any]) -> int:
        """Register a JSON channel with its JSON schema; returns the channel id."""
        return self.schema_channel(topic, schema_name=schema.get("title", topic), schema_encoding="jsonschema",
                                   schema_data=json.dumps(schema).encode(), message_encoding="json")

    def record_channel(self, topic: str, fmt: RecordFormat) -> int:
        """Register a binary channel of ``fmt``'s records (ros2msg schema, CDR messages: ``write_record``)."""
        return self.schema_channel(topic, schema_name=fmt.schema_name, schema_encoding=ROS2MSG,
                                   schema_data=fmt.msgdef.encode(), message_encoding=CDR)

    def write_record(self, channel_id: int, t_ns: int, fmt: RecordFormat, values: tuple[Any, ...]) -> None:
        """Append one binary record of ``fmt`` (flat values in field order) on a ``record_channel``."""
        self.write_raw(channel_id, t_ns, CDR_HEADER + fmt.pack(values))

    def schema_channel(self, topic: str, *, schema_name: str, schema_encoding: str, schema_data: bytes,
                       message_encoding: str) -> int:
        """Register a channel with a schema given as bytes (e.g. foxglove-sdk's protobuf schemas); messages go
        in with ``write_raw``, already encoded."""
        if self.writer == "foxglove":
            fx = self._fx
            self._fx_channels.append(fx.Channel(topic, message_encoding=message_encoding, context=self._context,
                                                schema=fx.Schema(name=schema_name, encoding=schema_encoding,
                                                                 data=schema_data)))
            return len(self._fx_channels) - 1
        schema_id = self._writer.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        channel_id = self._writer.register_channel(topic=topic, message_encoding=message_encoding,
                                                   schema_id=schema_id)
        self._seq[channel_id] = 0
        return channel_id

    def appender(self, channel_id: int) -> Callable[..., None]:
        """``append(data, t_ns)``: ``write_raw`` on ``channel_id`` at the least cost per call, for a hot loop
        (``sitl_common.logwriter.serve``): foxglove-sdk's channel's own ``log`` (the native channel's, without
        the Python wrapper's type checks: ``data`` is bytes), or a closure over the mcap ``Writer.add_message``.
        Not counted in :attr:`messages`; not to be called after ``close()``."""
        if self.writer == "foxglove":
            return self._fx_channels[channel_id].base.log
        add = self._writer.add_message
        seqs = self._seq

        def append(data: bytes, t_ns: int) -> None:
            seq = seqs[channel_id]
            seqs[channel_id] = seq + 1
            add(channel_id, t_ns, data, t_ns, seq)

        return append

    def write(self, channel_id: int, t_ns: int, record: dict[str, Any]) -> None:
        """Append ``record`` (JSON-serialisable; non-finite floats become null) at log time ``t_ns``."""
        try:
            data = json.dumps(record, allow_nan=False)
        except ValueError:
            data = json.dumps(_finite(record), allow_nan=False)
        self.write_raw(channel_id, t_ns, data.encode())

    def write_raw(self, channel_id: int, t_ns: int, data: bytes) -> None:
        """Append an already encoded message (JSON, CDR, protobuf: the channel's encoding)."""
        if self.closed:
            return
        if self.writer == "foxglove":
            self._fx_channels[channel_id].log(data, log_time=t_ns)
        else:
            seq = self._seq[channel_id]
            self._seq[channel_id] = seq + 1
            self._writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
        self.messages += 1

    def close(self) -> None:
        """Finish the file (summary, indexes). Idempotent."""
        if self.closed:
            return
        self.closed = True
        if self.writer == "foxglove":
            self._fx_writer.close()
            for channel in self._fx_channels:
                channel.close()
            return
        try:
            self._writer.finish()
        finally:
            self._stream.close()


def _whole(value: float) -> int | float:
    return int(value) if math.isfinite(value) else value


def _finite(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def is_complete(path: str | Path) -> bool:
    """True if ``path`` was finished (it ends with the summary and the footer), False if it was cut short."""
    try:
        with open(path, "rb") as stream:
            return make_reader(stream).get_summary() is not None
    except (McapError, OSError, ValueError, EOFError, struct.error):  # a cut file's tail read as a footer
        return False


class _Decoders:
    """Per channel of one file: how its messages become records (JSON, or one of our binary formats), or None
    for channels the reader skips (the Foxglove protobuf channels, foreign encodings)."""

    def __init__(self) -> None:
        self._by_channel: dict[int, Any] = {}

    def get(self, schema: Any, channel: Any) -> Any:
        dec = self._by_channel.get(channel.id, False)
        if dec is False:
            dec = None
            if channel.message_encoding == "json":
                dec = json.loads
            elif channel.message_encoding == CDR and schema is not None and schema.encoding == ROS2MSG:
                try:
                    dec = RecordFormat.from_msgdef(schema.name, schema.data.decode()).decode
                except (ValueError, UnicodeDecodeError):
                    dec = None
            self._by_channel[channel.id] = dec
        return dec


def read_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Every record of ``path`` (optionally only ``topics``) as (topic, log_time_ns, record): JSON messages and
    the binary records of a ``RecordFormat`` (decoded to the same dict); channels of other encodings (the
    Foxglove protobuf channels, ``sitl_common.foxglove_out``) are skipped. A file cut short (no summary) is read
    in file order up to its last complete chunk; the cut itself is not an error."""
    for topic, log_time, decode, data in _raw_messages(path, topics):
        yield topic, log_time, decode(data)


def _raw_messages(path: str | Path, topics: list[str] | None) -> Iterator[tuple[str, int, Any, bytes]]:
    decoders = _Decoders()
    if is_complete(path):
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for schema, channel, message in reader.iter_messages(topics=topics):
                decode = decoders.get(schema, channel)
                if decode is not None:
                    yield channel.topic, message.log_time, decode, message.data
        return
    with open(path, "rb") as stream:
        reader = NonSeekingReader(stream, validate_crcs=True)
        messages = reader.iter_messages(topics=topics, log_time_order=False)  # file order: nothing read ahead
        while True:
            try:
                schema, channel, message = next(messages)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, struct.error):  # the cut tail: what came before it stands
                return
            decode = decoders.get(schema, channel)
            if decode is not None:
                yield channel.topic, message.log_time, decode, message.data


def read_records(path: str | Path, topic: str) -> dict[str, Any]:
    """One binary channel (``/sim/state``, ``/fc/tick``) of ``path`` as numpy arrays, in one pass without a
    dict per record: ``{field: array}`` (int64 for an integer field, float64 for a float, float64 (N, n) for an
    array field) and
    ``"log_time_ns"``. Empty arrays if the topic has no messages; ValueError if its messages are not binary
    records (a JSON channel: use ``read_messages``)."""
    import numpy as np

    fmt: RecordFormat | None = None
    chunks: list[bytes] = []
    times: list[int] = []
    for topic_, log_time, decode, data in _raw_messages(path, [topic]):
        owner = getattr(decode, "__self__", None)
        if not isinstance(owner, RecordFormat):
            raise ValueError(f"{path}: {topic_} is not a binary record channel")
        if fmt is None:
            fmt = owner
        elif owner is not fmt and owner.fields != fmt.fields:
            raise ValueError(f"{path}: {topic_} changes its record format")
        chunks.append(data)
        times.append(log_time)
    if fmt is None:
        return {"log_time_ns": np.zeros(0, dtype=np.int64)}
    dtype = fmt.dtype()
    joined = b"".join(chunks)
    if len(joined) != dtype.itemsize * len(chunks) or any(c[:4] != CDR_HEADER for c in chunks):
        raise ValueError(f"{path}: {topic} holds a message that is not a {fmt.title} record")
    table = np.frombuffer(joined, dtype=dtype)
    out: dict[str, Any] = {name: table[name].astype(np.int64) if kind == "int" else np.ascontiguousarray(table[name])
                           for name, kind in fmt.fields}
    out["log_time_ns"] = np.array(times, dtype=np.int64)
    return out
