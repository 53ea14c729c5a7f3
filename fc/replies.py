"""What the vehicle core (``fc.vehicle``) answers: typed replies the process shell encodes per link and sends."""

from __future__ import annotations

from typing import Any, NamedTuple

from fc.mission import Msg


class Ack(NamedTuple):
    """COMMAND_ACK to the requester on ``link``."""

    command: int
    result: int
    target_system: int
    target_component: int
    link: str


class Text(NamedTuple):
    """STATUSTEXT on every link."""

    severity: int
    text: str


class Heartbeat(NamedTuple):
    """HEARTBEAT now on every link (arm or mode changed)."""


class LogEvent(NamedTuple):
    """An event for the onboard log, at simulated time ``t_us``."""

    t_us: int
    event: str
    detail: dict[str, Any]


class Say(NamedTuple):
    """A console line (unless the process is quiet)."""

    line: str


class Refusal(NamedTuple):
    """A refused request: STATUSTEXT + log event + console line, rate-limited by the shell (wall clock)."""

    text: str
    detail: dict[str, Any]


class Messages(NamedTuple):
    """Mission-protocol messages to ``link`` (None: every link)."""

    msgs: list[Msg]
    link: str | None


Reply = Ack | Text | Heartbeat | LogEvent | Say | Refusal | Messages
HEARTBEAT = Heartbeat()
