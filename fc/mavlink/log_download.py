"""Log download over MAVLink (the log microservice), as PX4's ``mavlink_log_handler.cpp`` serves it.

The logs are fc's onboard logs (``fc.onboard_logs``); each GCS link has its own session (PX4: one handler per
MAVLink instance), answering whoever sent the last request on it:

- LOG_REQUEST_LIST: with ``start`` 0 (or no listing yet) the directory is listed afresh and the ids (0 ..
  n-1, oldest first) are fixed until the next such listing, LOG_REQUEST_END or LOG_ERASE; ``start`` and ``end``
  are clamped to the entries (``end`` 0xFFFF: the last). One LOG_ENTRY per entry (``id``, ``num_logs``,
  ``last_log_num``: the last id of this answer, ``size`` in bytes at the listing, ``time_utc``: the file's
  modification time); with no logs (or no ``--log``) one LOG_ENTRY with ``num_logs`` 0, as PX4 sends.
- LOG_REQUEST_DATA(id, ofs, count): LOG_DATA of up to 90 bytes each (``count`` the bytes in it, the rest
  zeros) from ``ofs`` for ``count`` bytes (0xFFFFFFFF: to the end), never past the size listed; the answer ends
  with a LOG_DATA shorter than 90 bytes or when ``count`` bytes went out; an ``ofs`` at or past the end gets one
  LOG_DATA with ``count`` 0. A new request replaces the one being answered (a client's re-request of a gap).
- LOG_REQUEST_END: the session ends (file closed, listing dropped). LOG_ERASE: every log erasable
  (``fc.onboard_logs.erase_logs``) is removed, every session ends; a STATUSTEXT says how many were removed
  and kept.

Where fc differs from PX4: an id that is not listed and a LIST whose ``start`` is past its ``end`` are refused
with a STATUSTEXT (PX4 says nothing); a LOG_REQUEST_DATA before any listing lists the directory first (PX4
ignores it).

Pacing: the answers go out from :meth:`LogDownload.pump` (the process's poll loop), :data:`BURST` frames in one
datagram every :data:`PERIOD_S` of wall time at most, so a download never holds up the lockstep exchange or the
telemetry (a burst is ten frames encoded and one ``sendto``; docs/performance.md has the download's speed and
its cost to the lockstep).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import IO, TYPE_CHECKING, Any, NamedTuple

from fc.commander import MAV_SEVERITY_INFO
from fc.onboard_logs import LogFile, erase_logs, list_logs
from mavlean import get_layout

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.mavlink.link import Address

_LOG_ENTRY = get_layout("LOG_ENTRY")
_LOG_DATA = get_layout("LOG_DATA")
if _LOG_DATA.wire_fieldnames != ("ofs", "id", "count", "data"):
    raise AssertionError(f"LOG_DATA: wire order is {_LOG_DATA.wire_fieldnames}")
_PACK_LOG_DATA = _LOG_DATA.packer.pack  # the wire-order values, the 90 data bytes one by one
MSG_ID_LOG_REQUEST_LIST = get_layout("LOG_REQUEST_LIST").msg_id
MSG_ID_LOG_REQUEST_DATA = get_layout("LOG_REQUEST_DATA").msg_id
MSG_ID_LOG_ERASE = get_layout("LOG_ERASE").msg_id
MSG_ID_LOG_REQUEST_END = get_layout("LOG_REQUEST_END").msg_id
#: The requests of the log microservice (what a GCS link hands on as a :class:`LogRequest`).
LOG_IDS = frozenset({MSG_ID_LOG_REQUEST_LIST, MSG_ID_LOG_REQUEST_DATA, MSG_ID_LOG_ERASE, MSG_ID_LOG_REQUEST_END})
#: Bytes of log in one LOG_DATA.
CHUNK_BYTES = 90
#: LOG_REQUEST_DATA's count for "to the end of the log".
TO_END = 0xFFFFFFFF
#: Frames (LOG_ENTRY or LOG_DATA) per datagram, and the least wall time between two datagrams of one session.
BURST = 10
PERIOD_S = 0.002


class LogRequest(NamedTuple):
    """LOG_REQUEST_LIST, LOG_REQUEST_DATA, LOG_ERASE or LOG_REQUEST_END for us (``msg``: the decoded record)."""

    msg_id: int
    msg: Any
    src_system: int
    src_component: int
    addr: Address


@dataclass
class _Session:
    """One link's log-download state: the listing, the entries still to list, the data still to send."""

    link: GcsLink
    addr: Address
    entries: list[LogFile] | None = None
    next_entry: int = 0
    last_entry: int = -1  # listing while next_entry <= last_entry
    empty_listing: bool = False  # the one LOG_ENTRY of an empty listing is due
    data_id: int = -1  # the entry whose file is open
    file: IO[bytes] | None = None
    ofs: int = 0
    remaining: int = 0
    sending: bool = False
    next_send_s: float = 0.0

    @property
    def busy(self) -> bool:
        return self.sending or self.empty_listing or self.next_entry <= self.last_entry

    def close_file(self) -> None:
        if self.file is not None:
            self.file.close()
        self.file = None
        self.data_id = -1
        self.sending = False

    def end(self) -> None:
        self.close_file()
        self.entries = None
        self.next_entry, self.last_entry, self.empty_listing = 0, -1, False


