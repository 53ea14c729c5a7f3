from __future__ import annotations

import json
import math
from pathlib import Path

import pytest

from sitl_common.mcaplog import McapLog, RecordFormat, read_messages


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
