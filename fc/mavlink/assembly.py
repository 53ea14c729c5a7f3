"""Telemetry assembly: each stream's message from one :class:`fc.vehicle.Status` snapshot.

:func:`stream_frame` reads only the snapshot (mode, armed, landed state, setpoint, battery, mission, plant state,
geodetic frame) and encodes with the link's :class:`fc.mavlink.telemetry.Outbox`; the process shell
(``fc.app``) takes one snapshot per telemetry tick where any stream is due (``fc.mavlink.telemetry.Streams``)
and builds every due message of every link from it, and one per MAV_CMD_REQUEST_MESSAGE. The unit conversions
(ENU/NED) live in ``sitl_common.frames``.
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from typing import TYPE_CHECKING

from fc.mavlink import telemetry as tm
from fc.mavlink.telemetry import CAPABILITIES, time_boot_ms
from sitl_common import frames

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.vehicle import Status


def stream_frame(s: Status, link: GcsLink, msg_id: int, *, links: Sequence[GcsLink] = ()) -> bytes:
    """One telemetry message for ``link`` from the snapshot ``s`` (or b"" if there is nothing to send: no plant
    state yet, no home); ``links``: every GCS link (SYS_STATUS counts their malformed frames)."""
    ob = link.outbox
    st, odo = s.state, s.odo
    if st is not None:  # the two most frequent streams first
        if msg_id == tm.ATTITUDE:
            return ob.attitude(time_boot_ms(s.t_us), frames.euler_enu_to_ned(st.att),
                               (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
        if msg_id == tm.LOCAL_POSITION_NED:
            return ob.local_position_ned(time_boot_ms(s.t_us), (odo.x, odo.y, odo.z), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.HEARTBEAT:
        return ob.heartbeat(base_mode=s.base_mode, custom_mode=s.custom_mode, system_status=s.system_status)
    if msg_id == tm.AUTOPILOT_VERSION:
        return ob.autopilot_version(CAPABILITIES, link.system_id)
    t = s.t_us
    ms = time_boot_ms(t)
    if msg_id == tm.SYS_STATUS:
        healthy = s.healthy
        armed = s.armed
        return ob.sys_status(healthy=healthy, prearm_ok=healthy and not armed, armed=armed,
                             errors_comm=sum(x.malformed for x in links),
                             battery=(s.battery_voltage_v, s.battery_current_a, s.battery_remaining))
    if msg_id == tm.EXTENDED_SYS_STATE:
        return ob.extended_sys_state(s.landed_state)
    if msg_id == tm.MISSION_CURRENT:
        return ob.message("MISSION_CURRENT", s.mission)
    if msg_id == tm.BATTERY_STATUS:
        return ob.battery_status(voltage_v=s.battery_voltage_v, current_a=s.battery_current_a,
                                 used_mah=s.battery_used_mah, remaining=s.battery_remaining, n_cells=s.battery_cells,
                                 charge_state=s.battery_level)
    if msg_id == tm.GPS_GLOBAL_ORIGIN:
        return ob.gps_global_origin(t, s.geo.origin)
    if msg_id == tm.ESTIMATOR_STATUS:
        return ob.estimator_status(t, s.state is not None)
    if msg_id == tm.SYSTEM_TIME:
        return ob.system_time(int(time.time() * 1e6), ms)
    if msg_id == tm.HOME_POSITION:
        home = s.home_enu
        return b"" if home is None else ob.home_position(t, frames.enu_to_ned(home), s.geo.to_geodetic(home))
    if msg_id == tm.POSITION_TARGET_LOCAL_NED:
        sp = s.setpoint
        return ob.position_target_local_ned(ms, frames.enu_to_ned(sp.pos), frames.enu_to_ned(sp.vel),
                                            frames.enu_to_ned(sp.acc), frames.yaw_enu_to_ned(sp.yaw_rad),
                                            frames.yaw_rate_ned_to_enu(sp.yaw_rate_radps))
    if msg_id == tm.ATTITUDE_TARGET:
        roll, pitch, yaw = frames.euler_enu_to_ned(s.att_ref_rad)
        return ob.attitude_target(ms, frames.quat_from_euler(roll, pitch, yaw), s.thrust)
    if msg_id == tm.DEBUG_VECT:
        d = s.disturbance_estimates
        return (ob.debug_vect(tm.ESO_DXYZ, t, frames.enu_to_ned((d[0], d[1], d[2])))
                + ob.debug_vect(tm.ESO_DRPY, t, (d[3], -d[4], -d[5])))
    if st is None or odo is None:  # the messages below describe the plant state: none before the first
        return b""
    if msg_id == tm.ATTITUDE_QUATERNION:
        q = odo.q
        return ob.attitude_quaternion(ms, (q[0], q[1], q[2], q[3]), (odo.rollspeed, odo.pitchspeed, odo.yawspeed))
    if msg_id == tm.GLOBAL_POSITION_INT:
        home_z = s.home_enu[2] if s.home_enu is not None else 0.0
        return ob.global_position_int(ms, s.geo.to_geodetic(st.pos), st.pos[2] - home_z,
                                      (odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]))
    if msg_id == tm.GPS_RAW_INT:
        if s.gps is not None:  # simlink's receiver (HIL_GPS); without one, a fix made of the state
            return ob.gps_raw_int_report(t, s.gps)
        return ob.gps_raw_int(t, s.geo.to_geodetic(st.pos), (odo.vx, odo.vy, odo.vz))
    if msg_id == tm.VFR_HUD:
        return ob.vfr_hud((odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]), s.thrust,
                          s.geo.origin[2] + st.pos[2])
    return b""
