"""The process's outputs besides telemetry: the vehicle core's replies (``fc.replies``) encoded per GCS link, the
onboard log's events, console lines, refusals rate-limited on the wall clock, internal-error reports."""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TextIO

from fc.commander import MAV_SEVERITY_WARNING
from fc.log import FcLog
from fc.replies import Ack, Heartbeat, LogEvent, Messages, Refusal, Reply, Say, Text

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.vehicle import Vehicle

#: The same refusal goes out at most this often (wall); the others are counted.
REFUSAL_REPEAT_S = 1.0
#: Tracebacks printed for unexpected errors while handling a datagram (then only counted).
MAX_TRACEBACKS = 5


class Outputs:
    """Where the shell's and the core's announcements go: every GCS link, the log (if any), ``err``."""

    def __init__(self, vehicle: Vehicle, links: Sequence[GcsLink], log: FcLog | None, *, wall: Callable[[], float],
                 quiet: bool = False, err: TextIO = sys.stderr) -> None:
        self.vehicle = vehicle
        self.links = tuple(links)
        self._by_name = {link.name: link for link in self.links}
        self.log = log
        self._wall = wall
        self.quiet = quiet
        self._err = err
        self._refusals: dict[str, float] = {}
        self.refusals_suppressed = 0
        self.internal_errors = 0

    def emit(self, replies: Sequence[Reply]) -> None:
        """Send, log and print what the core answered, in its order."""
        for r in replies:
            kind = type(r)
            if kind is Text:
                self.statustext(r.severity, r.text)  # type: ignore[union-attr]
            elif kind is LogEvent:
                if self.log is not None:
                    self.log.event(r.t_us, r.event, **r.detail)  # type: ignore[union-attr]
            elif kind is Say:
                self.say(r.line)  # type: ignore[union-attr]
            elif kind is Heartbeat:
                self.heartbeat()
            elif kind is Ack:
                link = self._by_name[r.link]  # type: ignore[union-attr]
                link.send(link.outbox.command_ack(r.command, r.result, r.target_system,  # type: ignore[union-attr]
                                                  r.target_component))  # type: ignore[union-attr]
            elif kind is Messages:
                name = r.link  # type: ignore[union-attr]
                for link in self.links if name is None else (self._by_name[name],):
                    ob = link.outbox
                    link.send(b"".join(ob.message(m.name, m.fields) for m in r.msgs))  # type: ignore[union-attr]
            elif kind is Refusal:
                self.refusal(r.text, **r.detail)  # type: ignore[union-attr]

    def heartbeat(self) -> None:
        cmd = self.vehicle.commander
        base, custom, status = cmd.base_mode, cmd.custom_mode, cmd.system_status
        for link in self.links:
            link.send(link.outbox.heartbeat(base_mode=base, custom_mode=custom, system_status=status))

    def statustext(self, severity: int, text: str) -> None:
        for link in self.links:
            link.send(link.outbox.statustext(severity, text))

    def notify(self, severity: int, text: str, event: str, **detail: Any) -> None:
        self.statustext(severity, text)
        self.log_event(event, text=text, **detail)
        self.say(f"fc: {text}")

    def refusal(self, text: str, **detail: Any) -> None:
        """A refused request: STATUSTEXT + event, the same text at most once per REFUSAL_REPEAT_S (wall)."""
        now = self._wall()
        last = self._refusals.get(text)
        if last is not None and now - last < REFUSAL_REPEAT_S:
            self.refusals_suppressed += 1
            return
        if len(self._refusals) > 64:
            self._refusals.clear()
        self._refusals[text] = now
        self.statustext(MAV_SEVERITY_WARNING, text)
        self.log_event("refused", text=text, **detail)
        self.say(f"fc: {text}")

    def log_event(self, event: str, **detail: Any) -> None:
        if self.log is not None:
            self.log.event(self.vehicle.t_now, event, **detail)

    def say(self, line: str) -> None:
        if not self.quiet:
            print(line, file=self._err, flush=True)

    def internal_error(self) -> None:
        self.internal_errors += 1
        if self.internal_errors <= MAX_TRACEBACKS:
            print("fc: internal error (the loop goes on):", file=self._err)
            traceback.print_exc(file=self._err)
            self._err.flush()
