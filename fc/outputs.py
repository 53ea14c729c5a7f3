"""The process's outputs besides telemetry: the vehicle core's replies (``fc.replies``) encoded per GCS link, the
onboard log's events and status records (:class:`StatusRecords`), console lines, refusals rate-limited on the wall
clock, internal-error reports."""

from __future__ import annotations

import sys
import traceback
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING, Any, TextIO

from fc.commander import MAV_SEVERITY_WARNING
from fc.log import FcLog
from fc.mavlink import standard_modes
from fc.mavlink import telemetry as tm
from fc.mavlink.assembly import stream_frame
from fc.replies import Ack, Heartbeat, LogEvent, Messages, Refusal, Reply, Say, Text

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.vehicle import Status, Vehicle

#: The same refusal goes out at most this often (wall); the others are counted.
REFUSAL_REPEAT_S = 1.0
#: The shell looks at the vehicle's status snapshot this often (simulated time) for the log's /fc/status records.
STATUS_CHECK_HZ = 50
#: ... and writes one at each change of its summary, and at least this often (simulated time).
STATUS_PERIOD_US = 1_000_000
LANDED_NAMES = {0: "UNDEFINED", 1: "ON_GROUND", 2: "IN_AIR", 3: "TAKEOFF", 4: "LANDING"}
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
            elif kind is Heartbeat:  # an arm or mode change: HEARTBEAT and CURRENT_MODE at once
                self.heartbeat()
                self.current_mode()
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

    def current_mode(self) -> None:
        cmd = self.vehicle.commander
        mode, intended = cmd.mode, cmd.intended_custom_mode
        for link in self.links:
            link.send(standard_modes.current_mode(link.outbox.encoder, mode, intended))

    def wall_status(self) -> None:
        """HEARTBEAT and SYS_STATUS to every link, once a wall second while no plant state comes (the telemetry
        schedule runs on simulated time, which then stands still): the GCS sees the vehicle and its health."""
        self.heartbeat()
        s = self.vehicle.status()
        for link in self.links:
            link.send(stream_frame(s, link, tm.SYS_STATUS, links=self.links))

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


def status_record(s: Status) -> dict[str, Any]:
    """The ``/fc/status`` record of a snapshot (fc.log.STATUS_FIELDS)."""
    m = s.mission
    return {"t_us": s.t_us, "mode": s.mode_name, "armed": s.armed, "failsafe": s.failsafe or "",
            "landed_state": LANDED_NAMES.get(s.landed_state, str(s.landed_state)), "task": s.task,
            "mission_seq": m["seq"], "mission_state": m["mission_state"],
            "battery_remaining": round(s.battery_remaining, 4), "battery_voltage_v": round(s.battery_voltage_v, 3)}


class StatusRecords:
    """Writes the vehicle's status (:func:`status_record`) to the onboard log when its summary (mode, armed,
    failsafe, landed state, task, mission item and state) changes, and every ``STATUS_PERIOD_US`` besides
    (``changed`` false: the battery's slow decline)."""

    def __init__(self) -> None:
        self._last: tuple[Any, ...] | None = None
        self._next_us = 0
        self.written = 0

    def offer(self, log: FcLog, s: Status) -> None:
        key = (s.mode, s.armed, s.failsafe, s.landed_state, s.task, s.mission["seq"], s.mission["mission_state"])
        changed = key != self._last
        t = s.t_us
        if not changed and self._next_us - STATUS_PERIOD_US <= t < self._next_us:
            return
        self._last = key
        self._next_us = t + STATUS_PERIOD_US
        self.written += 1
        log.status(t, {**status_record(s), "changed": changed})
