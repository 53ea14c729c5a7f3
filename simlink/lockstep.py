"""The lockstep protocol of the plant link (docs/sitl.md) as pure state machines: no sockets, no clock.

``Lockstep`` decides what a reply means and when to resend; ``Pacer`` says how long to wait before sending the
state for simulated time t at a speed factor. Wall time is passed in (seconds, any monotonic origin), so both are
unit-tested with a fake clock; ``simlink.app`` drives them from its socket loop.

One exchange: state(t) is sent (``sent_state``); the reply ``HIL_ACTUATOR_CONTROLS`` with ``time_usec == t``
is accepted (``on_controls`` -> ``ACCEPT``) and t advances by one period; every other reply is classified and
ignored: ``DUPLICATE`` answers the state accepted last (fc answering a resend it had already answered),
``STALE`` is older still, ``FUTURE`` answers a state that was never sent. Without a valid reply the caller
resends the same state bytes at ``deadline`` (``on_timeout``); consecutive resends of one state double their
interval from the resend timeout up to ``resend_backoff_max_s``, so a missing peer costs a few wake-ups a second.

The resend timeout adapts to the measured exchange time as TCP's retransmission timer does (RFC 6298): each
reply accepted for a state that was sent once (Karn: never a resent one) is a round-trip sample R (wall time from
the send to the reply, passed as ``now`` to ``on_controls``); ``srtt`` and ``rttvar`` are smoothed with gains 1/8
and 1/4, and the timeout is ``srtt + 4 rttvar`` clamped to [``resend_timeout_min_s``, ``resend_timeout_s``]: the
configured timeout is the ceiling and the value before the first sample. A lost datagram then costs about one
exchange's time plus its jitter instead of the fixed ceiling.

Peer lock: the caller keeps one peer address; ``heard(now)`` records each valid frame from it, and a frame from
another address may take the peer over only when ``peer_silent(now)`` (nothing heard for ``peer_timeout_s``),
the restart case; until then such frames are the caller's to count and ignore.
``peer_timeout_s`` (wall) after the state went out without a valid reply the peer is reported lost, once
(``PEER_LOST``); the first valid reply after that is ``ACCEPT_RECOVERED``.
"""

from __future__ import annotations

import math
from enum import IntEnum, IntFlag


def rtt_sample(srtt_s: float, rttvar_s: float, rtt_s: float, lo_s: float, hi_s: float) -> tuple[float, float, float]:
    """RFC 6298 (2.2, 2.3) with K = 4, clock granularity 0: the round trip ``rtt_s`` (>= 0) taken into ``srtt_s``
    (NaN before the first sample) and ``rttvar_s``; returns them and the timeout clamped to [lo_s, hi_s]."""
    if srtt_s != srtt_s:
        srtt_s = rtt_s
        rttvar_s = 0.5 * rtt_s
    else:
        rttvar_s = 0.75 * rttvar_s + 0.25 * abs(srtt_s - rtt_s)
        srtt_s = 0.875 * srtt_s + 0.125 * rtt_s
    rto = srtt_s + 4.0 * rttvar_s
    return srtt_s, rttvar_s, (hi_s if rto > hi_s else (rto if rto > lo_s else lo_s))  # no NaN here


class Reply(IntEnum):
    """What a received ``HIL_ACTUATOR_CONTROLS`` is, relative to the state being waited for."""

    ACCEPT = 0
    ACCEPT_RECOVERED = 1  # accepted, and the peer had been reported lost
    DUPLICATE = 2
    STALE = 3
    FUTURE = 4


class Timeout(IntFlag):
    """What ``on_timeout`` asks the caller to do (both may be set)."""

    NONE = 0
    RESEND = 1  # send the current state bytes again
    PEER_LOST = 2  # report the peer lost (once per loss)


