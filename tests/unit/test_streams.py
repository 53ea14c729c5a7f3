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


class ReferenceStreams:
    """Streams as it was (a dict of next times walked over the intervals' dict): the reference of the list."""

    def __init__(self, rates_hz: dict[int, float]) -> None:
        self._defaults = {m: round(1e6 / hz) for m, hz in rates_hz.items()}
        self._interval: dict[int, int] = dict(self._defaults)
        self._next: dict[int, int] = {}
        self.next_us = 0

    def set_interval(self, msg_id: int, interval_us: int) -> bool:
        if msg_id not in self._defaults:
            return False
        self._interval[msg_id] = self._defaults[msg_id] if interval_us == 0 else (-1 if interval_us < 0
                                                                                 else interval_us)
        self._next.pop(msg_id, None)
        self.next_us = 0
        return True

    def reset(self) -> None:
        self._next.clear()
        self.next_us = 0

    def due(self, t_us: int) -> list[int]:
        if t_us < self.next_us:
            return []
        out = []
        nxt = self._next
        earliest = None
        for msg_id, interval in self._interval.items():
            if interval < 0:
                continue
            n = nxt.get(msg_id)
            if n is None or t_us >= n:
                out.append(msg_id)
                n = n + interval if n is not None and t_us - n < interval else (t_us // interval + 1) * interval
                nxt[msg_id] = n
            if earliest is None or n < earliest:
                earliest = n
        self.next_us = earliest if earliest is not None else 1 << 62
        return out

    def push(self, msg_id: int, t_us: int) -> None:
        interval = self._interval.get(msg_id, -1)
        if interval > 0:
            n = -(-(t_us + interval) // interval) * interval
            self._next[msg_id] = n
            self.next_us = min(self.next_us, n)


def test_the_schedule_is_the_previous_one_over_changes_pushes_resets_and_late_ticks() -> None:
    import numpy as np

    rng = np.random.default_rng(7)
    ids = sorted(API_RATES_HZ)
    new, ref = Streams(API_RATES_HZ), ReferenceStreams(API_RATES_HZ)
    t = 1_234_000
    due_ticks = 0
    for _ in range(30_000):
        t += int(rng.choice([2000, 2000, 2000, 4000, 37_000, 250_000]))
        r = rng.random()
        if r < 0.004:
            args = (int(rng.choice([*ids, 12_345])), int(rng.choice([-1, 0, 20_000, 33_333, 1_000_000])))
            assert new.set_interval(*args) == ref.set_interval(*args)
        elif r < 0.006:
            new.reset()
            ref.reset()
        elif r < 0.01:
            args = (int(rng.choice(ids)), t)
            new.push(*args)
            ref.push(*args)
        got = new.due(t)
        assert got == ref.due(t) and new.next_us == ref.next_us, t
        due_ticks += bool(got)
    assert due_ticks > 10_000
