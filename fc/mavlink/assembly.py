"""Telemetry assembly: each stream's message from one :class:`fc.vehicle.Status` snapshot.

:func:`stream_frame` reads only the snapshot (mode, armed, landed state, setpoint, battery, mission, plant state,
geodetic frame) and encodes with the link's :class:`fc.mavlink.telemetry.Outbox`; the process shell
(``fc.app``) takes one snapshot per telemetry tick where any stream is due (``fc.mavlink.telemetry.Streams``)
and builds every due message of every link from it, and one per MAV_CMD_REQUEST_MESSAGE. The unit conversions
(ENU/NED) live in ``sitl_common.frames``.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

from fc.battery import UNHEALTHY
from fc.health import GPS_TIMEOUT_US
from fc.mavlink import standard_modes
from fc.mavlink import telemetry as tm
from fc.mavlink.telemetry import CAPABILITIES, time_boot_ms
from sitl_common import frames

if TYPE_CHECKING:
    from fc.mavlink.gcs import GcsLink
    from fc.vehicle import Status


def stream_frame(s: Status, link: GcsLink, msg_id: int, *, links: Sequence[GcsLink] = ()) -> bytes:
    """One telemetry message for ``link`` from the snapshot ``s`` (or b"" if there is nothing to send: no plant
    state yet, no home, not a stream); ``links``: every GCS link (SYS_STATUS counts their malformed frames)."""
    build = _BUILDERS.get(msg_id)
    return b"" if build is None else build(s, link, links)


def stream_frames(s: Status, link: GcsLink, msg_ids: Sequence[int], *, links: Sequence[GcsLink] = (),
                  shared: dict[int, bytes] | None = None) -> bytes:
    """Every message of ``msg_ids`` for ``link`` (:func:`stream_frame`'s, in that order), as one datagram.
    ``shared``: a dict kept over the links of one due time: what an unsigned link built is re-sequenced for the
    next unsigned one (``Outbox.resequence``: the same payload with that link's sequence numbers and CRCs) instead
    of built again, but for the messages that read the clock or the link (:data:`PER_LINK`); None: each built."""
    ob = link.outbox
    if shared is None or ob.encoder.signer is not None:
        return b"".join([stream_frame(s, link, msg_id, links=links) for msg_id in msg_ids])
    out = []
    for msg_id in msg_ids:
        frame = shared.get(msg_id)
        if frame is not None:
            out.append(ob.resequence(frame))
            continue
        frame = stream_frame(s, link, msg_id, links=links)
        if msg_id not in PER_LINK:
            shared[msg_id] = frame
        out.append(frame)
    return b"".join(out)


# One builder per stream, looked up by message id (a dict lookup instead of a chain of comparisons).
def _attitude(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    st = s.state
    if st is None:
        return b""
    odo = s.odo
    return link.outbox.attitude(time_boot_ms(s.t_us), frames.euler_enu_to_ned(st.att),
                                (odo.rollspeed, odo.pitchspeed, odo.yawspeed))


def _local_position_ned(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    if s.state is None:
        return b""
    odo = s.odo
    return link.outbox.local_position_ned(time_boot_ms(s.t_us), (odo.x, odo.y, odo.z), (odo.vx, odo.vy, odo.vz))


def _heartbeat(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.heartbeat(base_mode=s.base_mode, custom_mode=s.custom_mode, system_status=s.system_status)


def _autopilot_version(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.autopilot_version(CAPABILITIES, link.system_id)


def _sys_status(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    assert s.sensors is not None, "SYS_STATUS from a snapshot taken without its sensor masks"
    battery = None if s.battery_level == UNHEALTHY else (s.battery_voltage_v, s.battery_current_a,
                                                          s.battery_remaining)  # disconnected: not reported
    return link.outbox.sys_status(s.sensors, errors_comm=sum(x.malformed for x in links), battery=battery)


def _extended_sys_state(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.extended_sys_state(s.landed_state)


def _mission_current(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.message("MISSION_CURRENT", s.mission)


def _battery_status(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.battery_status(voltage_v=s.battery_voltage_v, current_a=s.battery_current_a,
                                      used_mah=s.battery_used_mah, remaining=s.battery_remaining,
                                      n_cells=s.battery_cells, charge_state=s.battery_level)


def _gps_global_origin(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.gps_global_origin(s.t_us, s.geo.origin)


def _estimator_status(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.estimator_status(s.t_us, s.state is not None)


def _system_time(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return link.outbox.system_time(int(time.time() * 1e6), time_boot_ms(s.t_us))


def _home_position(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    home = s.home_enu
    return b"" if home is None else link.outbox.home_position(s.t_us, frames.enu_to_ned(home),
                                                              s.geo.to_geodetic(home))


def _position_target_local_ned(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    sp = s.setpoint
    return link.outbox.position_target_local_ned(time_boot_ms(s.t_us), frames.enu_to_ned(sp.pos),
                                                 frames.enu_to_ned(sp.vel), frames.enu_to_ned(sp.acc),
                                                 frames.yaw_enu_to_ned(sp.yaw_rad),
                                                 frames.yaw_rate_ned_to_enu(sp.yaw_rate_radps))


def _attitude_target(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    roll, pitch, yaw = frames.euler_enu_to_ned(s.att_ref_rad)
    return link.outbox.attitude_target(time_boot_ms(s.t_us), frames.quat_from_euler(roll, pitch, yaw), s.thrust)


def _debug_vect(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    d = s.disturbance_estimates
    ob = link.outbox
    t = s.t_us
    return (ob.debug_vect(tm.ESO_DXYZ, t, frames.enu_to_ned((d[0], d[1], d[2])))
            + ob.debug_vect(tm.ESO_DRPY, t, (d[3], -d[4], -d[5])))


# The messages below describe the plant state: none before the first.
def _attitude_quaternion(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    odo = s.odo
    if s.state is None or odo is None:
        return b""
    q = odo.q
    return link.outbox.attitude_quaternion(time_boot_ms(s.t_us), (q[0], q[1], q[2], q[3]),
                                           (odo.rollspeed, odo.pitchspeed, odo.yawspeed))


def _global_position_int(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    st, odo = s.state, s.odo
    if st is None or odo is None:
        return b""
    home_z = s.home_enu[2] if s.home_enu is not None else 0.0
    return link.outbox.global_position_int(time_boot_ms(s.t_us), s.geo.to_geodetic(st.pos), st.pos[2] - home_z,
                                           (odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]))


def _gps_raw_int(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    st, odo = s.state, s.odo
    if st is None or odo is None:
        return b""
    if s.gps is not None:  # simlink's receiver (HIL_GPS); without one, a fix made of the state
        if s.t_us - s.gps.time_usec > GPS_TIMEOUT_US:  # the receiver is silent: nothing new to report (PX4)
            return b""
        return link.outbox.gps_raw_int_report(s.t_us, s.gps)
    return link.outbox.gps_raw_int(s.t_us, s.geo.to_geodetic(st.pos), (odo.vx, odo.vy, odo.vz))


def _vfr_hud(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    st, odo = s.state, s.odo
    if st is None or odo is None:
        return b""
    return link.outbox.vfr_hud((odo.vx, odo.vy, odo.vz), frames.yaw_enu_to_ned(st.att[2]), s.thrust,
                               s.geo.origin[2] + st.pos[2])


def _altitude(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    st = s.state
    if st is None:
        return b""
    up = st.pos[2]
    home = s.home_enu
    return link.outbox.altitude(s.t_us, amsl_m=s.geo.origin[2] + up, local_m=up,
                                relative_m=up - home[2] if home is not None else math.nan)


def _current_mode(s: Status, link: GcsLink, links: Sequence[GcsLink]) -> bytes:
    return standard_modes.current_mode(link.outbox.encoder, s.mode, s.intended_custom_mode)


_BUILDERS: dict[int, Callable[[Status, GcsLink, Sequence[GcsLink]], bytes]] = {
    tm.ATTITUDE: _attitude, tm.LOCAL_POSITION_NED: _local_position_ned, tm.HEARTBEAT: _heartbeat,
    tm.AUTOPILOT_VERSION: _autopilot_version, tm.SYS_STATUS: _sys_status, tm.EXTENDED_SYS_STATE: _extended_sys_state,
    tm.MISSION_CURRENT: _mission_current, tm.BATTERY_STATUS: _battery_status,
    tm.GPS_GLOBAL_ORIGIN: _gps_global_origin, tm.ESTIMATOR_STATUS: _estimator_status, tm.SYSTEM_TIME: _system_time,
    tm.HOME_POSITION: _home_position, tm.POSITION_TARGET_LOCAL_NED: _position_target_local_ned,
    tm.ATTITUDE_TARGET: _attitude_target, tm.DEBUG_VECT: _debug_vect, tm.ATTITUDE_QUATERNION: _attitude_quaternion,
    tm.GLOBAL_POSITION_INT: _global_position_int, tm.GPS_RAW_INT: _gps_raw_int, tm.VFR_HUD: _vfr_hud,
    tm.ALTITUDE: _altitude, tm.CURRENT_MODE: _current_mode,
}
#: Streams whose frames are not the same for every link at one due time: SYSTEM_TIME reads the clock,
#: AUTOPILOT_VERSION the link's system id.
PER_LINK = frozenset((tm.SYSTEM_TIME, tm.AUTOPILOT_VERSION))
