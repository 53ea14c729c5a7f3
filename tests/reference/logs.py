"""Finished MCAP log files of known content, for the log-download tests (``fc.onboard_logs``)."""

from __future__ import annotations

import os
from pathlib import Path

from sitl_common.mcaplog import McapLog, number_schema

TOPIC = "/test"


def finished_log(path: Path, records: int, mtime_s: int) -> bytes:
    """Write ``records`` records ``{"i": i, "x": i / 2}`` on :data:`TOPIC` to ``path``, finish the file, set its
    modification time to ``mtime_s`` (UTC s); return its bytes."""
    log = McapLog(path)
    ch = log.channel(TOPIC, number_schema("test", {"i": "integer", "x": "number"}))
    for i in range(records):
        log.write(ch, i * 1000, {"i": i, "x": i * 0.5})
    log.close()
    os.utime(path, (mtime_s, mtime_s))
    return path.read_bytes()
