"""Offboard setpoints: type_mask handling, NED -> ENU, stamps, propagation, refusal of bad samples."""

from __future__ import annotations

import math
import struct
from typing import Any

import pytest

from fc.control.cascade import Setpoint
from fc.setpoint import (
    ATT_IGNORE_ATTITUDE,
    ATT_IGNORE_RATES,
    ATT_IGNORE_THRUST,
    FORCE_SET,
    IGNORE_ACCELERATION,
    IGNORE_AX,
    IGNORE_POSITION,
    IGNORE_VELOCITY,
    IGNORE_VX,
    IGNORE_X,
    IGNORE_YAW,
    IGNORE_YAW_RATE,
    IGNORE_Z,
    LEASH_M,
    MAV_FRAME_BODY_NED,
    MAV_FRAME_LOCAL_NED,
    Fence,
    SetpointError,
    SetpointStore,
    attitude_from_target,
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
    assert all(math.isnan(v) for v in (*s.vel, *s.acc))  # not used
    assert s.yaw is None and s.yaw_rate is None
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
    assert s.yaw_rate == 1.0
    sp = propagate(s, 1_000_000, 0, hold_yaw=0.0)
    assert sp.yaw_rad == pytest.approx(frames.wrap_pi(4.0)) and -math.pi <= sp.yaw_rad < math.pi


@pytest.mark.parametrize(
    ("mask", "why"),
    [
        (IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, "no position"),  # yaw rate only
        (IGNORE_X | IGNORE_VELOCITY | IGNORE_ACCELERATION, "axis x"),
        (IGNORE_X | IGNORE_ACCELERATION, "x and y"),  # x by velocity, y by position
        (IGNORE_VX | IGNORE_ACCELERATION, "x and y"),
        (FORCE_SET | IGNORE_VELOCITY | IGNORE_YAW, "force"),
    ],
)
def test_unsupported_masks_are_refused(mask: int, why: str) -> None:
    with pytest.raises(SetpointError, match=why):
        sample(mask)


# What msg()'s fields are in the paper frame (ENU), and the vehicle the masks below are flown on.
_P = frames.ned_to_enu((1.0, 2.0, -3.0))
_V = frames.ned_to_enu((0.4, -0.2, -0.5))
_A = frames.ned_to_enu((0.1, 0.2, -0.3))
_Y = frames.yaw_ned_to_enu(0.25)
_R = frames.yaw_rate_ned_to_enu(0.1)
_MEAS_POS, _MEAS_VEL, _MEAS_YAW, _HOLD_YAW = (5.0, 6.0, 7.0), (0.1, 0.2, 0.3), 0.7, 0.3
_0 = (0.0, 0.0, 0.0)


def _add(*vs: tuple[float, ...], k: tuple[float, ...] | None = None) -> tuple[float, ...]:
    k = k or (1.0,) * len(vs)
    return tuple(sum(w * v[i] for w, v in zip(k, vs)) for i in range(3))


def _flown(mask: int, dt: float) -> tuple[tuple[float, ...], tuple[float, ...], tuple[float, ...], float, float]:
    """(pos, vel, acc, yaw, yaw rate) the vehicle is to fly ``dt`` after the sample (ENU), by docs/sitl.md:
    position axes propagate p + v dt + a dt^2/2, velocity-only axes fly a reference integrated from the
    vehicle's position, acceleration-only axes follow the vehicle with the feed-forward, a yaw rate without a yaw
    integrates from the vehicle's yaw, no yaw and no rate holds ``hold_yaw``."""
    h = 0.5 * dt * dt
    a_x = frames.ned_to_enu((0.1, 0.0, 0.0))  # NED x (North) only: ENU y
    table = {
        IGNORE_POSITION | IGNORE_ACCELERATION:
            (_add(_MEAS_POS, _V, k=(1.0, dt)), _V, _0, _Y + _R * dt, _R),
        IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW:
            (_MEAS_POS, _MEAS_VEL, _A, _MEAS_YAW + _R * dt, _R),
        IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE:
            (_add(_P, _V, k=(1.0, dt)), _V, _0, _HOLD_YAW, 0.0),
        0:
            (_add(_P, _V, _A, k=(1.0, dt, h)), _add(_V, _A, k=(1.0, dt)), _A, _Y + _R * dt, _R),
        IGNORE_Z | IGNORE_ACCELERATION:
            ((_P[0] + _V[0] * dt, _P[1] + _V[1] * dt, _MEAS_POS[2] + _V[2] * dt), _V, _0, _Y + _R * dt, _R),
        IGNORE_ACCELERATION & ~IGNORE_AX | IGNORE_YAW:
            (_add(_P, _V, a_x, k=(1.0, dt, h)), _add(_V, a_x, k=(1.0, dt)), a_x, _MEAS_YAW + _R * dt, _R),
        IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW:
            (_P, _0, _0, _MEAS_YAW + _R * dt, _R),
    }
    return table[mask]


@pytest.mark.parametrize(
    "mask",
    [
        IGNORE_POSITION | IGNORE_ACCELERATION,  # velocity (+ yaw, yaw rate)
        IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW,  # acceleration + yaw rate
        IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE,  # position + velocity
        0,  # everything
        IGNORE_Z | IGNORE_ACCELERATION,  # horizontal position + velocity, vertical velocity only
        IGNORE_ACCELERATION & ~IGNORE_AX | IGNORE_YAW,  # acceleration on x only, as feed-forward
        IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW,  # yaw rate without yaw
    ],
)
def test_px4_mask_combinations_are_accepted(mask: int) -> None:
    """Each mask PX4 takes is accepted and flown as it says: the setpoint the cascade gets at the sample's
    instant and 0.1 s later (the vehicle not moving), field by field."""
    store = SetpointStore()
    assert store.submit(0, **msg(mask)) is None
    for t_us in (0, 100_000):
        sp = store.setpoint_at(t_us, 0, _HOLD_YAW, meas_pos=_MEAS_POS, meas_vel=_MEAS_VEL, meas_yaw=_MEAS_YAW)
        assert sp is not None
        pos, vel, acc, yaw, rate = _flown(mask, t_us * 1e-6)
        assert sp.pos == pytest.approx(pos, abs=1e-12), "position"
        assert sp.vel == pytest.approx(vel, abs=1e-12), "velocity"
        assert sp.acc == pytest.approx(acc, abs=1e-12), "acceleration"
        assert sp.yaw_rad == pytest.approx(frames.wrap_pi(yaw), abs=1e-12), "yaw"
        assert sp.yaw_rate_radps == pytest.approx(rate, abs=1e-12), "yaw rate"


def test_other_frames_are_refused() -> None:
    with pytest.raises(SetpointError, match="frame"):
        sample(POS, coordinate_frame=7)  # LOCAL_OFFSET_NED


def test_body_ned_rotates_velocity_by_heading_and_ignores_position() -> None:
    att = frames.euler_ned_to_enu((0.0, 0.0, math.pi / 2))  # facing East
    s = sample_from_local_ned(now_us=0, att_enu=att, **msg(IGNORE_ACCELERATION, coordinate_frame=MAV_FRAME_BODY_NED,
                                                            vx=1.0, vy=0.0, vz=-0.5))
    assert all(math.isnan(v) for v in s.pos)
    assert s.vel == pytest.approx((1.0, 0.0, 0.5), abs=1e-12)  # forward = East; up 0.5
    with pytest.raises(SetpointError, match="no position"):
        sample_from_local_ned(now_us=0, **msg(POS, coordinate_frame=MAV_FRAME_BODY_NED))


def test_velocity_only_flies_a_moving_reference_on_a_leash() -> None:
    store = SetpointStore()
    assert store.submit(0, **msg(IGNORE_POSITION | IGNORE_ACCELERATION | IGNORE_YAW | IGNORE_YAW_RATE,
                                 vx=1.0, vy=0.0, vz=0.0)) is None  # North 1 m/s = ENU +y
    here = (5.0, 6.0, 7.0)
    sp = store.setpoint_at(0, 0, 0.3, meas_pos=here)
    assert sp is not None and sp.pos == here and sp.vel == (0.0, 1.0, 0.0) and sp.yaw_rad == 0.3
    sp = store.setpoint_at(100_000, 0, 0.3, meas_pos=here)
    assert sp is not None and sp.pos == pytest.approx((5.0, 6.1, 7.0))
    for k in range(2, 40):  # the vehicle does not move: the reference stops a leash ahead
        sp = store.setpoint_at(k * 100_000, 0, 0.3, meas_pos=here)
    assert sp is not None and sp.pos == pytest.approx((5.0, 6.0 + LEASH_M, 7.0))
    # Beyond the horizon the reference stands still.
    sp = store.setpoint_at(10_000_000, 0, 0.3, meas_pos=here, horizon_us=1_000_000)
    assert sp is not None and sp.vel == (0.0, 0.0, 0.0)


def test_acceleration_only_follows_the_vehicle_with_feed_forward() -> None:
    store = SetpointStore()
    store.submit(0, **msg(IGNORE_POSITION | IGNORE_VELOCITY | IGNORE_YAW | IGNORE_YAW_RATE, afx=0.0, afy=0.0,
                          afz=-1.0))
    sp = store.setpoint_at(1000, 0, 0.0, meas_pos=(1.0, 2.0, 3.0), meas_vel=(0.1, 0.2, 0.3))
    assert sp is not None and sp.pos == (1.0, 2.0, 3.0) and sp.vel == pytest.approx((0.1, 0.2, 0.3))
    assert sp.acc == (0.0, 0.0, 1.0)


def test_yaw_rate_only_integrates_from_the_measured_yaw() -> None:
    store = SetpointStore()
    store.submit(0, **msg(IGNORE_VELOCITY | IGNORE_ACCELERATION | IGNORE_YAW, yaw_rate=-0.5))  # ENU +0.5 rad/s
    assert store.setpoint_at(0, 0, 9.0, meas_yaw=1.0).yaw_rad == 1.0  # type: ignore[union-attr]
    assert store.setpoint_at(1_000_000, 0, 9.0, meas_yaw=1.0).yaw_rad == pytest.approx(1.5)  # type: ignore[union-attr]


def test_geofence_refuses_targets_and_clamps_moving_references() -> None:
    fence = Fence((0.0, 0.0, 0.0), max_hor_m=10.0, max_ver_m=5.0)
    store = SetpointStore()
    assert "geofence" in (store.submit(0, fence=fence, **msg(POS, x=20.0, y=0.0, z=-1.0)) or "")
    assert "geofence" in (store.submit(0, fence=fence, **msg(POS, x=0.0, y=0.0, z=-6.0)) or "")
    assert store.submit(0, fence=fence, **msg(POS, x=5.0, y=5.0, z=-4.0)) is None
    assert store.latest is not None and store.latest.pos == (5.0, 5.0, 4.0) and store.refused == 2
    store.submit(0, fence=fence, **msg(IGNORE_POSITION | IGNORE_ACCELERATION, vx=0.0, vy=0.0, vz=-1.0))
    sp = None
    for k in range(100):
        sp = store.setpoint_at(k * 100_000, 0, 0.0, meas_pos=(0.0, 0.0, 4.9 + 0.01 * k), fence=fence)
    assert sp is not None and sp.pos[2] == pytest.approx(5.0)


def test_attitude_target() -> None:
    q = frames.quat_from_euler(0.1, -0.2, 0.5)
    a = attitude_from_target(type_mask=ATT_IGNORE_RATES, q=q, thrust=0.25, thrust_max_mps2=39.2,
                             tilt_max_rad=1.0, now_us=5)
    assert a.thrust_mps2 == pytest.approx(9.8) and a.received_us == 5
    assert a.att == pytest.approx(frames.euler_ned_to_enu((0.1, -0.2, 0.5)))
    kw: dict[str, Any] = {"thrust_max_mps2": 39.2, "tilt_max_rad": 1.0, "now_us": 0}
    for mask, qq, thrust, why in [
        (ATT_IGNORE_ATTITUDE, q, 0.5, "body-rate"), (ATT_IGNORE_THRUST, q, 0.5, "thrust"),
        (0, (math.nan, 0.0, 0.0, 0.0), 0.5, "non-finite"), (0, (2.0, 0.0, 0.0, 0.0), 0.5, "normalised"),
        (0, q, 1.5, "0..1"), (0, frames.quat_from_euler(1.2, 0.0, 0.0), 0.5, "tilt"),
    ]:
        with pytest.raises(SetpointError, match=why):
            attitude_from_target(type_mask=mask, q=qq, thrust=thrust, **kw)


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
    assert s.pos == (2.0, 1.0, 3.0) and all(math.isnan(v) for v in s.vel) and s.yaw is None


def test_store_keeps_the_last_good_sample_and_counts() -> None:
    store = SetpointStore()
    assert not store.has_setpoint and store.setpoint_at(0, 0, 0.0) is None
    assert not store.fresh(0, 0.0)
    assert store.submit(1_000_000, 10.0, **msg(POS_YAW)) is None
    good = store.latest
    reason = store.submit(1_100_000, 10.1, **msg(POS_YAW, x=math.nan))
    assert reason is not None and "non-finite" in reason
    assert repr(store.latest) == repr(good) and store.accepted == 1 and store.refused == 1
    sp = store.setpoint_at(2_000_000, 1_500_000, hold_yaw=0.0)
    assert sp is not None and sp.pos == (2.0, 1.0, 3.0) and sp.yaw_rad == pytest.approx(frames.yaw_ned_to_enu(0.25))
    store.clear()
    assert store.latest is None


def test_freshness_on_either_clock() -> None:
    store = SetpointStore()
    store.submit(1_000_000, 100.0, **msg(POS))
    assert store.age(1_500_000, 100.25) == pytest.approx((0.5, 0.25))
    assert store.fresh(1_500_000, 200.0)  # 0.5 s of simulated time
    assert not store.fresh(1_500_001, 200.0)
    assert store.fresh(60_000_000, 100.5)  # simulation far ahead, but the GCS sent it 0.5 s ago (wall)
    assert not store.fresh(60_000_000, 100.6)


def _helix_msg(t: float, stamp_ms: int) -> dict[str, Any]:
    """The paper's helix (ENU) at case time t as a SET_POSITION_TARGET_LOCAL_NED (NED)."""
    x, y, z = math.sin(3 * t), math.cos(3 * t), t
    vx, vy, vz = 3 * math.cos(3 * t), -3 * math.sin(3 * t), 1.0
    ax, ay = -9 * math.sin(3 * t), -9 * math.cos(3 * t)
    mask = IGNORE_YAW_RATE
    return msg(mask, time_boot_ms=stamp_ms, x=y, y=x, z=-z, vx=vy, vy=vx, vz=-vz, afx=ay, afy=ax, afz=0.0,
               yaw=math.pi / 2)


def test_samples_streamed_ahead_are_queued_and_interpolated() -> None:
    store = SetpointStore()
    t_arm = 1_000_000
    store.submit(t_arm, **_helix_msg(0.0, stamp_ms=1000))
    for k in range(1, 6):  # 100 ms ahead at 50 Hz, all arriving at the arm instant
        assert store.submit(t_arm, **_helix_msg(0.02 * k, stamp_ms=1000 + 20 * k)) is None
    worst = 0.0
    for j in range(0, 100, 2):  # every 2 ms over the queued span
        t = j * 1e-3
        sp = store.setpoint_at(t_arm + j * 1000, t_arm, 0.0)
        assert sp is not None
        exact = (math.sin(3 * t), math.cos(3 * t), t)
        worst = max(worst, max(abs(a - b) for a, b in zip(sp.pos, exact)))
        assert sp.vel == pytest.approx((3 * math.cos(3 * t), -3 * math.sin(3 * t), 1.0), abs=1e-4)
        assert sp.acc == pytest.approx((-9 * math.sin(3 * t), -9 * math.cos(3 * t), 0.0), abs=0.1)
    assert worst < 1e-6  # cubic Hermite between 20 ms samples; propagation alone errs by ~1e-4 m here
    assert store.fresh(t_arm + 400_000, 0.0)  # freshness counts arrivals, also of queued samples


def test_interpolation_reproduces_a_float32_helix_stream_at_every_level() -> None:
    """Ten seconds of the paper's helix streamed at 50 Hz in float32 (what SET_POSITION_TARGET_LOCAL_NED carries):
    at every 2 ms tick fc's reference is within the samples' own float32 rounding of the trajectory in position
    (4.5e-7 m at 10 m of climb) and within 3e-7 m/s and 3e-5 m/s^2 in velocity and acceleration. Linear
    interpolation of the acceleration errs by r w^4 h^2 / 8 = 4e-3 m/s^2 midway between samples."""
    f32 = struct.Struct("<f")

    def rounded(fields: dict[str, Any]) -> dict[str, Any]:
        return {k: f32.unpack(f32.pack(v))[0] if isinstance(v, float) else v for k, v in fields.items()}

    store = SetpointStore()
    t_arm = 1_000_000
    sent = 0
    worst = [0.0, 0.0, 0.0]
    for j in range(0, 10_000, 2):
        t = j * 1e-3
        while sent * 20 <= j + 2000:  # each sample 2 s ahead of the vehicle's clock, as Vehicle.fly streams
            assert store.submit(t_arm + j * 1000, **rounded(_helix_msg(sent * 20 * 1e-3, stamp_ms=1000 + 20 * sent))) \
                is None
            sent += 1
        sp = store.setpoint_at(t_arm + j * 1000, t_arm, 0.0)
        exact = ((math.sin(3 * t), math.cos(3 * t), t), (3 * math.cos(3 * t), -3 * math.sin(3 * t), 1.0),
                 (-9 * math.sin(3 * t), -9 * math.cos(3 * t), 0.0))
        for level, (got, want) in enumerate(zip((sp.pos, sp.vel, sp.acc), exact)):
            worst[level] = max(worst[level], max(abs(a - b) for a, b in zip(got, want)))
    assert worst[0] < 4.8e-7  # half a float32 step at 8..16 m
    assert worst[1] < 3e-7
    assert worst[2] < 3e-5


def test_a_sample_for_now_supersedes_queued_ones() -> None:
    store = SetpointStore()
    store.submit(0, **msg(POS, x=0.0, y=0.0, z=-1.0))
    store.submit(0, **msg(POS, time_boot_ms=500, x=5.0, y=0.0, z=-1.0))  # queued for t = 0.5 s
    assert store.setpoint_at(100_000, 0, 0.0).pos == pytest.approx((0.0, 0.0, 1.0))
    store.submit(200_000, **msg(POS, x=0.0, y=3.0, z=-1.0))  # unstamped: now, clears the queue
    assert store.setpoint_at(600_000, 0, 0.0).pos == pytest.approx((3.0, 0.0, 1.0))


def test_a_stamp_off_the_vehicle_clock_means_now() -> None:
    # MAVSDK stamps with the host's uptime (here 6720 s) while the vehicle's clock reads 3 s.
    now = 3_000_000
    assert sample(POS, now_us=now, time_boot_ms=6_720_035).stamp_us == now
    assert sample(POS, now_us=now, time_boot_ms=3_500).stamp_us == 3_500_000  # 0.5 s ahead: on our clock
    assert sample(POS, now_us=now, time_boot_ms=7_900).stamp_us == 7_900_000  # 4.9 s ahead: still on it
    assert sample(POS, now_us=now, time_boot_ms=8_100).stamp_us == now  # 5.1 s ahead: not our clock
    assert sample(POS, now_us=now, time_boot_ms=2_000).stamp_us == 2_000_000  # 1 s old: on our clock
