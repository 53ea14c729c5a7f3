"""What the plant process reports: its events (one line on stderr each, unless quiet, and a ``/sim/event``
message) and the hand-off of the ``/sim/state`` records the exchanges packed (``HotPath.take_log``) to the log
writer, the records before an event first."""

from __future__ import annotations

from typing import Any, TextIO

from mavlean import Parser
from simlink.link.fastlink import STATE_FORMAT
from simlink.link.hotpath import LOG_BYTES, RECORD_BYTES, HotPath
from simlink.link.lockstep import Lockstep
from sitl_common.logwriter import AsyncMcapLog

EVENT_SCHEMA: dict[str, Any] = {
    "title": "SimEvent",
    "type": "object",
    "properties": {
        "t_us": {"type": "integer"},
        "case_t_us": {"type": "integer"},
        "event": {"type": "string"},
        "text": {"type": "string"},
    },
}


class Events:
    """The plant process's log (None: none) and event lines."""

    __slots__ = ("_event_ch", "err", "hot", "log", "quiet", "state_channel")

    def __init__(self, *, log: AsyncMcapLog | None, quiet: bool, err: TextIO) -> None:
        self.log = log
        self.quiet = quiet
        self.err = err
        self.hot: HotPath | None = None
        #: The ``/sim/state`` channel (None: no log), for the HotPath that packs the records.
        self.state_channel = None if log is None else log.record_channel("/sim/state", STATE_FORMAT)
        self._event_ch = None if log is None else log.channel("/sim/event", EVENT_SCHEMA)

    @property
    def log_cap(self) -> int:
        """Bytes of records the log area collects before a hand-off: one record when the log feeds a live view."""
        return RECORD_BYTES if getattr(self.log, "live", False) else LOG_BYTES

    def flush(self) -> None:
        """Hand the records packed in ``hot``'s log area to the log writer (before anything else is written)."""
        if self.log is not None and self.hot is not None:
            packed = self.hot.take_log()
            if packed is not None:
                self.log.write_packed(packed, count=len(packed) // RECORD_BYTES)

    def event(self, event: str, text: str, *, t_us: int, case_t_us: int) -> None:
        """One event at state time ``t_us``: ``simlink: TEXT (t_us=T)`` on ``err`` and a ``/sim/event`` message."""
        self.flush()  # the records before the event go first
        if not self.quiet:
            print(f"simlink: {text} (t_us={t_us})", file=self.err, flush=True)
        if self.log is not None:
            self.log.write(self._event_ch, t_us * 1000,
                           {"t_us": t_us, "case_t_us": case_t_us, "event": event, "text": text})


def counters(*, lockstep: Lockstep, parser: Parser, record: Any, case_t_us: int) -> dict[str, int]:
    """Everything the link counted (the exit line prints these): the lockstep's replies and resends, the link
    record's counters (``hotpath.LINK``), the parser's damaged frames (bad_frames = bad_crc + truncated +
    unknown_id + bad_flags; bad_datagrams = datagrams without a single valid frame)."""
    ls, p, r = lockstep, parser, record
    return {
        "exchanges": ls.exchanges,
        "resends": ls.resends,
        "stale": int(r["stale"]),
        "duplicate": int(r["duplicate"]),
        "future": int(r["future"]),
        "invalid_controls": int(r["invalid_controls"]),
        "bad_datagrams": int(r["bad_datagrams"]),
        "bad_frames": p.bad_crc + p.truncated + p.unknown_id + p.bad_flags,
        "bad_crc": p.bad_crc,
        "truncated": p.truncated,
        "unknown_id": p.unknown_id,
        "bad_flags": p.bad_flags,
        "garbage_bytes": p.garbage_bytes,
        "other_frames": int(r["other_frames"]),
        "peer_changes": int(r["peer_changes"]),
        "foreign": int(r["foreign"]),
        "rto_us": round(ls.rto_s * 1e6),
        "send_errors": int(r["send_errors"]),
        "recv_errors": int(r["recv_errors"]),
        "t_us": ls.t_us,
        "case_t_us": case_t_us,
        "early_reads": int(r["early_reads"]),
    }


def counters_line(values: dict[str, int]) -> str:
    """The exit line of ``counters``: ``simlink: exchanges=N resends=N stale=N ...``."""
    return "simlink: " + " ".join(f"{k}={v}" for k, v in values.items())
