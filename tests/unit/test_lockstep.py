"""The lockstep state machine and the pacer on a fake wall clock (no sockets)."""

from __future__ import annotations

import math

import pytest

from simlink.link.lockstep import Lockstep, Pacer, Reply, Timeout, accept


def _ls(**kw: float) -> Lockstep:
    args = {"period_us": 2000, "resend_timeout_s": 0.02, "resend_backoff_max_s": 1.0, "peer_timeout_s": 2.0}
    args.update(kw)
    return Lockstep(**args)


def test_exchanges_advance_t_only_on_the_matching_reply() -> None:
    ls = _ls()
    assert ls.t_us == 0 and not ls.awaiting and ls.deadline == math.inf
    assert ls.on_controls(0) is Reply.FUTURE  # nothing sent yet: not an answer
    for k in range(5):
        ls.sent_state(10.0 + k)
        assert ls.awaiting and ls.deadline == pytest.approx(10.0 + k + 0.02)
        assert ls.on_controls(k * 2000) is Reply.ACCEPT
        assert ls.t_us == (k + 1) * 2000 and not ls.awaiting
    assert ls.exchanges == 5 and ls.resends == 0


def test_duplicate_stale_and_future_replies_are_counted_and_ignored() -> None:
    ls = _ls()
    for k in range(3):
        ls.sent_state(0.0)
        assert ls.on_controls(k * 2000) is Reply.ACCEPT
    ls.sent_state(1.0)  # state t = 6000 out
    assert ls.on_controls(4000) is Reply.DUPLICATE  # the reply accepted last, again
    assert ls.on_controls(0) is Reply.STALE
    assert ls.on_controls(2000) is Reply.STALE
    assert ls.on_controls(8000) is Reply.FUTURE
    assert ls.on_controls(6001) is Reply.FUTURE
    assert ls.t_us == 6000 and ls.awaiting
    assert ls.counts == {Reply.DUPLICATE: 1, Reply.STALE: 2, Reply.FUTURE: 2}
    assert ls.on_controls(6000) is Reply.ACCEPT
    assert ls.on_controls(6000) is Reply.DUPLICATE  # before the next state went out, too
    assert ls.exchanges == 4


def test_first_reply_is_never_a_duplicate() -> None:
    ls = _ls()
    ls.sent_state(0.0)
    assert ls.on_controls(-2000) is Reply.STALE


def test_resends_back_off_and_the_peer_is_reported_lost_once_then_back() -> None:
    ls = _ls(resend_timeout_s=0.02, resend_backoff_max_s=0.1, peer_timeout_s=0.5)
    ls.sent_state(0.0)
    assert ls.on_timeout(0.01) is Timeout.NONE  # early call: nothing due
    times, now, lost_at = [], 0.0, None
    while now < 2.0:
        now = ls.deadline
        action = ls.on_timeout(now)
        if action & Timeout.RESEND:
            times.append(now)
        if action & Timeout.PEER_LOST:
            assert lost_at is None, "reported twice"
            lost_at = now
    intervals = [b - a for a, b in zip([0.0, *times], times)]
    assert intervals[:3] == pytest.approx([0.02, 0.04, 0.08])
    assert max(intervals) == pytest.approx(0.1) and intervals[-1] == pytest.approx(0.1)
    assert lost_at == pytest.approx(0.5) and ls.peer_lost and ls.waiting_for(lost_at) == pytest.approx(0.5)
    assert ls.resends == len(times) and ls.t_us == 0
    assert ls.on_controls(0) is Reply.ACCEPT_RECOVERED
    assert not ls.peer_lost and ls.deadline == math.inf and ls.on_timeout(10.0) is Timeout.NONE
    ls.sent_state(3.0)  # the back-off starts over for the next state
    assert ls.deadline == pytest.approx(3.02)
    assert ls.on_controls(2000) is Reply.ACCEPT


