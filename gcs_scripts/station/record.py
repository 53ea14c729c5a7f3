"""The GCS-side recorder (``sitl log``): every MAVLink message received, one MCAP channel per message type.

Records are pymavlink's ``to_dict()`` (field names as in the MAVLink definitions); log time is the
recorder's wall clock (a GCS is a real-world process), and records carrying ``time_boot_ms`` or
``time_usec`` keep it as a field, so plots can use the vehicle's simulated time.
"""

from __future__ import annotations

import signal
import threading
import time
from pathlib import Path
from typing import Any

from sitl_common.mcaplog import McapLog


class GcsRecorder:
    """Callable on each pymavlink message; ``close()`` finishes the MCAP file.

    ``deferred``: keep each message (and its arrival time) until ``close()`` and encode them there, so that the
    receive loop pays a list append per message instead of a decode and a JSON record (~35 us: a script that
    records while it streams setpoints falls behind a vehicle at ``--speed max`` otherwise); for flights of a
    bounded length (the messages stay in memory), not for ``sitl log``, whose file is written as it goes.
    ``writer``: the MCAP library that writes the file (``sitl_common.mcaplog.McapLog``)."""

    def __init__(self, path: str | Path, *, deferred: bool = False, writer: str = "mcap") -> None:
        self.log = McapLog(path, writer=writer)
        self._channels: dict[str, int] = {}
        self.count = 0
        self._pending: list[tuple[int, Any]] | None = [] if deferred else None

    def __call__(self, msg: Any) -> None:
        pending = self._pending
        if pending is not None:
            pending.append((time.time_ns(), msg))
            return
        self._write(time.time_ns(), msg)

    def _write(self, t_ns: int, msg: Any) -> None:
        kind = msg.get_type()
        channel = self._channels.get(kind)
        if channel is None:
            channel = self.log.channel(f"/mavlink/{kind}", {"title": kind, "type": "object"})
            self._channels[kind] = channel
        record = msg.to_dict()
        record["_src"] = [msg.get_srcSystem(), msg.get_srcComponent()]
        for key, value in list(record.items()):
            if isinstance(value, bytes | bytearray):
                record[key] = list(value)
        self.log.write(channel, t_ns, record)
        self.count += 1

    def close(self) -> None:
        pending, self._pending = self._pending, None
        for t_ns, msg in pending or ():
            self._write(t_ns, msg)
        self.log.close()


def record_until_signalled(url: str, out: Path, *, duration_s: float | None = None) -> int:
    """``sitl log``: record everything arriving at ``url`` until Ctrl-C/SIGTERM (or ``duration_s``)."""
    from gcs_scripts.station.client import Vehicle

    recorder = GcsRecorder(out)
    vehicle = Vehicle(url, on_message=recorder)
    stop = threading.Event()

    def on_signal(signum: int, frame: object) -> None:
        stop.set()

    signal.signal(signal.SIGINT, on_signal)
    signal.signal(signal.SIGTERM, on_signal)
    print(f"sitl log: recording {url} -> {out}; Ctrl-C stops", flush=True)
    end = None if duration_s is None else time.monotonic() + duration_s
    try:
        while not stop.is_set() and (end is None or time.monotonic() < end):
            vehicle.recv(0.2)
        while vehicle.recv(0.05) is not None:  # what already arrived is recorded too
            pass
    finally:
        recorder.close()
        vehicle.close()
    print(f"sitl log: {recorder.count} messages written to {out}", flush=True)
    return 0
