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
from typing import Any

import numpy as np
from numba.extending import register_jitable


@register_jitable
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


#: The lockstep's state, named once: a ``Lockstep``'s attributes are views of one record with these fields (a
#: structured dtype that holds them, ``simlink.link.hotpath.LINK`` for the plant process), which the compiled
#: exchange reads and writes as the same memory through the functions below.
FIELDS: list[tuple[str, type]] = [
    ("period_us", np.int64),
    ("t_us", np.int64),  # the simulated time of the current state
    ("awaiting", np.bool_),  # state(t_us) has been sent and not yet answered
    ("peer_lost", np.bool_),
    ("resent", np.bool_),  # the current state went out more than once (Karn: no RTT sample)
    ("exchanges", np.int64),
    ("resends", np.int64),
    ("duplicate", np.int64),
    ("stale", np.int64),
    ("future", np.int64),
    ("resend_timeout_s", np.float64),  # the RTO's ceiling (and its value before the first sample)
    ("resend_timeout_min_s", np.float64),
    ("backoff_max_s", np.float64),
    ("peer_timeout_s", np.float64),
    ("rto_s", np.float64),
    ("srtt_s", np.float64),  # NaN before the first sample
    ("rttvar_s", np.float64),
    ("sent_s", np.float64),
    ("heard_s", np.float64),
    ("interval_s", np.float64),
    ("resend_at_s", np.float64),
    ("lost_at_s", np.float64),
]
STATE = np.dtype(FIELDS)


@register_jitable
def deadline(r) -> float:
    """Wall time of the next ``on_timeout`` action of the lockstep record ``r`` (inf when nothing is awaited)."""
    if not r["awaiting"]:
        return math.inf
    resend, lost = r["resend_at_s"], r["lost_at_s"]
    return resend if r["peer_lost"] or resend <= lost else lost


@register_jitable
def sent_state(r, now: float) -> float:
    """State ``t_us`` of the lockstep record ``r`` went out at ``now``: wait for its reply. Returns the deadline."""
    r["awaiting"] = True
    r["sent_s"] = now
    r["resent"] = False
    interval = r["rto_s"]
    r["interval_s"] = interval
    r["resend_at_s"] = now + interval
    r["lost_at_s"] = now + r["peer_timeout_s"]
    return deadline(r)


@register_jitable
def accept(r, now: float) -> bool:
    """The reply for the awaited state of the lockstep record ``r`` at wall time ``now`` (NaN: no RTT sample): a
    round-trip sample if the state went out once (RFC 6298, ``rtt_sample``), t advances, nothing is awaited.
    Returns True if the peer had been reported lost (``ACCEPT_RECOVERED``)."""
    if now == now and not r["resent"]:
        rtt = now - r["sent_s"]
        if rtt >= 0.0:
            srtt, rttvar, rto = rtt_sample(r["srtt_s"], r["rttvar_s"], rtt, r["resend_timeout_min_s"],
                                           r["resend_timeout_s"])
            r["srtt_s"] = srtt
            r["rttvar_s"] = rttvar
            r["rto_s"] = rto
    r["t_us"] += r["period_us"]
    r["awaiting"] = False
    r["exchanges"] += 1
    r["resend_at_s"] = math.inf
    r["lost_at_s"] = math.inf
    recovered = r["peer_lost"]
    r["peer_lost"] = False
    return recovered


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


def field(name: str) -> property:
    """An attribute that reads and writes the field ``name`` of its record (``self._r``) as the Python number its
    dtype gives (``item()``: int, float or bool)."""

    def get(self: Any) -> Any:
        return self._r[name].item()

    def put(self: Any, value: Any) -> None:
        self._r[name] = value

    return property(get, put, doc=f"The link record's ``{name}``.")