def test_sending_to_a_new_peer_restarts_the_timers() -> None:
    ls = _ls(peer_timeout_s=0.5)
    ls.sent_state(0.0)
    ls.on_timeout(0.02)
    ls.on_timeout(0.06)
    ls.sent_state(0.3)  # new peer: the same state goes to it now
    assert ls.deadline == pytest.approx(0.32)
    assert ls.on_timeout(0.32) is Timeout.RESEND
    assert not (ls.on_timeout(0.79) & Timeout.PEER_LOST)
    assert ls.on_timeout(0.8) & Timeout.PEER_LOST


def test_bad_arguments() -> None:
    with pytest.raises(ValueError, match="period"):
        Lockstep(period_us=0)
    with pytest.raises(ValueError, match="positive"):
        Lockstep(period_us=2000, peer_timeout_s=0.0)
    with pytest.raises(ValueError, match="speed"):
        Pacer(-1.0)
    with pytest.raises(ValueError, match="speed"):
        Pacer(math.inf)


def test_pacer_waits_for_wall_time_and_reanchors_when_far_behind() -> None:
    fast = Pacer(0.0)
    assert fast.wait_s(10**9, 0.0) == 0.0
    p = Pacer(2.0, max_lag_s=0.1)
    assert p.wait_s(0, 100.0) == 0.0  # anchors: t = 0 is due now
    assert p.wait_s(2000, 100.0) == pytest.approx(0.001)  # 2 ms simulated at 2x = 1 ms wall
    assert p.wait_s(2000, 100.001) == pytest.approx(0.0, abs=1e-12)
    assert p.wait_s(1_000_000, 100.3) == pytest.approx(0.2)
    assert p.wait_s(1_000_000, 100.55) == pytest.approx(-0.05)  # a little behind: catch up, no wait
    assert p.wait_s(1_000_000, 110.0) == 0.0  # far behind (stalled peer): re-anchor at now
    assert p.wait_s(1_002_000, 110.0) == pytest.approx(0.001)
    assert Pacer(1.0).wait_s(0, 5.0) == 0.0


def test_link_config_defaults_and_checks() -> None:
    from simlink.config import load_config
    from sitl_common.config import ConfigError

    cfg = load_config()
    assert cfg.link.exchange_hz == 500 and cfg.exchange_steps() == 2 and cfg.link.resend_timeout_ms == 20.0
    with pytest.raises(ConfigError, match=r"link\.exchange_hz = 400: must divide physics\.rate_hz = 1000"):
        load_config(overrides={"link": {"exchange_hz": 400}}).exchange_steps()
    with pytest.raises(ConfigError, match="must divide 1000000"):
        load_config(overrides={"link": {"exchange_hz": 3}})
    with pytest.raises(ConfigError, match=r"link\.peer_timeout_s = 0\.0"):
        load_config(overrides={"link": {"peer_timeout_s": 0.0}})
    assert cfg.link.resend_timeout_min_ms == 0.5
    with pytest.raises(ConfigError, match=r"resend_timeout_min_ms=30\.0 must not exceed link\.resend_timeout_ms=20\.0"):
        load_config(overrides={"link": {"resend_timeout_min_ms": 30.0}})


