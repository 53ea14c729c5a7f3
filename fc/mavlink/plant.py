"""The plant link (docs/sitl.md): fc's end of the lockstep exchange with simlink.

fc binds an ephemeral port, sends HEARTBEAT to simlink's address until states arrive, and answers every
``HIL_SENSOR + ODOMETRY`` datagram with ``HIL_ACTUATOR_CONTROLS`` stamped with the same ``time_usec``
(``sitl_common.plantlink`` owns the message contract; ``mavlean`` encodes and parses).
"""

from __future__ import annotations

from mavlean import Parser
from mavlean.codec import MSG_ID_ODOMETRY
from sitl_common import plantlink

from .fastplant import StateReader
from .link import Address, open_udp
from .telemetry import Outbox

#: Lockstep classification of a state's time against the last one answered.
NEW, REPEAT, STALE, RESTART = 0, 1, 2, 3
#: A state this much older than the last one (or t = 0 after t > 0) means simlink restarted.
RESTART_GAP_US = 1_000_000
ZERO_CONTROLS: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)


def classify(t_us: int, last_us: int | None) -> int:
    """NEW (run a tick), REPEAT (resend the cached reply), STALE (ignore) or RESTART (new time base)."""
    if last_us is None or t_us > last_us:
        return NEW
    if t_us == last_us:
        return REPEAT
    if t_us == 0 or t_us < last_us - RESTART_GAP_US:
        return RESTART
    return STALE


class PlantLink:
    """Socket, parser and encoder of the plant link, and its counters."""

    __slots__ = ("bad_state", "foreign", "outbox", "parser", "reader", "repeats", "restarts", "send_errors", "sim",
                 "sock", "stale", "stale_gps", "states")

    def __init__(self, sim: Address, system_id: int) -> None:
        self.sim = sim
        self.sock = open_udp(("127.0.0.1" if sim[0].startswith("127.") else "0.0.0.0", 0))
        self.parser = Parser(hot_ids=(MSG_ID_ODOMETRY,))
        self.reader = StateReader(self.parser)  # the plain state datagram, without the parser's scan
        self.outbox = Outbox(system_id)
        self.states = 0  # new states answered with a tick
        self.repeats = 0  # repeated states answered from the cache
        self.stale = 0  # older states ignored
        self.stale_gps = 0  # HIL_GPS not newer than the fix reported (duplicated or reordered datagrams)
        self.restarts = 0  # far older states: simlink restarted
        self.bad_state = 0  # ODOMETRY that did not decode to a finite state
        self.foreign = 0  # datagrams from another address than simlink's
        self.send_errors = 0

    def controls(self, t_us: int, controls: tuple[float, ...], armed: bool, *, rotors: bool = False) -> bytes:
        return plantlink.encode_controls(self.outbox.encoder, time_usec=t_us, controls=controls, armed=armed,
                                         rotors=rotors)

    def send_heartbeat(self, *, base_mode: int, custom_mode: int, system_status: int) -> None:
        """Tell simlink where we are (it learns its peer from the first datagram)."""
        self.send(self.outbox.heartbeat(base_mode=base_mode, custom_mode=custom_mode, system_status=system_status))

    def send(self, data: bytes) -> None:
        try:
            self.sock.sendto(data, self.sim)
        except OSError:
            self.send_errors += 1

    def close(self) -> None:
        self.sock.close()
