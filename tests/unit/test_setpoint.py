"""Offboard setpoints: type_mask handling, NED -> ENU, stamps, propagation, refusal of bad samples."""

from __future__ import annotations

import math
from typing import Any

import pytest

from fc.control.cascade import Setpoint
from fc.setpoint import (
    FORCE_SET,
    IGNORE_ACCELERATION,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_X,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    MAV_FRAME_LOCAL_NED,
    SetpointError,
    SetpointStore,
    propagate,
    sample_from_local_ned,
)
from sitl_common import frames

POS = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE
POS_YAW = IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW_RATE
POS_VEL = IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE
POS_VEL_ACC_YAW_RATE = 0


def msg(mask: int, **kw: Any) -> dict[str, Any]:
    fields: dict[str, Any] = {
        "coordinate_frame": MAV_FRAME_LOCAL_NED, "type_mask": mask, "time_boot_ms": 0,
        "x": 1.0, "y": 2.0, "z": -3.0, "vx": 0.4, "vy": -0.2, "vz": -0.5,
        "afx": 0.1, "afy": 0.2, "afz": -0.3, "yaw": 0.25, "yaw_rate": 0.1,
    }
    fields.update(kw)
    return fields


def sample(mask: int, now_us: int = 0, **kw: Any) -> Any:
    return sample_from_local_ned(now_us=now_us, **msg(mask, **kw))


def test_position_only_is_converted_to_enu_and_ignores_the_rest() -> None:
    s = sample(POS)
    assert s.pos == frames.ned_to_enu((1.0, 2.0, -3.0)) == (2.0, 1.0, 3.0)
    assert s.vel == (0.0, 0.0, 0.0) and s.acc == (0.0, 0.0, 0.0)
    assert s.yaw is None and s.yaw_rate == 0.0
    sp = propagate(s, 5_000_000, 0, hold_yaw=0.7)
    assert sp == Setpoint((2.0, 1.0, 3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), 0.7, 0.0)


def test_yaw_is_converted_ned_to_enu() -> None:
    s = sample(POS_YAW, yaw=0.0)  # facing North
    assert s.yaw == pytest.approx(math.pi / 2)
    s = sample(POS_YAW, yaw=math.pi / 2)  # facing East
    assert s.yaw == pytest.approx(0.0)
    assert s.yaw == pytest.approx(frames.yaw_ned_to_enu(math.pi / 2))


def test_position_velocity_acceleration_yaw_rate_propagate() -> None:
    s = sample(POS_VEL_ACC_YAW_RATE, time_boot_ms=1000)
    assert s.stamp_us == 1_000_000
    assert s.vel == (-0.2, 0.4, 0.5) and s.acc == (0.2, 0.1, 0.3)
    assert s.yaw_rate == -0.1  # counter-clockwise in ENU is clockwise in NED
    t_arm = 500_000  # armed before the stamp: dt counts from the stamp
    sp = propagate(s, 3_000_000, t_arm, hold_yaw=9.0)
    dt = 2.0
    p, v, a = (2.0, 1.0, 3.0), s.vel, s.acc
    assert sp.pos == pytest.approx(tuple(p[i] + v[i] * dt + 0.5 * a[i] * dt * dt for i in range(3)), abs=1e-12)
    assert sp.vel == pytest.approx(tuple(v[i] + a[i] * dt for i in range(3)), abs=1e-12)
    assert sp.acc == s.acc
    assert sp.yaw_rad == pytest.approx(frames.wrap_pi(s.yaw - 0.1 * dt), abs=1e-12)
    assert sp.yaw_rate_radps == -0.1


def test_sample_stamped_before_arming_counts_from_the_arm_instant() -> None:
    s = sample(POS_VEL, time_boot_ms=1000)
    at_arm = propagate(s, 4_000_000, 4_000_000, hold_yaw=0.0)
    assert at_arm.pos == (2.0, 1.0, 3.0)
    later = propagate(s, 4_500_000, 4_000_000, hold_yaw=0.0)
    assert later.pos == pytest.approx((2.0 - 0.2 * 0.5, 1.0 + 0.4 * 0.5, 3.0 + 0.5 * 0.5), abs=1e-12)