class Lockstep:
    """The server side of the lockstep link: a typed view of one record (``FIELDS``) that the compiled exchange
    shares. ``t_us`` is the simulated time of the current state."""

    __slots__ = ("_r", "record")

    def __init__(
        self,
        *,
        period_us: int,
        resend_timeout_s: float = 0.02,
        resend_backoff_max_s: float = 1.0,
        peer_timeout_s: float = 2.0,
        resend_timeout_min_s: float | None = None,
        t0_us: int = 0,
        record: np.ndarray | None = None,
    ) -> None:
        """``record``: a one-element structured array holding ``FIELDS`` (its other fields are left alone) to keep
        the state in, else a new one."""
        if period_us <= 0:
            raise ValueError(f"period_us must be positive, got {period_us}")
        if not (resend_timeout_s > 0 and resend_backoff_max_s > 0 and peer_timeout_s > 0):
            raise ValueError("timeouts must be positive")
        floor = resend_timeout_s if resend_timeout_min_s is None else resend_timeout_min_s
        if not 0 < floor <= resend_timeout_s:
            raise ValueError("resend_timeout_min_s must be in (0, resend_timeout_s]")
        #: The one-element array the state lives in (``self._r`` is its element: field access by name).
        self.record = np.zeros(1, dtype=STATE) if record is None else record
        r = self._r = self.record[0]
        for name, _ in FIELDS:
            r[name] = 0
        r["period_us"] = int(period_us)
        r["resend_timeout_s"] = float(resend_timeout_s)
        r["resend_timeout_min_s"] = float(floor)
        r["rto_s"] = float(resend_timeout_s)  # RFC 6298's RTO: the ceiling until the first sample
        r["srtt_s"] = math.nan
        r["heard_s"] = -math.inf
        r["backoff_max_s"] = max(float(resend_backoff_max_s), float(resend_timeout_s))
        r["peer_timeout_s"] = float(peer_timeout_s)
        r["t_us"] = int(t0_us)
        r["resend_at_s"] = math.inf
        r["lost_at_s"] = math.inf

    t_us = field("t_us")
    awaiting = field("awaiting")
    peer_lost = field("peer_lost")
    exchanges = field("exchanges")
    resends = field("resends")
    rto_s = field("rto_s")
    rttvar_s = field("rttvar_s")

    @property
    def srtt_s(self) -> float | None:
        """The smoothed round trip (None before the first sample)."""
        v = float(self._r["srtt_s"])
        return None if v != v else v

    @property
    def counts(self) -> dict[Reply, int]:
        """The replies classified and ignored, by kind."""
        return {kind: int(self._r[kind.name.lower()]) for kind in (Reply.DUPLICATE, Reply.STALE, Reply.FUTURE)}

    @property
    def deadline(self) -> float:
        """Wall time of the next ``on_timeout`` action (inf when nothing is awaited)."""
        return float(deadline(self._r))

    def waiting_for(self, now: float) -> float:
        """Wall seconds since the current state was sent (0 when nothing is awaited)."""
        return now - float(self._r["sent_s"]) if self._r["awaiting"] else 0.0

    def sent_state(self, now: float) -> float:
        """State ``t_us`` went out for the first time (or to a new peer): start waiting for its reply. Returns
        ``deadline``."""
        return float(sent_state(self._r, now))

    def on_controls(self, time_usec: int, now: float | None = None) -> Reply:
        """Classify a reply stamped ``time_usec``; on ``ACCEPT*`` t has advanced and nothing is awaited. ``now``
        (wall s): the round trip of a state sent once is a sample of the resend timeout's estimate."""
        r = self._r
        t = int(r["t_us"])
        if time_usec == t and r["awaiting"]:  # the awaited reply: ``accept``, what the compiled exchange runs
            return Reply.ACCEPT_RECOVERED if accept(r, math.nan if now is None else now) else Reply.ACCEPT
        if time_usec == t - int(r["period_us"]) and r["exchanges"]:
            kind = Reply.DUPLICATE
        elif time_usec < t:
            kind = Reply.STALE
        else:
            kind = Reply.FUTURE
        r[kind.name.lower()] += 1  # the counter of each kind is named after it
        return kind

    def heard(self, now: float) -> None:
        """A valid frame came from the peer at ``now``."""
        self._r["heard_s"] = now

    def peer_silent(self, now: float) -> bool:
        """Nothing heard from the peer for ``peer_timeout_s``: another address may take over."""
        r = self._r
        return bool(now - r["heard_s"] >= r["peer_timeout_s"])

    def on_timeout(self, now: float) -> Timeout:
        """Call when ``now >= deadline``: resend (with back-off) and/or report the peer lost."""
        r = self._r
        action = Timeout.NONE  # (nothing awaited: both times are inf)
        if not r["peer_lost"] and now >= r["lost_at_s"]:
            r["peer_lost"] = True
            action |= Timeout.PEER_LOST
        if now >= r["resend_at_s"]:
            r["resends"] += 1
            r["resent"] = True
            interval = min(2.0 * float(r["interval_s"]), float(r["backoff_max_s"]))
            r["interval_s"] = interval
            r["resend_at_s"] = now + interval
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
        anchor = self._anchor_s
        if anchor is None or anchor + offset - now < -self.max_lag_s:
            self._anchor_s = now - offset
            return 0.0
        return anchor + offset - now
