"""The GCS recorder (gcs.mcap): recording deferred to ``close()`` writes what recording at once writes."""

from __future__ import annotations

import time
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

from gcs_scripts.station.record import GcsRecorder
from sitl_common.mcaplog import is_complete, read_messages


def _messages() -> list:
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    decoder = mavlink.MAVLink(None)
    frames = []
    for i in range(50):
        frames.append(mav.attitude_encode(20 * i, 0.1 * i, -0.2, 0.3, 0.01, 0.02, 0.03).pack(mav))
        frames.append(mav.local_position_ned_encode(20 * i, 1.0, 2.0, -3.0 * i, 0.1, 0.2, 0.3).pack(mav))
        if i % 10 == 0:
            frames.append(mav.heartbeat_encode(2, 12, 157, 6 << 16, 4).pack(mav))
            frames.append(mav.statustext_encode(6, f"note {i}".encode()).pack(mav))
    return [decoder.decode(bytearray(f)) for f in frames]


def test_deferred_recording_writes_the_records_and_arrival_times_recording_at_once_writes(tmp_path: Path) -> None:
    messages = _messages()
    now = GcsRecorder(tmp_path / "now.mcap")
    later = GcsRecorder(tmp_path / "later.mcap", deferred=True, writer="foxglove")
    before_ns = time.time_ns()
    for m in messages:
        now(m)
        later(m)
    after_ns = time.time_ns()
    assert not (tmp_path / "later.mcap").exists() or not is_complete(tmp_path / "later.mcap")
    now.close()
    later.close()
    assert now.count == later.count == len(messages) == 110
    got_now = list(read_messages(tmp_path / "now.mcap"))
    got_later = list(read_messages(tmp_path / "later.mcap"))
    assert [(t, r) for t, _, r in got_later] == [(t, r) for t, _, r in got_now]
    assert got_later[0][2] == {**messages[0].to_dict(), "_src": [1, 1]}
    times = [t for _, t, _ in got_later]  # each message's arrival, not the close's
    assert times == sorted(times) and before_ns <= times[0] and times[-1] <= after_ns