def test_zero_stamp_means_receipt_time() -> None:
    s = sample(POS_VEL, now_us=7_000_000)
    assert s.stamp_us == 7_000_000 and s.received_us == 7_000_000
    sp = propagate(s, 7_000_000, 0, hold_yaw=0.0)
    assert sp.pos == (2.0, 1.0, 3.0)


def test_yaw_rate_feed_forward_wraps() -> None:
    s = sample(IGNORE_VELOCITY | IGNORE_ACCELERATION, yaw=math.pi / 2 - 3.0, yaw_rate=-1.0)  # yaw_enu = 3.0
    sp = propagate(s, 1_000_000, 0, hold_yaw=0.0)
    assert sp.yaw_rad == pytest.approx(frames.wrap_pi(4.0)) and -math.pi <= sp.yaw_rad < math.pi


@pytest.mark.parametrize(
    ("mask", "why"),
    [
        (IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE, "velocity"),  # velocity only
        (IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW | IGNORE_YAW_RATE, "acceleration"),  # acceleration only
        (IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, "only"),  # yaw rate only
        (IGNORE_X | IGNORE_VELOCITY | IGNORE_ACCELERATION, "partial position"),
        (IGNORE_ACCELERATION & ~64 | IGNORE_YAW, "partial acceleration"),
        (FORCE_SET | IGNORE_VELOCITY | IGNORE_YAW, "force"),
        (IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, "yaw rate without yaw"),
    ],
)
def test_unsupported_masks_are_refused(mask: int, why: str) -> None:
    with pytest.raises(SetpointError, match=why):
        sample(mask)


def test_other_frames_are_refused() -> None:
    with pytest.raises(SetpointError, match="frame"):
        sample(POS, coordinate_frame=8)  # BODY_NED


@pytest.mark.parametrize(
    ("mask", "field"),
    [(POS, "x"), (POS, "z"), (POS_VEL, "vy"), (0, "afz"), (POS_YAW, "yaw"), (0, "yaw_rate")],
)
@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf])
def test_non_finite_used_fields_are_refused(mask: int, field: str, bad: float) -> None:
    with pytest.raises(SetpointError, match="non-finite"):
        sample(mask, **{field: bad})


def test_non_finite_ignored_fields_are_fine() -> None:
    nan = math.nan
    s = sample(POS, vx=nan, vy=nan, vz=nan, afx=nan, afy=nan, afz=nan, yaw=nan, yaw_rate=nan)
    assert s.pos == (2.0, 1.0, 3.0) and s.vel == (0.0, 0.0, 0.0) and s.yaw is None


def test_store_keeps_the_last_good_sample_and_counts() -> None:
    store = SetpointStore()
    assert not store.has_setpoint and store.setpoint_at(0, 0, 0.0) is None
    assert not store.fresh(0, 0.0)
    assert store.submit(1_000_000, 10.0, **msg(POS_YAW)) is None
    good = store.latest
    reason = store.submit(1_100_000, 10.1, **msg(POS_YAW, x=math.nan))
    assert reason is not None and "non-finite" in reason
    assert store.latest is good and store.accepted == 1 and store.refused == 1
    sp = store.setpoint_at(2_000_000, 1_500_000, hold_yaw=0.0)
    assert sp is not None and sp.pos == (2.0, 1.0, 3.0) and sp.yaw_rad == pytest.approx(frames.yaw_ned_to_enu(0.25))
    store.clear()
    assert store.latest is None


def test_freshness_on_either_clock() -> None:
    store = SetpointStore()
    store.submit(1_000_000, 100.0, **msg(POS))
    assert store.fresh(1_500_000, 200.0)  # 0.5 s of simulated time
    assert not store.fresh(1_500_001, 200.0)
    assert store.fresh(60_000_000, 100.5)  # simulation far ahead, but the GCS sent it 0.5 s ago (wall)
    assert not store.fresh(60_000_000, 100.6)