class Lockstep:
    """The server side of the lockstep link. ``t_us`` is the simulated time of the current state."""

    __slots__ = (
        "_heard_s",
        "_interval_s",
        "_lost_at_s",
        "_resend_at_s",
        "_resent",
        "_sent_s",
        "awaiting",
        "backoff_max_s",
        "counts",
        "exchanges",
        "peer_lost",
        "peer_timeout_s",
        "period_us",
        "resend_timeout_min_s",
        "resend_timeout_s",
        "resends",
        "rto_s",
        "rttvar_s",
        "srtt_s",
        "t_us",
    )

    def __init__(
        self,
        *,
        period_us: int,
        resend_timeout_s: float = 0.02,
        resend_backoff_max_s: float = 1.0,
        peer_timeout_s: float = 2.0,
        resend_timeout_min_s: float | None = None,
        t0_us: int = 0,
    ) -> None:
        if period_us <= 0:
            raise ValueError(f"period_us must be positive, got {period_us}")
        if not (resend_timeout_s > 0 and resend_backoff_max_s > 0 and peer_timeout_s > 0):
            raise ValueError("timeouts must be positive")
        floor = resend_timeout_s if resend_timeout_min_s is None else resend_timeout_min_s
        if not 0 < floor <= resend_timeout_s:
            raise ValueError("resend_timeout_min_s must be in (0, resend_timeout_s]")
        self.period_us = int(period_us)
        self.resend_timeout_s = float(resend_timeout_s)
        self.resend_timeout_min_s = float(floor)
        self.rto_s = self.resend_timeout_s  # RFC 6298's RTO: the ceiling until the first sample
        self.srtt_s: float | None = None
        self.rttvar_s = 0.0
        self._resent = False
        self._heard_s = -math.inf
        self.backoff_max_s = max(float(resend_backoff_max_s), self.resend_timeout_s)
        self.peer_timeout_s = float(peer_timeout_s)
        self.t_us = int(t0_us)
        self.awaiting = False  # state(t_us) has been sent and not yet answered
        self.peer_lost = False
        self.exchanges = 0
        self.resends = 0
        self.counts = {Reply.DUPLICATE: 0, Reply.STALE: 0, Reply.FUTURE: 0}
        self._interval_s = self.resend_timeout_s
        self._resend_at_s = math.inf
        self._lost_at_s = math.inf
        self._sent_s = 0.0

    @property
    def deadline(self) -> float:
        """Wall time of the next ``on_timeout`` action (inf when nothing is awaited)."""
        if not self.awaiting:
            return math.inf
        resend, lost = self._resend_at_s, self._lost_at_s
        return resend if self.peer_lost or resend <= lost else lost

    def waiting_for(self, now: float) -> float:
        """Wall seconds since the current state was sent (0 when nothing is awaited)."""
        return now - self._sent_s if self.awaiting else 0.0

    def sent_state(self, now: float) -> float:
        """State ``t_us`` went out for the first time (or to a new peer): start waiting for its reply. Returns
        ``deadline``."""
        self.awaiting = True
        self._sent_s = now
        self._resent = False
        interval = self._interval_s = self.rto_s
        resend = self._resend_at_s = now + interval
        lost = self._lost_at_s = now + self.peer_timeout_s
        return resend if self.peer_lost or resend <= lost else lost

    def on_controls(self, time_usec: int, now: float | None = None) -> Reply:
        """Classify a reply stamped ``time_usec``; on ``ACCEPT*`` t has advanced and nothing is awaited. ``now``
        (wall s): the round trip of a state sent once is a sample of the resend timeout's estimate."""
        t = self.t_us
        if time_usec == t and self.awaiting:
            return self.accept(now)
        if time_usec == t - self.period_us and self.exchanges:
            kind = Reply.DUPLICATE
        elif time_usec < t:
            kind = Reply.STALE
        else:
            kind = Reply.FUTURE
        self.counts[kind] += 1
        return kind

    def accept(self, now: float | None = None) -> Reply:
        """The reply for the awaited state ``t_us`` (the caller checked its time and ``awaiting``): what
        ``on_controls`` does with it (``ACCEPT`` or ``ACCEPT_RECOVERED``)."""
        if now is not None and not self._resent:
            self._sample(now - self._sent_s)
        self.t_us += self.period_us
        self.awaiting = False
        self.exchanges += 1
        self._resend_at_s = self._lost_at_s = math.inf
        if self.peer_lost:
            self.peer_lost = False
            return Reply.ACCEPT_RECOVERED
        return Reply.ACCEPT

    def _sample(self, rtt_s: float) -> None:
        """RFC 6298 (``rtt_sample``), clamped to [floor, ceiling]."""
        if rtt_s < 0.0:
            return
        srtt = math.nan if self.srtt_s is None else self.srtt_s
        self.srtt_s, self.rttvar_s, self.rto_s = rtt_sample(srtt, self.rttvar_s, rtt_s, self.resend_timeout_min_s,
                                                            self.resend_timeout_s)

    def heard(self, now: float) -> None:
        """A valid frame came from the peer at ``now``."""
        self._heard_s = now

    def peer_silent(self, now: float) -> bool:
        """Nothing heard from the peer for ``peer_timeout_s``: another address may take over."""
        return now - self._heard_s >= self.peer_timeout_s

    def on_timeout(self, now: float) -> Timeout:
        """Call when ``now >= deadline``: resend (with back-off) and/or report the peer lost."""
        if not self.awaiting:
            return Timeout.NONE
        action = Timeout.NONE
        if not self.peer_lost and now >= self._lost_at_s:
            self.peer_lost = True
            action |= Timeout.PEER_LOST
        if now >= self._resend_at_s:
            self.resends += 1
            self._resent = True
            self._interval_s = min(2.0 * self._interval_s, self.backoff_max_s)
            self._resend_at_s = now + self._interval_s
            action |= Timeout.RESEND
        return action


class Pacer:
    """Paces sends at ``speed`` x real time: state(t) is due at ``anchor + t / speed`` (wall seconds).

    ``speed <= 0`` means as fast as possible (never wait). The anchor is set by the first call; if the sender
    falls behind by more than ``max_lag_s`` (a stalled peer, a slow machine) the anchor moves so the lost wall
    time is not made up in a burst. Pacing only delays sends: lockstep keeps results independent of speed.
    """

    __slots__ = ("_anchor_s", "_inv", "max_lag_s", "speed")

    def __init__(self, speed: float, *, max_lag_s: float = 0.1) -> None:
        if not speed >= 0 or math.isinf(speed):
            raise ValueError(f"speed must be finite and >= 0 (0 = as fast as possible), got {speed}")
        self.speed = float(speed)
        self.max_lag_s = float(max_lag_s)
        self._inv = 1e-6 / self.speed if self.speed > 0 else 0.0
        self._anchor_s: float | None = None

    def wait_s(self, t_us: int, now: float) -> float:
        """Seconds to wait before sending the state for ``t_us`` (<= 0: send now)."""
        if self._inv == 0.0:
            return 0.0
        offset = t_us * self._inv
        if self._anchor_s is None:
            self._anchor_s = now - offset
            return 0.0
        wait = self._anchor_s + offset - now
        if wait < -self.max_lag_s:
            self._anchor_s = now - offset
            return 0.0
        return wait
