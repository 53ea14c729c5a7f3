from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sitl_common.mcaplog import McapLog, RecordFormat, is_complete, read_messages


def test_record_format_is_valid_json_and_exact(tmp_path: Path) -> None:
    fmt = RecordFormat("Tick", [("t_us", "int"), ("x", 3), ("e", "float")], exact=True)
    values = (123_456_789_012, 0.1, 1 / 3, -2.5e-17, math.pi)
    assert json.loads(fmt.encode(values)) == {"t_us": 123_456_789_012, "x": [0.1, 1 / 3, -2.5e-17], "e": math.pi}
    assert json.loads(fmt.encode((1, math.nan, 1.0, math.inf, 2.0))) == {"t_us": 1, "x": [None, 1.0, None], "e": 2.0}
    with pytest.raises(ValueError, match="kind"):
        RecordFormat("Bad", [("x", 0)])
    assert fmt.schema["properties"]["x"]["type"] == "array"


def test_log_round_trip(tmp_path: Path) -> None:
    path = tmp_path / "a.mcap"
    log = McapLog(path)
    fmt = RecordFormat("Tick", [("t_us", "int"), ("x", 2)])
    ch = log.channel("/tick", fmt.schema)
    for k in range(1000):
        log.write_raw(ch, k * 1000, fmt.encode((k, 0.5 * k, -1.0)))
    other = log.channel("/event", {"title": "Event", "type": "object"})
    log.write(other, 5, {"text": "hello"})
    log.close()
    log.close()  # idempotent
    msgs = list(read_messages(path))
    assert len(msgs) == 1001
    ticks = [m for m in msgs if m[0] == "/tick"]
    assert ticks[999][1] == 999_000 and ticks[999][2] == {"t_us": 999, "x": [499.5, -1.0]}
    assert next(iter(read_messages(path, topics=["/event"])))[2] == {"text": "hello"}


def test_async_log_writes_the_same_file_from_a_child(tmp_path: Path) -> None:
    from sitl_common.logwriter import AsyncMcapLog

    path = tmp_path / "b.mcap"
    log = AsyncMcapLog(path)
    fmt = RecordFormat("Tick", [("t_us", "int"), ("x", 2)], exact=True)
    ch = log.record_channel("/tick", fmt)
    ev = log.channel("/event", {"title": "Event", "type": "object"})
    for k in range(20_000):  # several flushes
        log.write_record(ch, k * 1000, (k * 2000, 0.1 * k, 1 / 3))
    log.write(ev, 7, {"text": "done"})
    log.close()
    log.close()
    ticks = list(read_messages(path, topics=["/tick"]))
    assert len(ticks) == 20_000
    assert ticks[12345][1] == 12_345_000
    assert ticks[12345][2] == {"t_us": 24_690_000, "x": [0.1 * 12345, 1 / 3]}  # exact doubles across the pipe
    assert next(iter(read_messages(path, topics=["/event"])))[2] == {"text": "done"}


def test_async_log_is_complete_when_the_writer_is_killed(tmp_path: Path) -> None:
    import os
    import select
    import signal
    import subprocess
    import sys

    script = (
        "import os, signal\n"
        "from sitl_common.logwriter import AsyncMcapLog\n"
        "from sitl_common.mcaplog import RecordFormat\n"
        f"log = AsyncMcapLog({str(tmp_path / 'c.mcap')!r})\n"
        "print(log._proc.pid, flush=True)\n"
        "ch = log.record_channel('/tick', RecordFormat('T', [('k', 'int')]))\n"
        "for k in range(5000):\n"
        "    log.write_record(ch, k, (k,))\n"
        "log.flush()\n"
        "os.kill(os.getpid(), signal.SIGKILL)\n"
    )
    proc = subprocess.run([sys.executable, "-c", script], check=False, timeout=60, capture_output=True, text=True)
    assert proc.returncode == -signal.SIGKILL
    writer_pid = int(proc.stdout.split()[0])
    try:
        pidfd = os.pidfd_open(writer_pid)
    except ProcessLookupError:
        pidfd = None  # already finished
    if pidfd is not None:
        ready, _, _ = select.select([pidfd], [], [], 30.0)  # wait for the orphaned writer to exit
        os.close(pidfd)
        assert ready, "the log writer did not finish after its parent was killed"
    assert sum(1 for _ in read_messages(tmp_path / "c.mcap")) == 5000


def test_a_file_cut_anywhere_reads_back_a_prefix_without_error(tmp_path: Path) -> None:
    """A writer killed mid-file leaves no summary: the reader returns the messages of every complete chunk, in
    order from the first, and stops at the cut; a finished file reads whole."""
    path = tmp_path / "full.mcap"
    log = McapLog(path, chunk_size=2048)
    ch = log.channel("/a", {"title": "a"})
    for i in range(600):
        log.write(ch, i * 1000, {"i": i, "pad": "x" * 40})
    log.close()
    data = path.read_bytes()
    assert is_complete(path) and [r["i"] for _, _, r in read_messages(path)] == list(range(600))
    lengths = []
    for cut in range(0, len(data), 97):
        part = tmp_path / "cut.mcap"
        part.write_bytes(data[:cut])
        got = [r["i"] for _, _, r in read_messages(part)]
        assert not is_complete(part)
        assert got == list(range(len(got)))  # a prefix: nothing out of order, nothing skipped
        lengths.append(len(got))
    assert lengths == sorted(lengths) and lengths[-1] > 550  # more survives the later the cut


def test_async_log_carries_packed_records_and_a_record_longer_than_its_buffer(tmp_path: Path) -> None:
    """The hand-off buffer is allocated once: packed records across many hand-offs, and a record longer than the
    buffer's room (which grows it), all arrive whole and in order."""
    from sitl_common.logwriter import BUFFER_BYTES, AsyncMcapLog, record_bytes

    path = tmp_path / "p.mcap"
    log = AsyncMcapLog(path)
    fmt = RecordFormat("Tick", [("t_us", "int"), ("x", 2)], exact=True)
    ch = log.record_channel("/tick", fmt)
    ev = log.channel("/event", {"title": "Event", "type": "object"})
    big = "x" * (BUFFER_BYTES + 1000)
    for k in range(10_000):
        log.write_packed(memoryview(record_bytes(ch, k * 1000, fmt, (k, 0.5 * k, -1.0 / 3))))
        if k == 6_000:
            log.write(ev, k * 1000, {"text": big})
    log.close()
    ticks = list(read_messages(path, topics=["/tick"]))
    assert [t for _, t, _ in ticks] == [k * 1000 for k in range(10_000)]
    assert ticks[7777][2] == {"t_us": 7777, "x": [0.5 * 7777, -1.0 / 3]}
    (event,) = read_messages(path, topics=["/event"])
    assert event[1] == 6_000_000 and event[2] == {"text": big}
