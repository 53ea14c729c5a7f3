"""The binary log records (sitl_common.mcaplog "Binary records": ros2msg schema, CDR messages) and the writer
child's pipe parsing (sitl_common.logwriter.serve)."""

from __future__ import annotations

import io
import json
import math
import struct
from pathlib import Path

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_ros2._dynamic import serialize_dynamic
from mcap_ros2.decoder import DecoderFactory

from fc.log import TICK_FORMAT
from simlink.link.fastlink import STATE_FORMAT
from sitl_common import logwriter
from sitl_common.logwriter import AsyncMcapLog
from sitl_common.mcaplog import CDR_HEADER, McapLog, RecordFormat, read_messages, read_records

FMT = RecordFormat("Probe", [("t_us", "int"), ("flag", "int"), ("x", 3), ("e", "float"), ("w", 2)], encoding="cdr")
# Doubles a 9-digit text would not keep, the edges of the floats, signed zero, NaN and infinities.
SPECIAL = [0.1, 1 / 3, -2.5e-17, math.pi, -0.0, 5e-324, 2.2250738585072014e-308, 1.7976931348623157e308,
           math.nan, math.inf, -math.inf, 123456.78901234567]


def _bits(values: list) -> list:
    """Floats as their bit patterns (NaN == NaN, -0.0 != 0.0), ints as they are."""
    return [struct.pack("<d", v) if isinstance(v, float) else v for v in values]


def _flat(rec: dict) -> list:
    out: list = []
    for name, kind in FMT.fields:
        out.extend(rec[name] if isinstance(kind, int) else [rec[name]])
    return out


def _records(n: int, rng: np.random.Generator) -> list[tuple]:
    out = []
    for k in range(n):
        floats = rng.standard_normal(6) * 10.0 ** rng.integers(-300, 300, size=6)
        floats[k % 6] = SPECIAL[k % len(SPECIAL)]
        t_us = [0, 1, -1, 2**53, -(2**53), 123_456_789_012_345][k % 6] if k < 6 else k * 2000  # exact as f64
        out.append((t_us, k % 2, *floats.tolist()))
    return out


