"""fc's per-exchange record (fc.state): the core's objects are views of one record, and the setpoint store's ring
keeps its samples as a list in stamp order would (a stable sort, the oldest queued one dropped when full)."""

from __future__ import annotations

import bisect

import numpy as np

from fc.config import load_config
from fc.setpoint import MAX_PENDING, SetpointStore
from fc.state import STATE, TASK_GENERAL, TASK_HOLD, new_state
from fc.vehicle import Vehicle

POS_ONLY = 0b0000_1111_1111_1000  # position, no yaw


def _submit(store: SetpointStore, now_us: int, stamp_ms: int, x: float) -> None:
    assert store.submit(now_us, 0.0, coordinate_frame=1, type_mask=POS_ONLY, time_boot_ms=stamp_ms, x=x, y=0.0,
                        z=-1.0, vx=0.0, vy=0.0, vz=0.0, afx=0.0, afy=0.0, afz=0.0, yaw=0.0, yaw_rate=0.0) is None


def test_the_cores_objects_are_views_of_the_vehicles_one_record() -> None:
    v = Vehicle(load_config())
    r = v.record
    assert r.dtype == STATE and r.shape == (1,)
    for obj in (v.commander, v.land, v.setpoints, v.cascade, v.navigator):
        assert obj.record is r
    v.commander.armed = True
    v.land.state = 1
    v.land.since_us = 123
    v.t_arm = 5000
    v.cascade.pos_div.next_us = 40_000
    assert (bool(r["cmd_armed"][0]), int(r["land_state"][0]), int(r["land_since"][0]), int(r["t_arm"][0]),
            int(r["pos_next"][0])) == (True, 1, 123, 5000, 40_000)
    r["land_since"] = -1
    r["t_arm"] = -1
    assert v.land.since_us is None and v.t_arm is None  # -1 reads as None
    v.navigator.hold_at(v.sp)
    assert r["task"][0] == TASK_GENERAL  # a new task: Python's until the next tick says otherwise
    assert TASK_HOLD != TASK_GENERAL


def test_the_ring_keeps_the_queue_a_sorted_list_would() -> None:
    store = SetpointStore(record=new_state())
    now = 1_000_000
    _submit(store, now, now // 1000, 0.0)  # the latest, for now
    rng = np.random.default_rng(7)
    model: list[int] = []  # the queued stamps (us) as the list the ring replaced kept them
    for k in range(MAX_PENDING + 60):
        stamp_ms = now // 1000 + 10 + k * 2 - (int(rng.integers(1, 9)) if k % 9 == 4 else 0)  # some out of order
        _submit(store, now, stamp_ms, float(k))
        if len(model) >= MAX_PENDING:
            model.pop(0)
        bisect.insort_right(model, stamp_ms * 1000)
    assert [s.stamp_us for s in store.pending] == model
    assert store.latest is not None and store.latest.stamp_us == now
    assert store.setpoint_at(model[3], 0, 0.0) is not None  # the samples due at model[3] promoted
    latest = store.latest
    assert latest is not None and latest.stamp_us == model[3]
    assert [s.stamp_us for s in store.pending] == model[4:]
    _submit(store, now + 5, 0, 9.0)  # stamped now: the queue cleared
    assert store.pending == [] and store.latest is not None and store.latest.pos[1] == 9.0  # NED x: ENU y
