"""Telemetry assembly: each stream's message at simulated time ``t``, from the vehicle core's state.

:func:`stream_frame` reads what ``fc.vehicle.Vehicle`` exposes (commander, cascade, setpoint, home, battery,
mission server, geodetic frame, land detector) and encodes with the link's :class:`fc.mavlink.telemetry.Outbox`;
the process shell (``fc.app``) calls it for the streams that are due (``fc.mavlink.telemetry.Streams``) and for
MAV_CMD_REQUEST_MESSAGE. The unit conversions (ENU/NED) live in ``sitl_common.frames``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

from fc.mavlink import telemetry as tm
from fc.mavlink.telemetry import CAPABILITIES, time_boot_ms
from sitl_common import frames
from sitl_common.plantlink import PlantState

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.vehicle import Vehicle


def stream_frame(v: Vehicle, link: GcsLink, msg_id: int, t: int, st: PlantState, odo: Any, *,
                 links: Sequence[GcsLink] = ()) -> bytes:
    """One telemetry message for ``link`` at ``t`` (or b"" if there is nothing to send); ``links``: every GCS
    link (SYS_STATUS counts their malformed frames)."""
    ob = link.outbox
    ms = time_boot_ms(t)
    if msg_id == tm.ATTITUDE:
        return ob.attitude(ms, frames.euler_enu_to_ned(st.att), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
    if msg_id == tm.LOCAL_POSITION_NED:
        return ob.local_position_ned(ms, (odo.x, odo.y, odo.z), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.HEARTBEAT:
        cmd = v.commander
        return ob.heartbeat(base_mode=cmd.base_mode, custom_mode=cmd.custom_mode, system_status=cmd.system_status)
    if msg_id == tm.ATTITUDE_QUATERNION:
        q = odo.q
        return ob.attitude_quaternion(ms, (q[0], q[1], q[2], q[3]), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
    if msg_id == tm.DEBUG_VECT:
        d = v.cascade.disturbance_estimates
        return (ob.debug_vect(tm.ESO_DXYZ, t, frames.enu_to_ned((d[0], d[1], d[2])))
                + ob.debug_vect(tm.ESO_DRPY, t, (d[3], -d[4], -d[5])))
    if msg_id == tm.POSITION_TARGET_LOCAL_NED:
        sp = v.sp
        return ob.position_target_local_ned(ms, frames.enu_to_ned(sp.pos), frames.enu_to_ned(sp.vel),
                                            frames.enu_to_ned(sp.acc), frames.yaw_enu_to_ned(sp.yaw_rad),
                                            frames.yaw_rate_ned_to_enu(sp.yaw_rate_radps))
    if msg_id == tm.ATTITUDE_TARGET:
        c = v.cascade
        roll, pitch, yaw = frames.euler_enu_to_ned(c.att_ref)
        thrust = c.u_clip[0] / c.config.limits.thrust_max_mps2
        return ob.attitude_target(ms, frames.quat_from_euler(roll, pitch, yaw), thrust)
    if msg_id == tm.SYS_STATUS:
        healthy = v.plant_up and v.st is not None
        b = v.battery
        armed = v.commander.armed
        return ob.sys_status(healthy=healthy, prearm_ok=healthy and not armed, armed=armed,
                             errors_comm=sum(x.malformed for x in links),
                             battery=(b.voltage_v, b.current_a, b.remaining))
    if msg_id == tm.EXTENDED_SYS_STATE:
        return ob.extended_sys_state(v.landed_state())
    if msg_id == tm.HOME_POSITION:
        home = v.home
        return b"" if home is None else ob.home_position(t, frames.enu_to_ned(home), v.geo.to_geodetic(home))
    if msg_id == tm.GLOBAL_POSITION_INT:
        home_z = v.home[2] if v.home is not None else 0.0
        return ob.global_position_int(ms, v.geo.to_geodetic(st.pos), st.pos[2] - home_z,
                                      (odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]))
    if msg_id == tm.GPS_RAW_INT:
        if v.gps is not None:  # simlink's receiver (HIL_GPS); without one, a fix made of the state
            return ob.gps_raw_int_report(t, v.gps)
        return ob.gps_raw_int(t, v.geo.to_geodetic(st.pos), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.GPS_GLOBAL_ORIGIN:
        return ob.gps_global_origin(t, v.geo.origin)
    if msg_id == tm.VFR_HUD:
        c = v.cascade
        throttle = c.u_clip[0] / c.config.limits.thrust_max_mps2 if v.commander.armed else 0.0
        return ob.vfr_hud((odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]), throttle,
                          v.geo.origin[2] + st.pos[2])
    if msg_id == tm.BATTERY_STATUS:
        b = v.battery
        return ob.battery_status(voltage_v=b.voltage_v, current_a=b.current_a, used_mah=b.used_mah,
                                 remaining=b.remaining, n_cells=int(v.params["BAT1_N_CELLS"]), charge_state=b.level)
    if msg_id == tm.MISSION_CURRENT:
        m = v.missions.mission_current()
        return ob.message(m.name, m.fields)
    if msg_id == tm.ESTIMATOR_STATUS:
        return ob.estimator_status(t, v.st is not None)
    if msg_id == tm.SYSTEM_TIME:
        return ob.system_time(int(time.time() * 1e6), ms)
    if msg_id == tm.AUTOPILOT_VERSION:
        return ob.autopilot_version(CAPABILITIES, link.system_id)
    return b""
