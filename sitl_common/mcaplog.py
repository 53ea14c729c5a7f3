"""MCAP logs with JSON-schema channels (Foxglove opens and plots them), written with the ``mcap`` library.

``McapLog`` writes; ``read_messages`` reads back ``(topic, log_time_ns, record)``. ``close()`` finishes the file
(summary and index); the processes call it from their SIGINT/SIGTERM handling so a log is complete after
Ctrl-C or a kill. Chunks are small so a crashed writer loses at most the last chunk: ``read_messages`` reads a
file without its summary (its writer was killed) up to the last complete chunk and stops there without an
error; ``is_complete`` tells the two apart.
"""

from __future__ import annotations

import json
import math
import struct
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from mcap.exceptions import McapError
from mcap.reader import NonSeekingReader, make_reader
from mcap.writer import CompressionType, Writer


def number_schema(title: str, fields: dict[str, str]) -> dict[str, Any]:
    """A JSON schema for a flat record; ``fields`` maps name -> "number" | "integer" | "string" | "array"."""
    props: dict[str, Any] = {}
    for name, kind in fields.items():
        props[name] = {"type": "array", "items": {"type": "number"}} if kind == "array" else {"type": kind}
    return {"title": title, "type": "object", "properties": props}


class RecordFormat:
    """A precompiled JSON encoder for a fixed record shape: far cheaper than ``json.dumps`` per message.

    ``fields`` is a sequence of (name, kind): kind ``"int"`` or ``"float"`` is a scalar, an int n an array of n
    floats. ``exact=True`` writes floats with ``repr`` (round-trips bit for bit); otherwise 9 significant
    digits. Values come flat, in field order. Non-finite floats fall back to ``json.dumps`` with null.
    """

    def __init__(self, title: str, fields: list[tuple[str, int | str]], *, exact: bool = False) -> None:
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
        self.fields = fields
        self.exact = exact
        self.width = sum(kind if isinstance(kind, int) else 1 for _, kind in fields)
        self._int_positions = tuple(self._positions(fields, "int"))
        self.schema = number_schema(title, kinds)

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
        for k in self._int_positions:
            out[k] = int(out[k])
        return tuple(out)

    def encode(self, values: tuple[float, ...]) -> bytes:
        text = self._template % values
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
                out[name] = values[k] if kind == "int" else clean(values[k])
                k += 1
        return json.dumps(out).encode()


class McapLog:
    """One MCAP file. ``channel(...)`` registers a topic; ``write(channel, t_ns, record)`` appends a message."""

    def __init__(self, path: str | Path, *, chunk_size: int = 256 * 1024) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._stream = open(self.path, "wb")  # noqa: SIM115 - closed in close()
        self._writer = Writer(self._stream, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        self._writer.start(profile="", library="quad-eso-sitl")
        self._seq: dict[int, int] = {}
        self.closed = False
        self.messages = 0

    def channel(self, topic: str, schema: dict[str, Any]) -> int:
        """Register a JSON channel with its JSON schema; returns the channel id."""
        schema_id = self._writer.register_schema(
            name=schema.get("title", topic), encoding="jsonschema", data=json.dumps(schema).encode()
        )
        channel_id = self._writer.register_channel(topic=topic, message_encoding="json", schema_id=schema_id)
        self._seq[channel_id] = 0
        return channel_id

    def schema_channel(self, topic: str, *, schema_name: str, schema_encoding: str, schema_data: bytes,
                       message_encoding: str) -> int:
        """Register a channel with a schema given as bytes (e.g. foxglove-sdk's protobuf schemas); messages go
        in with ``write_raw``, already encoded."""
        schema_id = self._writer.register_schema(name=schema_name, encoding=schema_encoding, data=schema_data)
        channel_id = self._writer.register_channel(topic=topic, message_encoding=message_encoding,
                                                   schema_id=schema_id)
        self._seq[channel_id] = 0
        return channel_id

    def write(self, channel_id: int, t_ns: int, record: dict[str, Any]) -> None:
        """Append ``record`` (JSON-serialisable; non-finite floats become null) at log time ``t_ns``."""
        try:
            data = json.dumps(record, allow_nan=False)
        except ValueError:
            data = json.dumps(_finite(record), allow_nan=False)
        self.write_raw(channel_id, t_ns, data.encode())

    def write_raw(self, channel_id: int, t_ns: int, data: bytes) -> None:
        """Append an already JSON-encoded message."""
        if self.closed:
            return
        seq = self._seq[channel_id]
        self._seq[channel_id] = seq + 1
        self._writer.add_message(channel_id, log_time=t_ns, data=data, publish_time=t_ns, sequence=seq)
        self.messages += 1

    def close(self) -> None:
        """Finish the file (summary, indexes). Idempotent."""
        if self.closed:
            return
        self.closed = True
        try:
            self._writer.finish()
        finally:
            self._stream.close()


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
    except (McapError, OSError, ValueError, EOFError):
        return False


def read_messages(path: str | Path, topics: list[str] | None = None) -> Iterator[tuple[str, int, dict[str, Any]]]:
    """Every JSON message of ``path`` (optionally only ``topics``) as (topic, log_time_ns, record); channels of
    other encodings (the Foxglove protobuf channels, ``sitl_common.foxglove_out``) are skipped. A file cut
    short (no summary) is read in file order up to its last complete chunk; the cut itself is not an error."""
    if is_complete(path):
        with open(path, "rb") as stream:
            reader = make_reader(stream)
            for _schema, channel, message in reader.iter_messages(topics=topics):
                if channel.message_encoding == "json":
                    yield channel.topic, message.log_time, json.loads(message.data)
        return
    with open(path, "rb") as stream:
        reader = NonSeekingReader(stream, validate_crcs=True)
        messages = reader.iter_messages(topics=topics, log_time_order=False)  # file order: nothing read ahead
        while True:
            try:
                _schema, channel, message = next(messages)
            except StopIteration:
                return
            except (McapError, EOFError, ValueError, struct.error):  # the cut tail: what came before it stands
                return
            if channel.message_encoding == "json":
                yield channel.topic, message.log_time, json.loads(message.data)