class LogDownload:
    """The log microservice over ``directory`` (None: no logs); ``active``: the file fc is writing.
    ``refuse(text)``: a refusal's STATUSTEXT (rate-limited by the caller); ``notify(severity, text)``: the
    erase's STATUSTEXT."""

    def __init__(self, *, directory: Path | None, active: Path | None, refuse: Callable[[str], None],
                 notify: Callable[[int, str], None]) -> None:
        self.directory = directory
        self.active = active
        self._refuse = refuse
        self._notify = notify
        self._sessions: dict[str, _Session] = {}
        self.entries_sent = 0
        self.data_sent = 0  # LOG_DATA frames
        self.bytes_sent = 0  # log bytes in them

    @property
    def streaming(self) -> bool:
        """Whether a session has frames to send (:meth:`pump` is then due)."""
        return bool(self._sessions) and any(s.busy for s in self._sessions.values())

    def handle(self, link: GcsLink, req: LogRequest) -> None:
        """One request from ``link``."""
        s = self._sessions.get(link.name)
        if s is None:
            s = self._sessions[link.name] = _Session(link, req.addr)
        s.link, s.addr = link, req.addr
        msg = req.msg
        if req.msg_id == MSG_ID_LOG_REQUEST_LIST:
            self._request_list(s, int(msg.start), int(msg.end))
        elif req.msg_id == MSG_ID_LOG_REQUEST_DATA:
            self._request_data(s, int(msg.id), int(msg.ofs), int(msg.count))
        elif req.msg_id == MSG_ID_LOG_REQUEST_END:
            s.end()
        elif req.msg_id == MSG_ID_LOG_ERASE:
            self._erase()

    def _listing(self, s: _Session) -> list[LogFile]:
        if s.entries is None:
            s.entries = list_logs(self.directory, active=self.active)
        return s.entries

    def _request_list(self, s: _Session, start: int, end: int) -> None:
        if start == 0 or s.entries is None:
            s.end()
        entries = self._listing(s)
        s.sending = False
        if not entries:
            s.empty_listing = True
            return
        n = len(entries)
        first, last = min(start, n - 1), min(end, n - 1)
        if first > last:
            s.next_entry, s.last_entry = 0, -1
            self._refuse(f"LOG_REQUEST_LIST: start {start} is past end {end}")
            return
        s.next_entry, s.last_entry = first, last

    def _request_data(self, s: _Session, log_id: int, ofs: int, count: int) -> None:
        entries = self._listing(s)
        if log_id >= len(entries):
            self._refuse(f"LOG_REQUEST_DATA: no log id {log_id} ({len(entries)} logs)")
            return
        s.next_entry, s.last_entry, s.empty_listing = 0, -1, False  # a data request ends the listing
        entry = entries[log_id]
        if s.data_id != log_id or s.file is None:
            s.close_file()
            try:
                s.file = open(entry.path, "rb")  # noqa: SIM115 (kept open across requests, closed by close_file)
            except OSError as exc:
                self._refuse(f"LOG_REQUEST_DATA: log {log_id} cannot be read ({exc.strerror or exc})")
                return
            s.data_id = log_id
        s.ofs = ofs
        s.remaining = min(max(entry.size - ofs, 0), count)
        s.sending = True

    def _erase(self) -> None:
        for s in self._sessions.values():
            s.end()
        removed, kept = erase_logs(self.directory, active=self.active)
        self._notify(MAV_SEVERITY_INFO, f"Logs erased: {len(removed)} removed, {len(kept)} kept (being written)")

    def pump(self, now: float) -> float:
        """Send each busy session's next datagram if due; return the seconds until the next one (inf: idle)."""
        wait = math.inf
        for s in self._sessions.values():
            if not s.busy:
                continue
            if now >= s.next_send_s:
                frames = self._frames(s)
                if frames:
                    s.link.udp.sendto(b"".join(frames), s.addr)
                s.next_send_s = now + PERIOD_S
            if s.busy:
                wait = min(wait, max(s.next_send_s - now, 0.0))
        return wait

    def _frames(self, s: _Session) -> list[bytes]:
        enc = s.link.outbox.encoder
        out: list[bytes] = []
        while len(out) < BURST and s.busy:
            if s.sending:
                out.append(enc.encode_payload(_LOG_DATA.msg_id, self._next_data(s)))
            elif s.empty_listing:
                s.empty_listing = False
                out.append(enc.encode_payload(_LOG_ENTRY.msg_id, _LOG_ENTRY.pack_fields(
                    id=0, num_logs=0, last_log_num=0, time_utc=0, size=0)))
                self.entries_sent += 1
            else:
                entries = s.entries or []
                e = entries[s.next_entry]
                out.append(enc.encode_payload(_LOG_ENTRY.msg_id, _LOG_ENTRY.pack_fields(
                    id=s.next_entry, num_logs=len(entries), last_log_num=s.last_entry,
                    time_utc=e.time_utc_s & 0xFFFFFFFF, size=e.size_u32)))
                s.next_entry += 1
                self.entries_sent += 1
        return out

    def _next_data(self, s: _Session) -> bytes:
        """The next LOG_DATA payload of ``s`` (its offset and remaining count advanced)."""
        n = min(CHUNK_BYTES, s.remaining)
        data = b""
        if n and s.file is not None:
            try:
                s.file.seek(s.ofs)
                data = s.file.read(n)
            except OSError:
                data = b""
        payload = _PACK_LOG_DATA(s.ofs & 0xFFFFFFFF, s.data_id, len(data), *data.ljust(CHUNK_BYTES, b"\0"))
        s.ofs += len(data)
        s.remaining -= len(data)
        if len(data) < CHUNK_BYTES or s.remaining == 0:
            s.sending = False
        self.data_sent += 1
        self.bytes_sent += len(data)
        return payload

    def counters(self) -> dict[str, int]:
        return {"log_entries_sent": self.entries_sent, "log_data_sent": self.data_sent,
                "log_bytes_sent": self.bytes_sent}

    def close(self) -> None:
        for s in self._sessions.values():
            s.end()

