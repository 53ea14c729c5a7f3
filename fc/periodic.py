"""fc's periodic work on simulated time, when something is due: CASE_T0, the core's checks (FAILSAFE_HZ),
telemetry per link (``fc.mavlink.telemetry`` schedules, ``fc.mavlink.assembly`` builds each message from the
core's ``Status``), the onboard log's ``/fc/status`` records. The earliest next due time is the exchange record's
``due_us`` (``fc.state``): the compiled exchange flags the state that reaches it."""

from __future__ import annotations

from collections.abc import Callable, Sequence

from fc.log import FcLog
from fc.mavlink.assembly import stream_frames
from fc.mavlink.gcs import GcsLink
from fc.mavlink.telemetry import API_RATES_HZ, GCS_RATES_HZ, SYS_STATUS, Streams, time_boot_ms
from fc.outputs import STATUS_CHECK_HZ, Outputs, StatusRecords
from fc.scheduler import Divider
from fc.state import field
from fc.vehicle import Vehicle

CASE_T0_HZ = 1
CASE_T0_NAME = "CASE_T0"


class Periodic:
    """The periodic work of fc (module docstring): a due time's telemetry is built once for the unsigned links
    (``assembly.stream_frames``)."""

    due_us = field("due_us")  # the earliest time anything periodic is due: nothing to check before it

    def __init__(self, vehicle: Vehicle, links: Sequence[GcsLink], out: Outputs, log: FcLog | None, *,
                 wall: Callable[[], float]) -> None:
        self.vehicle = vehicle
        self.record = vehicle.record
        self.views = vehicle.views
        self.links = tuple(links)
        self.out = out
        self.log = log
        self.wall = wall
        self.streams = {"gcs": Streams(GCS_RATES_HZ), "api": Streams(API_RATES_HZ)}
        self.case_div = Divider(CASE_T0_HZ)
        self.status_div = Divider(STATUS_CHECK_HZ)  # the /fc/status records: the snapshot looked at this rate
        self.status_log = StatusRecords()
        self.due_us = 0
        #: called with the time of each check before the core's (the shell's scheduled failures), if set
        self.before_checks: Callable[[int], None] | None = None

    def reset_due(self) -> None:
        """A stream's interval changed: look again at the next state."""
        self.due_us = 0

    def arm_tick(self) -> None:
        """The arm tick: CASE_T0 at once."""
        self.case_div.reset()
        self.due_us = 0

    def new_time_base(self) -> None:
        """simlink restarted: every schedule afresh."""
        self.case_div.reset()
        self.status_div.reset()
        for streams in self.streams.values():
            streams.reset()
        self.due_us = 0

    def send_case_t0(self) -> None:
        v = self.vehicle
        t_arm = v.t_arm
        if t_arm is None:
            return
        for link in self.links:
            link.send(link.outbox.named_value_int(time_boot_ms(v.t_now), CASE_T0_NAME, t_arm // 1000))

    def run(self, t: int, armed: bool) -> None:
        """What is due at ``t``; ``due_us`` then says when to look again."""
        v = self.vehicle
        log = self.log
        if armed and self.case_div.due(t):
            self.send_case_t0()
        if v.fs_div.due(t):
            if self.before_checks is not None:
                self.before_checks(t)
            v.checks(t, wall_s=self.wall())
            if v.replies:
                self.out.emit(v.take_replies())
        # The earliest next due time of the simulated-time dividers (CASE_T0 only armed), the links' streams and the
        # status records (None: due at once).
        due_us = v.fs_div.next_us or 0
        if armed:
            due_us = min(due_us, self.case_div.next_us or 0)
        links, streams = self.links, self.streams
        sending = []  # (link, its due streams) of the links with somewhere to send them
        sensors = False  # SYS_STATUS is due on one of them: the snapshot takes its sensor masks
        for link in links:
            due = streams[link.name].due(t)
            if due and link.udp.dests:
                sending.append((link, due))
                sensors = sensors or SYS_STATUS in due
            due_us = min(due_us, streams[link.name].next_us)
        status = None  # one snapshot for every due stream of every link, and for the log's status record
        if sending:
            status = v.status(sensors=sensors)
            shared: dict[int, bytes] = {}  # the frames of one link re-sequenced for the next (assembly)
            for link, due in sending:
                link.send(stream_frames(status, link, due, links=links, shared=shared))
        if log is not None:
            if self.status_div.due(t):
                self.status_log.offer(log, status if status is not None else v.status(sensors=False))
            due_us = min(due_us, self.status_div.next_us or 0)
        self.due_us = due_us
