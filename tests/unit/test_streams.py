"""fc.mavlink.telemetry.Streams: each stream at its rate, on a grid shared by all streams."""

from __future__ import annotations

from collections import Counter

from fc.mavlink import telemetry as tm
from fc.mavlink.telemetry import API_RATES_HZ, Streams

TICK_US = 2000  # 500 exchanges per simulated second


def run(streams: Streams, t0_us: int, seconds: float, *, changes: dict[int, tuple[int, int]] | None = None,
        ) -> tuple[Counter, Counter]:
    """Ticks from ``t0_us``; ``changes``: tick time -> (msg_id, interval_us) set before that tick's ``due``.
    (count of each message id, count of ticks by the number of messages due at them)."""
    sent: Counter = Counter()
    ticks: Counter = Counter()
    for k in range(round(seconds * 1e6 / TICK_US)):
        t = t0_us + k * TICK_US
        if changes and t in changes:
            streams.set_interval(*changes[t])
        due = streams.due(t) if t >= streams.next_us else []
        sent.update(due)
        if due:
            ticks[len(due)] += 1
    return sent, ticks


def test_every_stream_keeps_its_rate_from_any_start_and_after_interval_changes() -> None:
    s = Streams(API_RATES_HZ)
    t0 = 1_234_000  # not on any grid point
    changes = {1_500_000: (tm.ATTITUDE, 20_000), 1_502_000: (tm.LOCAL_POSITION_NED, 20_000)}  # as fly() does
    sent, _ = run(s, t0, 20.0, changes=changes)
    end_s = t0 * 1e-6 + 20.0
    for msg_id, hz in API_RATES_HZ.items():
        expected = hz * 20
        if msg_id in (tm.ATTITUDE, tm.LOCAL_POSITION_NED):  # the default rate until the change, then 50 Hz
            change_s = next(t for t, (m, _) in changes.items() if m == msg_id) * 1e-6
            expected = hz * (change_s - t0 * 1e-6) + 50.0 * (end_s - change_s)
        assert abs(sent[msg_id] - expected) <= 2, (msg_id, sent[msg_id], expected)  # start and the change


def test_streams_restarted_at_different_ticks_share_their_ticks_after_one_interval() -> None:
    s = Streams(API_RATES_HZ)
    changes = {1_500_000: (tm.ATTITUDE, 20_000), 1_502_000: (tm.LOCAL_POSITION_NED, 20_000)}
    run(s, 1_234_000, 0.3, changes=changes)  # past the changes and one interval
    grid = []
    for k in range(500):  # one second: the 50 Hz streams fall due together, on multiples of 20 ms
        t = 1_534_000 + k * TICK_US
        due = s.due(t) if t >= s.next_us else []
        if tm.ATTITUDE in due or tm.LOCAL_POSITION_NED in due or tm.GLOBAL_POSITION_INT in due:
            assert {tm.ATTITUDE, tm.LOCAL_POSITION_NED, tm.GLOBAL_POSITION_INT} <= set(due), (t, due)
            grid.append(t)
        if tm.ATTITUDE_QUATERNION in due:  # 10 Hz: on the 50 Hz ticks
            assert t % 100_000 == 0 and tm.ATTITUDE in due
    assert len(grid) == 50 and all(t % 20_000 == 0 for t in grid)


def test_a_stream_late_by_a_whole_interval_skips_to_the_next_grid_point() -> None:
    s = Streams({tm.ATTITUDE: 50.0})
    assert s.due(1_000_000) == [tm.ATTITUDE] and s.next_us == 1_020_000
    assert s.due(1_021_000) == [tm.ATTITUDE] and s.next_us == 1_040_000  # late, less than an interval
    assert s.due(1_090_000) == [tm.ATTITUDE] and s.next_us == 1_100_000  # late by more: the next grid point
    s.push(tm.ATTITUDE, 1_101_000)  # sent outside the schedule: a grid point at least an interval later
    assert s.due(1_120_000) == [] and s.due(1_138_000) == [] and s.due(1_140_000) == [tm.ATTITUDE]
