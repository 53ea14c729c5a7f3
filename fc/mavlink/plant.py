"""The plant link (docs/sitl.md): fc's end of the lockstep exchange with simlink.

fc binds an ephemeral port, sends HEARTBEAT to simlink's address until states arrive, and answers every
``HIL_SENSOR + ODOMETRY`` datagram with ``HIL_ACTUATOR_CONTROLS`` stamped with the same ``time_usec``
(``sitl_common.plantlink`` owns the message contract; ``mavlean`` encodes and parses).
"""

from __future__ import annotations

import numpy as np

from fc.state import field, views
from mavlean import Parser
from mavlean.codec import MSG_ID_ODOMETRY
from sitl_common import failures

from .link import Address, open_udp
from .telemetry import Outbox

#: Lockstep classification of a state's time against the last one answered.
NEW, REPEAT, STALE, RESTART = 0, 1, 2, 3
#: A state this much older than the last one (or t = 0 after t > 0) means simlink restarted.
RESTART_GAP_US = 1_000_000
ZERO_CONTROLS: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def classify(t_us: int, last_us: int) -> int:
    """NEW (run a tick), REPEAT (resend the cached reply), STALE (ignore) or RESTART (new time base); ``last_us``
    -1: no state answered yet. Plain Python over integers: fc's exchange compiles it in."""
    if last_us < 0 or t_us > last_us:
        return NEW
    if t_us == last_us:
        return REPEAT
    if t_us == 0 or t_us < last_us - RESTART_GAP_US:
        return RESTART
    return STALE


class PlantLink:
    """Socket, parser and encoder of the plant link, and its counters. ``record``: the exchange record
    (``fc.state``) holding the link's sequence number and its ``states`` counter."""

    __slots__ = ("foreign", "outbox", "parser", "restarts", "send_errors", "sim", "sock", "stale_gps", "views")

    # The exchange's counters (fc.exchange counts them in the record).
    states = field("states")  # new states answered with a tick
    repeats = field("repeats")  # repeated states answered from the cache
    stale = field("stale")  # older states ignored
    bad_state = field("bad_state")  # ODOMETRY that did not decode to a finite state

    def __init__(self, sim: Address, system_id: int, *, record: np.ndarray) -> None:
        self.views = views(record)
        self.sim = sim
        self.sock = open_udp(("127.0.0.1" if sim[0].startswith("127.") else "0.0.0.0", 0))
        self.parser = Parser(hot_ids=(MSG_ID_ODOMETRY, failures.ID_COMMAND_ACK))
        self.outbox = Outbox(system_id)
        self.stale_gps = 0  # HIL_GPS not newer than the fix reported (duplicated or reordered datagrams)
        self.restarts = 0  # far older states: simlink restarted
        self.foreign = 0  # datagrams from another address than simlink's
        self.send_errors = 0

    def send_heartbeat(self, *, base_mode: int, custom_mode: int, system_status: int) -> None:
        """Tell simlink where we are (it learns its peer from the first datagram); the sequence number is the
        record's, which the exchange's replies advance."""
        enc = self.outbox.encoder
        enc.seq = self.views["seq"].item(0)
        frame = self.outbox.heartbeat(base_mode=base_mode, custom_mode=custom_mode, system_status=system_status)
        self.views["seq"][0] = enc.seq
        self.send(frame)

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.sim)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()
