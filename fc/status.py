"""The vehicle at one moment: :class:`Status`, the core's one read interface, and :func:`snapshot`, which takes
it from the core (``Vehicle.status()``)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, NamedTuple

from fc.battery import OK as BATTERY_OK
from fc.commander import (
    LAND,
    LANDED,
    MAV_LANDED_STATE_IN_AIR,
    MAV_LANDED_STATE_LANDING,
    MAV_LANDED_STATE_ON_GROUND,
    MAV_LANDED_STATE_TAKEOFF,
    TAKEOFF,
    base_mode_of,
    mode_name,
    px4_custom_mode,
    system_status_of,
)
from fc.control.cascade import Setpoint
from fc.geo import GeoFrame
from fc.health import Sensors, gps_health, sys_status_sensors
from sitl_common import plantlink
from sitl_common.plantlink import PlantState

if TYPE_CHECKING:
    from fc.vehicle import Vehicle

_new_status = tuple.__new__  # Status from its fields in order (NamedTuple's keyword __new__ costs ~10x more)


class Status(NamedTuple):
    """The vehicle at one moment (ENU metres in fc's local frame): the one read interface of the core.

    Telemetry (``fc.mavlink.assembly``: every stream and REQUEST_MESSAGE), the onboard log's ``/fc/status``
    records (and the Foxglove ``/fc/status_log`` derived from them) and tests read it; it is taken once per
    telemetry tick where something is due (``Vehicle.status()``), never per exchange."""

    t_us: int
    armed: bool
    mode: tuple[int, int]
    mode_name: str
    failsafe: str | None
    landed_state: int
    t_arm_us: int | None
    pos_enu: tuple[float, float, float] | None
    setpoint: Setpoint
    controls: tuple[float, float, float, float]
    home_enu: tuple[float, float, float] | None
    battery_remaining: float
    battery_voltage_v: float
    disturbance_estimates: tuple[float, ...]
    task: str
    #: HEARTBEAT's fields (PX4's mode encoding, fc.commander; its custom_mode is derived from ``mode``).
    base_mode: int
    system_status: int
    #: The plant link is up and a state arrived (SYS_STATUS health).
    healthy: bool
    #: The plant state of ``t_us`` and its raw fields (odometry: NED position/velocity, quaternion, body rates).
    state: PlantState | None
    odo: Any
    #: The cascade's attitude reference (ENU ZYX Euler, rad) and thrust as a fraction of its maximum (0 disarmed).
    att_ref_rad: tuple[float, float, float]
    thrust: float
    battery_current_a: float
    battery_used_mah: float
    battery_level: int
    battery_cells: int
    #: The mission: MISSION_CURRENT's fields (seq, total, mission_state, mission_mode).
    mission: dict[str, int]
    #: The last HIL_GPS report (None: simlink sends none) and the local frame's geodetic origin.
    gps: plantlink.GpsReport | None
    geo: GeoFrame
    #: SYS_STATUS's sensor masks as PX4 sets them (fc.health); None in a snapshot taken without them
    #: (``Vehicle.status(sensors=False)``: the periodic work's, where no SYS_STATUS is due).
    sensors: Sensors | None
    #: CURRENT_MODE.intended_custom_mode: the mode the user last asked for (a failsafe's mode is not).
    intended_custom_mode: int

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT's custom_mode: ``mode`` in PX4's encoding."""
        return px4_custom_mode(*self.mode)


def landed_state(v: Vehicle) -> int:
    """EXTENDED_SYS_STATE.landed_state of the vehicle ``v``."""
    cmd = v.commander
    return _landed_state(cmd.armed, v.land.state, cmd.mode)


def _landed_state(armed: bool, land_state: int, mode: tuple[int, int]) -> int:
    if not armed or land_state == LANDED:
        return MAV_LANDED_STATE_ON_GROUND
    if mode == TAKEOFF:
        return MAV_LANDED_STATE_TAKEOFF
    if mode == LAND:
        return MAV_LANDED_STATE_LANDING
    return MAV_LANDED_STATE_IN_AIR


def snapshot(v: Vehicle, *, with_sensors: bool = True) -> Status:
    """The snapshot of ``v`` at the last state handled (built positionally: it is taken at every telemetry
    tick); ``with_sensors`` False leaves SYS_STATUS's masks out (``sensors`` None)."""
    cmd = v.commander
    st = v.st
    c = v.cascade
    b = v.battery
    armed = cmd.armed  # (the record's fields read once each)
    mode = main, sub = cmd.main_mode, cmd.sub_mode
    remaining, voltage_v, level = b.reading()
    return _new_status(Status, (
        v.t_now, armed, mode, mode_name(main, sub), cmd.failsafe, _landed_state(armed, v.land.state, mode), v.t_arm,
        st.pos if st is not None else None, v.sp, v.controls, v.home, remaining, voltage_v,
        c.disturbance_estimates, type(v.navigator.task).__name__,
        base_mode_of(armed), system_status_of(armed), v.plant_up and st is not None,
        st, v.odo, c.att_ref, c.thrust_mps2 / c.config.limits.thrust_max_mps2 if armed else 0.0,
        b.current_a, b.used_mah, level, int(v.params["BAT1_N_CELLS"]), v.missions.mission_current().fields,
        v.gps, v.geo, sensors(v) if with_sensors else None, cmd.intended_custom_mode,
    ))


def sensors(v: Vehicle) -> Sensors:
    """SYS_STATUS's sensor masks now (fc.health: PX4's rule over fc's components)."""
    seen = v.st is not None
    up = v.plant_up
    gps = v.gps
    gps_present, gps_ok = gps_health(state_seen=seen, plant_up=up, fix_type=None if gps is None else gps.fix_type,
                                     fix_age_us=0 if gps is None else v.t_now - gps.time_usec)
    return sys_status_sensors(state_seen=seen, plant_up=up, gps_present=gps_present, gps_ok=gps_ok,
                              battery_ok=v.battery.level <= BATTERY_OK,
                              can_arm=v.commander.prearm_refusal(v.readiness()) is None,
                              odometry_ok=not v.failsafe.odometry_lost)