def test_resend_timeout_adapts_to_the_round_trip_rfc6298_within_floor_and_ceiling() -> None:
    ls = _ls(resend_timeout_s=0.02, resend_timeout_min_s=0.0005)
    assert ls.rto_s == 0.02  # before any sample: the ceiling
    now = 0.0
    ls.sent_state(now)
    assert ls.on_controls(0, now + 0.001) is Reply.ACCEPT  # first sample R = 1 ms: srtt = R, rttvar = R / 2
    assert ls.srtt_s == pytest.approx(0.001) and ls.rttvar_s == pytest.approx(0.0005)
    assert ls.rto_s == pytest.approx(0.003)
    ls.sent_state(1.0)
    assert ls.deadline == pytest.approx(1.003)
    assert ls.on_controls(2000, 1.0 + 0.002) is Reply.ACCEPT  # R = 2 ms
    assert ls.rttvar_s == pytest.approx(0.75 * 0.0005 + 0.25 * 0.001)
    assert ls.srtt_s == pytest.approx(0.875 * 0.001 + 0.125 * 0.002)
    assert ls.rto_s == pytest.approx(ls.srtt_s + 4 * ls.rttvar_s)
    for k in range(2, 200):  # steady 50 us round trips: down to the floor
        ls.sent_state(float(k))
        ls.on_controls(k * 2000, k + 50e-6)
    assert ls.srtt_s == pytest.approx(50e-6, rel=1e-3) and ls.rto_s == 0.0005
    for k in range(200, 260):  # 1 s round trips: up to the ceiling
        ls.sent_state(float(k))
        ls.on_controls(k * 2000, k + 1.0)
    assert ls.rto_s == 0.02


def test_a_resent_state_gives_no_round_trip_sample_karn() -> None:
    ls = _ls(resend_timeout_s=0.02, resend_timeout_min_s=0.0005)
    ls.sent_state(0.0)
    assert ls.on_timeout(0.02) & Timeout.RESEND
    assert ls.on_controls(0, 0.5) is Reply.ACCEPT  # which send does it answer? not a sample
    assert ls.srtt_s is None and ls.rto_s == 0.02
    ls.sent_state(1.0)
    assert ls.on_controls(2000, 1.001) is Reply.ACCEPT
    assert ls.srtt_s == pytest.approx(0.001)


def test_a_floor_above_the_ceiling_is_refused() -> None:
    with pytest.raises(ValueError):
        _ls(resend_timeout_s=0.001, resend_timeout_min_s=0.002)


def test_the_peer_may_change_only_after_it_was_silent_for_the_peer_timeout() -> None:
    ls = _ls(peer_timeout_s=0.5)
    assert ls.peer_silent(0.0)  # nobody heard yet
    ls.heard(10.0)
    assert not ls.peer_silent(10.0) and not ls.peer_silent(10.49)
    assert ls.peer_silent(10.5)
    ls.heard(10.6)
    assert not ls.peer_silent(11.0)


def test_sent_state_returns_the_deadline_and_accept_is_on_controls_accept() -> None:
    """The hot path's calls (simlink.link.hotpath): sent_state's return is ``deadline``; ``accept(record, now)``
    does what on_controls(t_us, now) does with the awaited reply, RTT sample, recovery and counters included."""
    kwargs = dict(period_us=2000, resend_timeout_s=0.02, resend_backoff_max_s=0.5, peer_timeout_s=0.1,
                  resend_timeout_min_s=0.001)
    a, b = Lockstep(**kwargs), Lockstep(**kwargs)
    now = 10.0
    for k in range(60):
        for ls in (a, b):
            assert ls.sent_state(now) == ls.deadline
        if k % 10 == 3:  # a lost reply: resends, then the peer is reported lost
            later = now
            while not a.peer_lost:
                later = max(later + 1e-4, a.deadline)
                assert a.on_timeout(later) == b.on_timeout(later)
            assert a.sent_state(later) == a.deadline  # deadline while lost: the resend timer only
            b.sent_state(later)
            now = later
        now += 0.0002 + 0.0001 * (k % 4)
        assert a.on_controls(a.t_us, now) == (Reply.ACCEPT_RECOVERED if accept(b.record[0], now) else Reply.ACCEPT)
        assert (a.t_us, a.exchanges, a.rto_s, a.srtt_s, a.rttvar_s, a.peer_lost, a.awaiting, a.resends) == \
               (b.t_us, b.exchanges, b.rto_s, b.srtt_s, b.rttvar_s, b.peer_lost, b.awaiting, b.resends)
    assert a.rto_s < 0.02 and a.exchanges == 60
