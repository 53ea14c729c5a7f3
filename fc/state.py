"""fc's per-exchange state, named once: one record of the structured dtype :data:`STATE`.

The lockstep's end (the last state answered, the reply's length, the plant link's sequence number, the due time
of the periodic work, the link's liveness flags and counters), the vehicle core's tick results (time, arming
time, setpoint, the task's kind), the cascade's dividers, the land detector, the offboard setpoint store (its
samples in a ring) and the state datagram last taken all live in this record. The Python objects that own
them (``Vehicle``, ``Commander``, ``LandDetector``, ``SetpointStore``, the cascade's dividers, fc's plant side)
are typed views of it (:func:`field`); the compiled exchange (``fc.exchange.exchange``) reads and writes the
same memory. Numpy only.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

#: The setpoint store's ring: the latest sample and up to RING - 1 queued ones.
RING = 257

#: What the navigator's task is to the compiled exchange: GENERAL (Python computes the reference: a leg, a mission,
#: a task not entered yet, an attitude target), HOLD (the setpoint ``sp`` is held), OFFBOARD (the setpoint store's
#: position stream, ``hold_yaw`` where a sample gives no yaw).
TASK_GENERAL, TASK_HOLD, TASK_OFFBOARD = 0, 1, 2

#: A ring slot's flags.
SLOT_HAS_YAW = 1
SLOT_HAS_RATE = 2
SLOT_FULL = 4  # position, velocity and acceleration on every axis

STATE = np.dtype([
    # ---- the lockstep (fc's plant side) -------------------------------------------------------------------
    ("last_t", np.int64),  # the last state answered (us); -1: none yet
    ("reply_len", np.int64),  # its reply's length (the frame is the exchange arena's out region)
    ("seq", np.int64),  # the plant link's MAVLink sequence number
    ("system_id", np.int64),
    ("component_id", np.int64),
    ("log_channel", np.int64),  # the onboard log's /fc/tick channel; -1: no log
    ("due_us", np.int64),  # the periodic work (telemetry, checks, CASE_T0, status records) is due at this t
    ("plant_up", np.bool_),  # wall-clock liveness of the plant link
    ("wait_suspended", np.bool_),  # SIM_OF_WAIT: the script was silent too long, states are not held
    ("states", np.int64),  # new states taken (answered by the exchange's tick or by the core's)
    ("fast", np.int64),  # of them, ticked by the compiled exchange alone
    ("repeats", np.int64),  # repeated states answered from the cache
    ("stale", np.int64),  # older states ignored
    ("bad_state", np.int64),  # ODOMETRY that did not decode to a finite state (or a time beyond T_MAX_US)
    ("lone", np.bool_),  # the datagram is one ODOMETRY frame the parser found (its checks done)
    ("t_in", np.int64),  # the time of the state datagram read last
    # ---- the state taken last ----------------------------------------------------------------------------
    ("kept", np.bool_),  # the core's state is this record's (``meas``, ``odo``: made into objects when read)
    ("kept_t", np.int64),  # its time
    ("meas", np.float64, (12,)),  # its measurement (paper frame: pos, vel, att, euler rates)
    ("odo", np.float64, (13,)),  # its ODOMETRY fields: x, y, z, q (4), vx, vy, vz, roll/pitch/yaw speed (NED, FRD)
    ("odo_quality", np.int64),  # its ODOMETRY quality (-1: failed)
    # ---- the vehicle core --------------------------------------------------------------------------------
    ("t_now", np.int64),  # the simulated time of the state handled last
    ("t_arm", np.int64),  # the arm tick; -1: none
    ("armed", np.bool_),  # the armed flag of the last tick (what the reply said)
    ("ticked", np.bool_),  # the cascade ran at the last state
    ("cmd_armed", np.bool_),  # the commander is armed
    ("main_mode", np.int64),  # the commander's PX4 main mode (fc.commander.MainMode)
    ("pending", np.bool_),  # commander outcomes wait for the next state (the core's tick)
    ("task", np.int64),  # TASK_*
    ("descending", np.bool_),  # the land detector's hint (AUTO.LAND, a descending task)
    ("override", np.bool_),  # the cascade flies an attitude target: its thrust and tilt (U1, phi_d, theta_d)
    ("override_u", np.float64, (3,)),
    ("hover_mps2", np.float64),  # gravity: hover thrust
    ("sp", np.float64, (11,)),  # the setpoint flown at the last tick: pos, vel, acc, yaw, yaw rate
    ("of_wait", np.bool_),  # SIM_OF_WAIT = 1
    ("horizon_us", np.int64),  # COM_OF_LOSS_T (us): propagation stops this long after a sample's receipt
    ("hold_yaw", np.float64),  # OFFBOARD: the yaw held where no sample commands one
    # ---- the cascade's dividers (next due in case time, us; -1: at the next tick) -------------------------
    ("pos_next", np.int64), ("att_next", np.int64), ("obs_next", np.int64),
    ("pos_period", np.int64), ("att_period", np.int64), ("obs_period", np.int64),
    # ---- the land detector -------------------------------------------------------------------------------
    ("land_state", np.int64),
    ("land_since", np.int64),  # -1: none
    ("low_thrust", np.float64), ("max_vz", np.float64), ("max_vxy", np.float64), ("contact_s", np.float64),
    ("landed_s", np.float64),
    # ---- the offboard setpoint store ---------------------------------------------------------------------
    ("sp_head", np.int64),  # the ring slot of the latest sample
    ("sp_count", np.int64),  # 0: no sample; else the latest and sp_count - 1 queued after it
    ("sp_last_t", np.int64),  # the store's last setpoint time; -1: none
    ("newest_stamp", np.int64),  # the stamp of the last sample to arrive (0: none)
    ("attitude_active", np.bool_),  # a SET_ATTITUDE_TARGET came last
    ("ring_stamp", np.int64, (RING,)),
    ("ring_received", np.int64, (RING,)),
    ("ring_wall", np.float64, (RING,)),
    ("ring_flags", np.int64, (RING,)),
    ("ring", np.float64, (RING, 11)),  # pos, vel, acc (NaN: not used), yaw, yaw rate (0: none)
])


class Odometry(NamedTuple):
    """The ODOMETRY fields of the state taken last (the record's ``odo``): NED position and velocity (m, m/s),
    the quaternion (w, x, y, z), FRD body rates (rad/s), quality (-1: failed)."""

    time_usec: int
    x: float
    y: float
    z: float
    q: tuple[float, float, float, float]
    vx: float
    vy: float
    vz: float
    rollspeed: float
    pitchspeed: float
    yawspeed: float
    quality: int


def odometry(v: dict[str, np.ndarray]) -> Odometry:
    """The record's ODOMETRY fields (``odo``, ``odo_quality``, ``kept_t``; ``v`` its :func:`views`) as an
    :class:`Odometry`."""
    o = v["odo"][0].tolist()
    return Odometry(v["kept_t"].item(0), o[0], o[1], o[2], (o[3], o[4], o[5], o[6]), o[7], o[8], o[9], o[10], o[11],
                    o[12], v["odo_quality"].item(0))


def new_state(buffer: np.ndarray | None = None) -> np.ndarray:
    """A one-element array of :data:`STATE`, with the "none" values set: fresh, or a view of the first
    ``STATE.itemsize`` bytes of the zeroed uint8 array ``buffer`` (``fc.exchange.new_arena``)."""
    s = np.zeros(1, dtype=STATE) if buffer is None else buffer[:STATE.itemsize].view(STATE)
    for name in ("last_t", "t_arm", "log_channel", "pos_next", "att_next", "obs_next", "land_since", "sp_last_t"):
        s[name] = -1
    return s


def views(record: np.ndarray) -> dict[str, np.ndarray]:
    """Every field of ``record`` (a :func:`new_state` array) as an array view of its memory, by name (a view's
    element reads in ~0.2 us, a structured array's field in ~1.3 us)."""
    return {name: record[name] for name in record.dtype.names or ()}


def field(name: str, *, optional: bool = False) -> property:
    """A typed view of the record field ``name`` on an object whose ``views`` is :func:`views` of its record:
    reads give the Python value, writes go to the record. ``optional``: -1 reads as None and None writes -1."""

    if optional:
        def get(self: Any) -> Any:
            v = self.views[name].item(0)
            return None if v < 0 else v
    else:
        def get(self: Any) -> Any:
            return self.views[name].item(0)

    def set_(self: Any, value: Any) -> None:
        self.views[name][0] = -1 if value is None else value

    return property(get, set_)
