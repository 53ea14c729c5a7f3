"""SYS_STATUS's sensor bits as PX4 sets them (no I/O, no clock: the caller passes what it knows).

PX4 (``src/modules/mavlink/streams/SYS_STATUS.hpp``, fed by commander's HealthAndArmingChecks) reports each
health component it knows with one rule: *present* if a check declared it present, *healthy* unless a check
reported an error or a warning for it (so a component no check mentions is healthy and absent), *enabled* if
present or unhealthy ("required, but missing"). MAV_SYS_STATUS_PREARM_CHECK is set in *health* only, when the
vehicle could arm in its current mode. :func:`sys_status_sensors` applies that rule to fc's components.

What MAVSDK makes of it (``telemetry_impl.cpp``): ``is_global_position_ok`` is GPS present and healthy,
``is_local_position_ok`` that or OPTICAL_FLOW or VISION_POSITION present and healthy, ``is_armable`` the
PREARM_CHECK health bit (``is_home_position_ok`` is any HOME_POSITION received).
"""

from __future__ import annotations

from typing import NamedTuple

# MAV_SYS_STATUS_SENSOR bits.
GYRO = 0x1
ACCEL = 0x2
MAG = 0x4
ABSOLUTE_PRESSURE = 0x8
DIFFERENTIAL_PRESSURE = 0x10
GPS = 0x20
VISION_POSITION = 0x80
ATTITUDE_STABILIZATION = 0x800
XY_POSITION_CONTROL = 0x4000
MOTOR_OUTPUTS = 0x8000
RC_RECEIVER = 0x10000
AHRS = 0x200000
LOGGING = 0x1000000
BATTERY = 0x2000000
PREARM_CHECK = 0x10000000
# MAV_SYS_STATUS_SENSOR_EXTENDED bits.
RECOVERY_SYSTEM = 0x1

#: A GPS fix older than this (simulated time) is no fix (PX4's sensor checks time a source out after 1 s).
GPS_TIMEOUT_US = 1_000_000
#: Odometry flagged lost (ODOMETRY quality -1: "odometry has failed") this long (simulated time) is lost, as a
#: silent sensor.
ODOMETRY_LOST = -1
ODOMETRY_TIMEOUT_US = 1_000_000
#: GPS_FIX_TYPE_3D_FIX: the least fix PX4's EKF2 fuses (EKF2_GPS_CHECK's fix check).
GPS_FIX_3D = 3


class Sensors(NamedTuple):
    """SYS_STATUS's six sensor masks."""

    present: int
    enabled: int
    health: int
    present_extended: int = 0
    enabled_extended: int = 0
    health_extended: int = 0


def _component(masks: list[int], bits: int, *, present: bool, error: bool) -> None:
    """PX4's ``fillOutComponent``: ``masks`` = [present, enabled, health], updated in place."""
    if present:
        masks[0] |= bits
    if not error:
        masks[2] |= bits
    if present or error:
        masks[1] |= bits


def sys_status_sensors(*, state_seen: bool, plant_up: bool, gps_present: bool, gps_ok: bool, battery_ok: bool,
                       can_arm: bool, odometry_ok: bool = True) -> Sensors:
    """The masks for fc's components (:func:`_masks`, computed once per combination of its seven flags: the
    telemetry's snapshot asks at every due time)."""
    key = (state_seen, plant_up, gps_present, gps_ok, battery_ok, can_arm, odometry_ok)
    masks = _MASKS.get(key)
    if masks is None:
        masks = _MASKS[key] = _masks(*key)
    return masks


def _masks(state_seen: bool, plant_up: bool, gps_present: bool, gps_ok: bool, battery_ok: bool, can_arm: bool,
           odometry_ok: bool) -> Sensors:
    """The masks for fc's components.

    ``state_seen``: a plant state ever arrived (HIL_SENSOR's IMU, magnetometer and barometer and the ODOMETRY fc
    flies on are present from then); ``plant_up``: one arrived within the plant link's timeout (else those
    sources are in error, as PX4's sensor checks declare a sensor silent for 1 s); ``gps_present``: a global
    position source is in use (PX4: EKF2 fuses GPS), ``gps_ok``: it has a current 3D fix; ``battery_ok``: above
    the low level (PX4's battery check warns below it); ``can_arm``: the pre-arm checks pass in the current mode;
    ``odometry_ok``: the odometry has not been flagged lost for :data:`ODOMETRY_TIMEOUT_US` (else it and the local
    position estimate it is are in error).
    """
    masks = [0, 0, 0]
    # Before the first state and while the link is down every plant-fed source is missing: an error.
    error = not (state_seen and plant_up)
    _component(masks, BATTERY, present=True, error=not battery_ok)
    # No ESC telemetry, RC, logger check or airspeed sensor: PX4 then reports them absent and healthy.
    _component(masks, MOTOR_OUTPUTS, present=False, error=False)
    for bits in (ACCEL, GYRO, MAG):
        _component(masks, bits, present=state_seen, error=error)
    _component(masks, GPS, present=gps_present, error=gps_present and not gps_ok)
    _component(masks, RC_RECEIVER, present=False, error=False)
    for bits in (ATTITUDE_STABILIZATION, AHRS):  # the attitude estimate
        _component(masks, bits, present=state_seen, error=error)
    _component(masks, XY_POSITION_CONTROL, present=state_seen, error=error or not odometry_ok)  # local position
    _component(masks, LOGGING, present=False, error=False)
    _component(masks, ABSOLUTE_PRESSURE, present=state_seen, error=error)
    _component(masks, DIFFERENTIAL_PRESSURE, present=False, error=False)
    # The odometry fc flies on (an external vision/odometry position to PX4; PX4 itself reports no such bit, so
    # MAVSDK's local position health would rest on GPS alone).
    _component(masks, VISION_POSITION, present=state_seen, error=error or not odometry_ok)
    if can_arm:
        masks[2] |= PREARM_CHECK
    ext = [0, 0, 0]
    _component(ext, RECOVERY_SYSTEM, present=False, error=False)
    return Sensors(masks[0], masks[1], masks[2], ext[0], ext[1], ext[2])


#: :func:`_masks` by its arguments (at most 2**7 entries).
_MASKS: dict[tuple[bool, ...], Sensors] = {}


def gps_health(*, state_seen: bool, plant_up: bool, fix_type: int | None, fix_age_us: int) -> tuple[bool, bool]:
    """(present, ok) of the global position source. ``fix_type`` None: simlink has no receiver, and fc's global
    position is the odometry placed from the geodetic home (present and ok with the plant state); else the
    receiver's last fix, ok while 3D or better and at most :data:`GPS_TIMEOUT_US` old."""
    if fix_type is None:
        return state_seen, state_seen and plant_up
    return True, plant_up and fix_valid(fix_type=fix_type, fix_age_us=fix_age_us)


def fix_valid(*, fix_type: int, fix_age_us: int) -> bool:
    """The receiver's fix is a global position: 3D or better and at most :data:`GPS_TIMEOUT_US` old (simulated
    time, so a stalled plant link, which stops simulated time too, does not age it)."""
    return fix_type >= GPS_FIX_3D and fix_age_us <= GPS_TIMEOUT_US