def test_a_binary_record_round_trips_every_field_bit_for_bit(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    values = _records(300, rng)
    path = tmp_path / "a.mcap"
    log = McapLog(path)
    ch = log.record_channel("/probe", FMT)
    for k, v in enumerate(values):
        log.write_record(ch, k * 1000, FMT, v)
    log.close()
    got = list(read_messages(path))
    assert [t for _, t, _ in got] == [k * 1000 for k in range(300)]
    assert [_bits(_flat(r)) for _, _, r in got] == [_bits(list(v)) for v in values]
    assert got[0][2] == {"t_us": 0, "flag": 0, "x": got[0][2]["x"], "e": got[0][2]["e"], "w": got[0][2]["w"]}
    assert all(type(r["t_us"]) is int and type(r["e"]) is float and len(r["x"]) == 3 for _, _, r in got)
    table = read_records(path, "/probe")  # the bulk path: the same values
    assert table["t_us"].dtype == np.int64 and table["e"].dtype == np.float64 and table["x"].shape == (300, 3)
    assert table["t_us"].tolist() == [v[0] for v in values]
    assert table["log_time_ns"].tolist() == [k * 1000 for k in range(300)]
    assert np.array_equal(table["x"].view(np.int64), np.array([v[2:5] for v in values]).view(np.int64))
    assert np.array_equal(table["w"].view(np.int64), np.array([v[6:8] for v in values]).view(np.int64))


def test_the_schema_is_ros2msg_text_that_the_reference_cdr_codec_reads_as_we_write_it(tmp_path: Path) -> None:
    """Foxglove decodes the channels natively; mcap-ros2-support (the mcap project's own ROS 2 codec) stands in
    for it: it parses our schema text, decodes our messages to the same values and encodes the same bytes."""
    assert TICK_FORMAT.msgdef.splitlines()[2:] == [
        "float64 t_us  # integer", "float64 case_t_us  # integer", "float64 armed  # integer", "float64[12] meas",
        "float64[11] sp", "float64[4] u_raw", "float64[4] u_clip", "float64[6] z1", "float64[6] z2", "float64[6] z3"]
    assert STATE_FORMAT.msgdef.splitlines()[2:] == [
        "float64 t_us  # integer", "float64 case_t_us  # integer", "float64 released  # integer",
        "float64 landed  # integer", "float64[12] state", "float64[6] d", "float64[4] controls", "float64[4] applied",
        "float64[12] meas", "float64[3] wind", "float64 dropped  # integer"]
    assert TICK_FORMAT.msgdef.startswith("#") and TICK_FORMAT.schema_name == "quad_eso_sitl/msg/FcTick"
    rng = np.random.default_rng(3)
    for fmt in (TICK_FORMAT, STATE_FORMAT, FMT):
        path = tmp_path / f"{fmt.title}.mcap"
        log = McapLog(path)
        ch = log.record_channel("/r", fmt)
        sent = []
        for k in range(20):
            v = fmt.restore(tuple((rng.integers(-10**15, 10**15, size=fmt.width) * 1e-3).tolist()))
            sent.append(v)
            log.write_record(ch, k, fmt, v)
        log.close()
        ours = [r for _, _, r in read_messages(path)]
        with open(path, "rb") as f:
            reader = make_reader(f, decoder_factories=[DecoderFactory()])
            theirs = [(s, c, m, d) for s, c, m, d in reader.iter_decoded_messages()]
        assert {(s.encoding, c.message_encoding, s.name) for s, c, _, _ in theirs} == {
            ("ros2msg", "cdr", fmt.schema_name)}
        encode = serialize_dynamic(fmt.schema_name, fmt.msgdef)[fmt.schema_name]
        for rec, (_, _, message, decoded) in zip(ours, theirs, strict=True):
            for name, kind in fmt.fields:
                value = getattr(decoded, name)
                assert (list(value) if isinstance(kind, int) else value) == rec[name]
            assert encode(rec) == message.data  # the reference encoder writes exactly our bytes
            assert message.data[:4] == CDR_HEADER and len(message.data) == 4 + 8 * fmt.width


def test_format_from_its_schema_text_and_foreign_schemas_are_refused() -> None:
    back = RecordFormat.from_msgdef(TICK_FORMAT.schema_name, TICK_FORMAT.msgdef)
    assert back.fields == [tuple(f) for f in TICK_FORMAT.fields] and back.msgdef == TICK_FORMAT.msgdef
    for name, text in (("quad_eso_sitl/msg/X", "float32 x\n"), ("quad_eso_sitl/msg/X", "float64[] x\n"),
                       ("quad_eso_sitl/msg/X", "int64 x\n"),
                       ("quad_eso_sitl/msg/X", "geometry_msgs/Point p\n"), ("other/msg/X", "float64 x\n")):
        with pytest.raises(ValueError):
            RecordFormat.from_msgdef(name, text)
    with pytest.raises(ValueError, match="encoding"):
        RecordFormat("Bad", [("x", "float")], encoding="protobuf")
    with pytest.raises(ValueError, match="not a little-endian CDR record"):
        FMT.decode(b"\x00\x00\x00\x00" + bytes(8 * FMT.width))  # big-endian header
    with pytest.raises(ValueError, match="not a little-endian CDR record"):
        FMT.decode(CDR_HEADER + bytes(8))


def test_a_foreign_cdr_channel_is_skipped_and_read_records_refuses_json(tmp_path: Path) -> None:
    path = tmp_path / "mixed.mcap"
    log = McapLog(path)
    foreign = log.schema_channel("/other", schema_name="std_msgs/msg/Float64", schema_encoding="ros2msg",
                                 schema_data=b"float64 data\n", message_encoding="cdr")
    log.write_raw(foreign, 1, CDR_HEADER + struct.pack("<d", 2.0))
    js = log.channel("/json", {"title": "j"})
    log.write(js, 2, {"a": 1})
    rec = log.record_channel("/r", FMT)
    log.write_record(rec, 3, FMT, (1, 0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0))
    log.close()
    assert [(t, r.get("t_us", r)) for t, _, r in read_messages(path)] == [("/json", {"a": 1}), ("/r", 1)]
    with pytest.raises(ValueError, match="not a binary record channel"):
        read_records(path, "/json")
    assert read_records(path, "/none")["log_time_ns"].size == 0


def test_a_file_the_child_wrote_reads_back_what_was_sent(tmp_path: Path) -> None:
    """Through the real pipe and child: write_record and write_record_bytes (a head and a packed body, as fc and
    simlink log; numpy scalars in the head), an integer field given a float read back as int() of it, as the
    JSON records had it, a JSON channel beside."""
    rng = np.random.default_rng(5)
    values = _records(6000, rng)  # several flushes of the parent's buffer and several reads of the child's
    path = tmp_path / "child.mcap"
    log = AsyncMcapLog(path)
    ch = log.record_channel("/probe", FMT)
    ev = log.channel("/event", {"title": "Event", "type": "object"})
    for k, v in enumerate(values):
        if k % 3 == 0:
            log.write_record(ch, k * 1000, v)
        elif k % 3 == 1:
            log.write_record_bytes(ch, k * 1000, v[:2], np.array(v[2:], dtype="<f8").tobytes())
        else:
            log.write_record_bytes(ch, k * 1000, (np.int64(v[0]), np.bool_(v[1]), v[2]),
                                   struct.pack("<5d", *v[3:]))
    log.write_record(ch, 6000 * 1000, (7.9, True, *(1.0,) * 6))  # a float for an int field: int() as before
    log.write(ev, 7, {"text": "done"})
    with pytest.raises(ValueError, match="values for a channel"):
        log.write_record_bytes(ch, 0, (1,), bytes(8))
    log.close()
    got = [r for _, _, r in read_messages(path, topics=["/probe"])]
    assert len(got) == 6001
    assert [_bits(_flat(r)) for r in got[:6000]] == [_bits(list(v)) for v in values]
    assert got[6000]["t_us"] == 7 and got[6000]["flag"] == 1
    assert next(iter(read_messages(path, topics=["/event"])))[2] == {"text": "done"}


class _Trickle(io.RawIOBase):
    """A pipe that hands the child its bytes in pieces of random sizes (1 byte and up)."""

    def __init__(self, data: bytes, rng: np.random.Generator) -> None:
        self.data, self.pos, self.rng = data, 0, rng

    def readable(self) -> bool:
        return True

    def readinto(self, buffer: memoryview) -> int:  # type: ignore[override]
        size = int(self.rng.choice([1, 2, 7, 13, 50, 500, 5000]))
        out = self.data[self.pos:self.pos + min(size, len(buffer))]
        buffer[:len(out)] = out
        self.pos += len(out)
        return len(out)


def _stream(values: list[tuple], json_every: int = 10) -> bytes:
    out = bytearray(logwriter.channel_bytes(0, "/probe", FMT.schema, FMT))
    jfmt = RecordFormat("JsonProbe", FMT.fields, exact=True)
    out += logwriter.channel_bytes(1, "/json_probe", jfmt.schema, jfmt)
    out += logwriter.channel_bytes(2, "/event", {"title": "e"}, None)
    for k, v in enumerate(values):
        out += logwriter.record_bytes(0, k, FMT, v)
        if k % json_every == 0:
            out += logwriter.record_bytes(1, k, jfmt, v)
            body = b'{"k": %d}' % k
            out += struct.pack("<cHqI", b"J", 2, k, len(body)) + body
    return bytes(out)


def test_the_child_parses_the_pipe_however_its_reads_split_it(tmp_path: Path) -> None:
    rng = np.random.default_rng(9)
    values = [v for v in _records(1500, rng) if all(math.isfinite(x) for x in v[2:])]  # JSON: finite floats
    data = _stream(values)
    whole, pieces = tmp_path / "whole.mcap", tmp_path / "pieces.mcap"
    assert logwriter.serve(str(whole), io.BufferedReader(io.BytesIO(data))) == 0
    assert logwriter.serve(str(pieces), _Trickle(data, rng)) == 0  # type: ignore[arg-type]
    a, b = list(read_messages(whole)), list(read_messages(pieces))
    assert len(a) == len(values) + 2 * len(range(0, len(values), 10))
    assert [(t, n, _bits(_flat(r)) if t != "/event" else r) for t, n, r in a] == \
        [(t, n, _bits(_flat(r)) if t != "/event" else r) for t, n, r in b]
    probes = [r for t, _, r in a if t == "/probe"]
    assert [_bits(_flat(r)) for r in probes] == [_bits(list(v)) for v in values]
    json_probes = [r for t, _, r in a if t == "/json_probe"]
    assert json_probes == [probes[k] for k in range(0, len(values), 10)]  # exact JSON: the same values


def test_a_message_longer_than_the_childs_read_buffer_is_read_whole(tmp_path: Path) -> None:
    """The child reads into one buffer of READ_BYTES; a message longer than that (a large JSON record) grows it,
    whichever way the reads split the stream, and what follows is read as before."""
    rng = np.random.default_rng(5)
    values = _records(40, rng)
    big = json.dumps({"t_us": 7, "event": "x" * (2 * logwriter.READ_BYTES + 123)}).encode()
    data = bytearray(_stream(values[:20]))
    data += struct.pack("<cHqI", b"J", 2, 7_000, len(big)) + big
    for k, v in enumerate(values[20:], start=20):
        data += logwriter.record_bytes(0, k, FMT, v)
    for name, stream in (("whole", io.BufferedReader(io.BytesIO(bytes(data)))), ("pieces", _Trickle(bytes(data), rng))):
        path = tmp_path / f"{name}.mcap"
        assert logwriter.serve(str(path), stream) == 0  # type: ignore[arg-type]
        got = list(read_messages(path))
        events = [r for t, _, r in got if t == "/event"]
        assert events[-1] == json.loads(big)
        probes = [r for t, _, r in got if t == "/probe"]
        assert [_bits(_flat(r)) for r in probes] == [_bits(list(v)) for v in values]


def test_a_corrupt_stream_ends_the_file_with_what_came_before(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    values = _records(50, np.random.default_rng(1))
    good = _stream(values, json_every=1000)
    bad = [good + b"X" + bytes(20),  # an unknown record kind
           good + logwriter.record_bytes(5, 0, FMT, values[0]),  # a channel never registered
           good + struct.pack("<cHqH", b"R", 0, 0, 3) + bytes(24)]  # a record of the wrong width
    for k, data in enumerate(bad):
        path = tmp_path / f"bad{k}.mcap"
        assert logwriter.serve(str(path), io.BufferedReader(io.BytesIO(data))) == 1
        assert "corrupt stream" in capsys.readouterr().err
        got = [r for _, _, r in read_messages(path, topics=["/probe"])]
        assert [_bits(_flat(r)) for r in got] == [_bits(list(v)) for v in values]
    cut = tmp_path / "cut.mcap"  # the parent died mid-record: every whole record before it
    assert logwriter.serve(str(cut), io.BufferedReader(io.BytesIO(good[:-5]))) == 0
    assert len(list(read_messages(cut, topics=["/probe"]))) == 49


def _flight_logs(flight_dir: Path, *, binary: bool, rng: np.random.Generator) -> None:
    """sim.mcap and fc.mcap of a short made-up flight: fc armed from tick 20, simlink a few exchanges ahead."""
    flight_dir.mkdir()
    tick = TICK_FORMAT if binary else RecordFormat("FcTick", TICK_FORMAT.fields, exact=True)
    state = STATE_FORMAT if binary else RecordFormat("SimState", STATE_FORMAT.fields, exact=True)
    for name, fmt, topic in (("fc", tick, "/fc/tick"), ("sim", state, "/sim/state")):
        log = McapLog(flight_dir / f"{name}.mcap")
        ch = log.record_channel(topic, fmt) if binary else log.channel(topic, fmt.schema)
        for k in range(120):
            t_us = (k + (3 if name == "sim" else 0)) * 2000
            head = (t_us, t_us - 40_000, int(k >= 20)) if name == "fc" else (t_us, t_us - 40_000, int(k >= 20), 0)
            values = (*head, *(rng.standard_normal(fmt.width - len(head)) * 3.0).tolist())
            if binary:
                log.write_record(ch, t_us * 1000, fmt, values)
            else:
                log.write_raw(ch, t_us * 1000, fmt.encode(values))
        log.close()


def test_the_trace_of_binary_logs_is_the_trace_of_the_same_records_as_json(tmp_path: Path) -> None:
    """gcs_scripts.experiments.logs reads binary logs in one numpy pass (read_records) and JSON logs row by row:
    the same records give the same trace, exactly."""
    from gcs_scripts.experiments.logs import trace_from_logs

    bounds = (20.0, 50.0, 50.0, 10.0)
    _flight_logs(tmp_path / "bin", binary=True, rng=np.random.default_rng(2))
    _flight_logs(tmp_path / "json", binary=False, rng=np.random.default_rng(2))
    a = trace_from_logs(tmp_path / "bin", bounds=bounds)
    b = trace_from_logs(tmp_path / "json", bounds=bounds)
    assert a.t_s.shape == (100,) and a.t_s[0] == 0.0  # sim rows from the arm tick to fc's last tick
    for name in a.__dataclass_fields__:
        assert np.array_equal(getattr(a, name), getattr(b, name)), name
    assert np.array_equal(a.state, read_records(tmp_path / "bin" / "sim.mcap", "/sim/state")["state"][17:117])


def test_a_non_finite_integer_field_reads_back_as_the_float_it_is(tmp_path: Path) -> None:
    path = tmp_path / "nan.mcap"
    log = McapLog(path)
    ch = log.record_channel("/r", FMT)
    log.write_record(ch, 1, FMT, (math.nan, math.inf, *(0.5,) * 6))
    log.close()
    ((_, _, rec),) = list(read_messages(path))
    assert math.isnan(rec["t_us"]) and rec["flag"] == math.inf and rec["x"] == [0.5] * 3


def _mixed_file(path: Path, writer: str) -> None:
    log = McapLog(path, writer=writer, chunk_size=4096)
    rec = log.record_channel("/r", FMT)
    js = log.channel("/json", {"title": "j", "type": "object"})
    raw = log.schema_channel("/proto", schema_name="x.Y", schema_encoding="protobuf", schema_data=b"\x01",
                             message_encoding="protobuf")
    append = log.appender(rec)
    for k in range(400):
        values = (k, k % 2, 0.1 * k, 1 / 3, -0.0, math.pi, 2.0**-1074, 1e300)
        if k % 2:
            log.write_record(rec, k * 1000, FMT, values)
        else:
            append(CDR_HEADER + FMT.pack(values), k * 1000)
        if k % 50 == 0:
            log.write(js, k * 1000 + 1, {"k": k, "nan": math.nan})
            log.write_raw(raw, k * 1000 + 2, b"\x08\x01")
    log.close()
    log.close()


def test_both_mcap_writers_write_files_that_read_the_same(tmp_path: Path) -> None:
    """McapLog's two writers (the mcap package's, foxglove-sdk's: the child's): the same messages, times and
    bytes read back, the same records; foxglove-sdk's file is indexed and summarised too."""
    got = {}
    for writer in ("mcap", "foxglove"):
        path = tmp_path / f"{writer}.mcap"
        _mixed_file(path, writer)
        with open(path, "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            assert summary is not None and summary.statistics.message_count == 400 + 8 + 8
            assert len(summary.chunk_indexes) > 5  # 4 KiB chunks
            assert {ci.compression for ci in summary.chunk_indexes} == {"zstd"}  # foxglove-sdk's at ZSTD_LEVEL
            got[writer] = [(c.topic, c.message_encoding, s.encoding, s.name, m.log_time, m.publish_time, m.data)
                           for s, c, m in reader.iter_messages()]
        assert next(r for t, _, r in read_messages(path) if t == "/json") == {"k": 0, "nan": None}
    assert got["mcap"] == got["foxglove"]
    with pytest.raises(ValueError, match="writer"):
        McapLog(tmp_path / "x.mcap", writer="rosbag")


def test_a_foxglove_written_file_cut_anywhere_reads_back_a_prefix(tmp_path: Path) -> None:
    path = tmp_path / "full.mcap"
    _mixed_file(path, "foxglove")
    data = path.read_bytes()
    whole = [r["t_us"] for t, _, r in read_messages(path) if t == "/r"]
    assert whole == list(range(400))
    lengths = []
    for cut in range(0, len(data), 211):
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        got = [r["t_us"] for t, _, r in read_messages(part) if t == "/r"]
        assert got == list(range(len(got)))  # a prefix: nothing out of order, nothing skipped
        lengths.append(len(got))
    assert lengths == sorted(lengths) and lengths[-1] > 350


def test_the_child_takes_a_nan_in_an_integer_field_of_a_json_or_derived_record(tmp_path: Path) -> None:
    """restore() makes integer fields ints for the JSON text and the Foxglove derivers: a NaN there (anything a
    logging process could send) stays a float instead of ending the writer."""
    jfmt = RecordFormat("J", [("t_us", "int"), ("x", 2)])
    assert jfmt.restore((math.nan, 1.0, 2.0))[0] != jfmt.restore((math.nan, 1.0, 2.0))[0]  # NaN, not an int
    assert jfmt.restore((3.0, 1.0, 2.0)) == (3, 1.0, 2.0) and type(jfmt.restore((3.0, 1.0, 2.0))[0]) is int
    data = bytearray(logwriter.channel_bytes(0, "/fc/tick", TICK_FORMAT.schema, TICK_FORMAT))
    data += logwriter.channel_bytes(1, "/j", jfmt.schema, jfmt)
    data += logwriter.record_bytes(0, 0, TICK_FORMAT, (math.nan, math.inf, 1.0, *(0.0,) * (TICK_FORMAT.width - 3)))
    data += logwriter.record_bytes(1, 0, jfmt, (math.nan, 1.0, 2.0))
    path = tmp_path / "nan.mcap"
    assert logwriter.serve(str(path), io.BufferedReader(io.BytesIO(bytes(data)))) == 0
    got = {t: r for t, _, r in read_messages(path)}
    assert math.isnan(got["/fc/tick"]["t_us"]) and got["/j"] == {"t_us": None, "x": [1.0, 2.0]}


def test_a_fields_offset_is_its_first_value_among_the_flat_values() -> None:
    """RecordFormat.offset: where simlink's compiled record writers put each field of /sim/state (the order and
    widths of STATE_FORMAT's msgdef above); an unknown name raises."""
    assert [STATE_FORMAT.offset(name) for name in ("t_us", "landed", "state", "d", "controls", "applied", "meas",
                                                   "wind", "dropped")] == [0, 3, 4, 16, 22, 26, 30, 42, 45]
    assert STATE_FORMAT.width == 46
    with pytest.raises(KeyError, match="no field 'x'"):
        STATE_FORMAT.offset("x")
