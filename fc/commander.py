"""The commander: armed state, flight mode, failsafes and the land detector, PX4 conventions. Pure state
machines (no I/O, no clock: every time is passed in).

Modes use PX4's ``custom_mode`` encoding, ``main_mode << 16 | sub_mode << 24``. What flies:

- ``AUTO.LOITER`` (the boot mode) and ``POSCTL``: hold the position and yaw the vehicle had when it armed or
  when the mode was entered (the flight-controller process captures the hold point at its next tick);
- ``AUTO.TAKEOFF`` (DO_SET_MODE or NAV_TAKEOFF): climb straight up to the takeoff altitude (NAV_TAKEOFF param7,
  an altitude AMSL as PX4's, or ``MIS_TAKEOFF_ALT`` above home), then
  ``AUTO.LOITER``;
- ``AUTO.LAND`` (DO_SET_MODE or NAV_LAND): descend at ``MPC_LAND_SPEED`` until the land detector disarms;
- ``OFFBOARD``: follow SET_POSITION_TARGET_LOCAL_NED / SET_ATTITUDE_TARGET; entering it needs a setpoint
  stream (one within the last 0.5 s, i.e. faster than 2 Hz; the caller judges freshness); arming in it needs a
  stored setpoint.

Every other mode is refused. Each call returns an :class:`Outcome`: the ``MAV_RESULT`` to acknowledge with, a
STATUSTEXT to send (refusals and notices) and whether the armed state or the mode changed (the process then
sends a HEARTBEAT at once and logs an event).

Failsafes (:meth:`Commander.trigger_failsafe`), as PX4's failsafe framework: the vehicle first holds
(``AUTO.LOITER``) for ``COM_FAIL_ACT_T``, then takes the action (keep holding, POSCTL, land or disarm); if
the cause clears while it is still holding it goes back to the mode it was in; a mode change by the user or
disarming ends it.
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

import numpy as np

from fc.mission import TARGET_ALT_LIMIT_M
from fc.state import field, new_state, views

# MAV_RESULT
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

# MAV_CMD
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_MISSION_START = 300
MAV_CMD_COMPONENT_ARM_DISARM = 400
MAV_CMD_SET_MESSAGE_INTERVAL = 511
MAV_CMD_REQUEST_MESSAGE = 512
MAV_CMD_REQUEST_PROTOCOL_VERSION = 519
MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520

# MAV_MODE_FLAG
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = 1
MAV_MODE_FLAG_SAFETY_ARMED = 128

# MAV_STATE
MAV_STATE_STANDBY = 3
MAV_STATE_ACTIVE = 4

# MAV_SEVERITY
MAV_SEVERITY_CRITICAL = 2
MAV_SEVERITY_WARNING = 4
MAV_SEVERITY_INFO = 6

#: COMPONENT_ARM_DISARM param2 that forces arming (skips the checks) or disarming.
FORCE_MAGIC = 21196


class MainMode(IntEnum):
    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoSubMode(IntEnum):
    READY = 1
    TAKEOFF = 2
    LOITER = 3
    MISSION = 4
    RTL = 5
    LAND = 6


#: (main, sub) of the modes this controller flies. POSCTL and OFFBOARD have sub mode 0.
SUPPORTED_MODES: frozenset[tuple[int, int]] = frozenset(
    {(MainMode.AUTO, AutoSubMode.LOITER), (MainMode.POSCTL, 0), (MainMode.OFFBOARD, 0),
     (MainMode.AUTO, AutoSubMode.TAKEOFF), (MainMode.AUTO, AutoSubMode.LAND),
     (MainMode.AUTO, AutoSubMode.MISSION), (MainMode.AUTO, AutoSubMode.RTL)}
)
BOOT_MODE: tuple[int, int] = (MainMode.AUTO, AutoSubMode.LOITER)
LOITER: tuple[int, int] = (MainMode.AUTO, AutoSubMode.LOITER)
TAKEOFF: tuple[int, int] = (MainMode.AUTO, AutoSubMode.TAKEOFF)
LAND: tuple[int, int] = (MainMode.AUTO, AutoSubMode.LAND)
OFFBOARD: tuple[int, int] = (MainMode.OFFBOARD, 0)
MISSION: tuple[int, int] = (MainMode.AUTO, AutoSubMode.MISSION)
RTL: tuple[int, int] = (MainMode.AUTO, AutoSubMode.RTL)
#: PX4's orbit (PX4_CUSTOM_MAIN_MODE_POSCTL, PX4_CUSTOM_SUB_MODE_POSCTL_ORBIT): entered by MAV_CMD_DO_ORBIT only.
ORBIT: tuple[int, int] = (MainMode.POSCTL, 1)

# Failsafe actions (after the hold of COM_FAIL_ACT_T): keep holding (AUTO.LOITER), POSCTL (PX4's Position mode;
# with no RC sticks it holds the position too), AUTO.LAND, disarm (motors off where the vehicle is).
ACTION_HOLD = "hold"
ACTION_POSITION = "position"
ACTION_LAND = "land"
ACTION_RTL = "rtl"
ACTION_DISARM = "disarm"
POSCTL: tuple[int, int] = (MainMode.POSCTL, 0)
#: The modes PX4 runs only with a global position (its mode requirements): AUTO.MISSION, AUTO.LOITER, AUTO.RTL,
#: AUTO.TAKEOFF (its altitude is AMSL) and the orbit.
GLOBAL_POSITION_MODES = (MISSION, LOITER, RTL, TAKEOFF, ORBIT)
#: The modes PX4 runs only with a local position: every mode fc flies but AUTO.LAND, which on its loss is PX4's
#: Descend (shown as AUTO.LAND too, PX4's px4_custom_mode.h).
LOCAL_POSITION_MODES = (*GLOBAL_POSITION_MODES, POSCTL, OFFBOARD)
_THEN = {ACTION_HOLD: "holding", ACTION_POSITION: "then Position mode", ACTION_LAND: "then land",
         ACTION_DISARM: "then disarm", ACTION_RTL: "then return"}

# MAV_LANDED_STATE
MAV_LANDED_STATE_ON_GROUND = 1
MAV_LANDED_STATE_IN_AIR = 2
MAV_LANDED_STATE_TAKEOFF = 3
MAV_LANDED_STATE_LANDING = 4


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's ``custom_mode``: ``main_mode << 16 | sub_mode << 24``."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``custom_mode`` -> (main_mode, sub_mode)."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(main_mode: int, sub_mode: int = 0) -> str:
    """A readable name, e.g. ``AUTO.LOITER``, ``OFFBOARD``, ``MODE(9.0)`` for unknown values (:func:`_name`, once
    per mode: the telemetry's snapshot asks at every due time)."""
    key = (main_mode, sub_mode)
    name = _MODE_NAMES.get(key)
    if name is None:
        name = _name(main_mode, sub_mode)
        if len(_MODE_NAMES) < MODE_NAMES_KEPT:
            _MODE_NAMES[key] = name
    return name


#: :func:`mode_name` by (main, sub) mode, at most MODE_NAMES_KEPT of them (a peer may ask for any number of modes).
_MODE_NAMES: dict[tuple[int, int], str] = {}
MODE_NAMES_KEPT = 64


def _name(main_mode: int, sub_mode: int) -> str:
    try:
        main = MainMode(main_mode).name
    except ValueError:
        return f"MODE({main_mode}.{sub_mode})"
    if main_mode == MainMode.AUTO:
        try:
            return f"{main}.{AutoSubMode(sub_mode).name}"
        except ValueError:
            return f"{main}.{sub_mode}"
    if (main_mode, sub_mode) == ORBIT:
        return "POSCTL.ORBIT"
    return main if sub_mode == 0 else f"{main}.{sub_mode}"


def base_mode_of(armed: bool) -> int:
    """HEARTBEAT.base_mode of a vehicle armed or not (custom mode always enabled)."""
    return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)


def system_status_of(armed: bool) -> int:
    """HEARTBEAT.system_status of a vehicle armed or not."""
    return MAV_STATE_ACTIVE if armed else MAV_STATE_STANDBY


class Readiness(NamedTuple):
    """What the commander is told of the world when it decides (judged by the caller, with its clocks)."""

    plant_ok: bool = True  # a plant state arrived recently
    setpoint_fresh: bool = False  # an offboard setpoint arrived within the last 0.5 s
    has_setpoint: bool = False  # an offboard setpoint is stored
    state_valid: bool = True  # the latest state estimate is finite (a valid position and attitude)
    has_mission: bool = False  # a mission is stored (AUTO.MISSION needs one)
    local_position_valid: bool = True  # the odometry fc flies on is not lost (``FailsafeMonitor.odometry_lost``)
    global_position_valid: bool = True  # the GPS fix is not lost (``FailsafeMonitor.global_lost``)


class Outcome(NamedTuple):
    """The answer to one request."""

    result: int
    text: str | None = None  # STATUSTEXT to send (refusal or notice)
    changed: bool = False  # armed state or mode changed
    severity: int = MAV_SEVERITY_WARNING


def _as_int(value: float) -> int | None:
    """A float command parameter as an integer (rounded), ``None`` if it is not a finite number."""
    if not isinstance(value, (int, float)) or not math.isfinite(value) or abs(value) > 2**31:
        return None
    return round(value)


class Commander:
    """Armed state and mode. ``command`` dispatches COMMAND_LONG / COMMAND_INT; the rest are the operations.
    ``record``: the record (``fc.state``) whose ``cmd_armed`` and ``main_mode`` are the armed state and the main
    mode (a fresh one if None)."""

    armed = field("cmd_armed")
    main_mode = field("main_mode")  # (the compiled exchange reads it: SIM_OF_WAIT holds OFFBOARD's states)

    def __init__(self, mode: tuple[int, int] = BOOT_MODE, *, record: np.ndarray | None = None) -> None:
        self.record = record if record is not None else new_state()
        self.views = views(self.record)
        self.armed = False
        self.main_mode, self.sub_mode = int(mode[0]), int(mode[1])
        #: NAV_TAKEOFF param7 of the latest takeoff command (altitude AMSL, m), None: MIS_TAKEOFF_ALT above home.
        self.takeoff_altitude: float | None = None
        # The failsafe in force: its cause, action, start (simulated us), whether it is still in its hold
        # phase, and the mode to go back to if the cause clears while holding.
        self.failsafe: str | None = None
        self.failsafe_action = ACTION_HOLD
        self.failsafe_since_us = 0
        self.failsafe_holding = False
        self._user_mode: tuple[int, int] = BOOT_MODE

    # ---- views ---------------------------------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main_mode, self.sub_mode)

    @property
    def intended_custom_mode(self) -> int:
        """The mode the user last asked for (CURRENT_MODE.intended_custom_mode): the one a failsafe left."""
        mode = self._user_mode if self.failsafe is not None else self.mode
        return px4_custom_mode(*mode)

    @property
    def base_mode(self) -> int:
        return base_mode_of(self.armed)

    @property
    def system_status(self) -> int:
        return system_status_of(self.armed)

    @property
    def offboard(self) -> bool:
        return self.main_mode == MainMode.OFFBOARD

    @property
    def mode(self) -> tuple[int, int]:
        return (self.main_mode, self.sub_mode)

    @property
    def mode_name(self) -> str:
        return mode_name(self.main_mode, self.sub_mode)

    # ---- operations ----------------------------------------------------------------------------------------
    def arm(self, ready: Readiness, *, force: bool = False) -> Outcome:
        if self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        if not force:  # pre-arm checks (a copy of an accepted arm command is accepted again, as PX4 does)
            refusal = self.prearm_refusal(ready)
            if refusal is not None:
                return refusal
        self.armed = True
        self._end_failsafe()
        return Outcome(MAV_RESULT_ACCEPTED, f"Armed ({self.mode_name})", True, MAV_SEVERITY_INFO)

    def prearm_refusal(self, ready: Readiness) -> Outcome | None:
        """The pre-arm checks in the current mode: the refusal of the first that fails, None if all pass (also
        SYS_STATUS's PREARM_CHECK health bit, as PX4's ``can_arm_mode_flags`` for the current mode)."""
        if not ready.plant_ok:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: no plant state")
        if not ready.state_valid:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: state estimate not valid")
        # PX4's mode requirements (commander HealthAndArmingChecks/checks/modeCheck.cpp, its words)
        if not ready.local_position_valid and self.mode in LOCAL_POSITION_MODES:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: No valid local position estimate")
        if not ready.global_position_valid and self.mode in GLOBAL_POSITION_MODES:
            return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Arming denied: No valid global position estimate")
        if self.offboard and not ready.has_setpoint:
            return Outcome(MAV_RESULT_DENIED, "Arming denied: OFFBOARD without a setpoint")
        if self.mode == LAND:
            return Outcome(MAV_RESULT_DENIED, "Arming denied: in AUTO.LAND")
        return None

    def disarm(self, *, reason: str = "") -> Outcome:
        if not self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        self.armed = False
        self._end_failsafe()
        if self.mode in (LAND, TAKEOFF, RTL, ORBIT):  # PX4: a landed (or aborted) auto flight ends in the hold mode
            self.main_mode, self.sub_mode = LOITER
        text = f"Disarmed: {reason}" if reason else "Disarmed"
        return Outcome(MAV_RESULT_ACCEPTED, text, True, MAV_SEVERITY_INFO)

    def set_mode(self, base_mode: int, main_mode: int, sub_mode: int, ready: Readiness) -> Outcome:
        """DO_SET_MODE / SET_MODE: ``base_mode`` must carry CUSTOM_MODE_ENABLED; (main, sub) PX4's modes."""
        if not base_mode & MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return Outcome(MAV_RESULT_UNSUPPORTED, "Mode change without CUSTOM_MODE_ENABLED not supported")
        name = mode_name(main_mode, sub_mode)
        if (main_mode, sub_mode) not in SUPPORTED_MODES:
            return Outcome(MAV_RESULT_DENIED, f"Mode {name} not supported")
        if (main_mode, sub_mode) == (self.main_mode, self.sub_mode):
            return Outcome(MAV_RESULT_ACCEPTED)
        if (main_mode, sub_mode) == MISSION and not ready.has_mission:
            return Outcome(MAV_RESULT_DENIED, "Mode AUTO.MISSION denied: no mission")
        if (main_mode, sub_mode) == RTL and not self.armed:
            return Outcome(MAV_RESULT_DENIED, "Mode AUTO.RTL denied: not armed")
        if main_mode == MainMode.OFFBOARD and not ready.setpoint_fresh:
            return Outcome(MAV_RESULT_DENIED, "OFFBOARD denied: no setpoint stream (> 2 Hz)")
        return self._switch((main_mode, sub_mode), f"Mode {name}")

    def _switch(self, mode: tuple[int, int], text: str) -> Outcome:
        """A mode change asked for by a user: it ends a failsafe."""
        self._end_failsafe()
        self.main_mode, self.sub_mode = int(mode[0]), int(mode[1])
        return Outcome(MAV_RESULT_ACCEPTED, text, True, MAV_SEVERITY_INFO)

    def takeoff(self, altitude: float | None) -> Outcome:
        """NAV_TAKEOFF: AUTO.TAKEOFF to ``altitude`` (local, m; None: MIS_TAKEOFF_ALT above home)."""
        if altitude is not None and not math.isfinite(altitude):
            altitude = None
        self.takeoff_altitude = altitude
        if self.mode == TAKEOFF:
            return Outcome(MAV_RESULT_ACCEPTED, "Takeoff", True, MAV_SEVERITY_INFO)  # a new altitude
        return self._switch(TAKEOFF, "Takeoff")

    def orbit(self) -> Outcome:
        """MAV_CMD_DO_ORBIT (checked by the caller, which holds its parameters): the orbit mode; a new orbit while
        orbiting changes nothing here (the caller makes its task anew)."""
        if not self.armed:
            return Outcome(MAV_RESULT_DENIED, "Orbit denied: not armed")
        if self.mode == ORBIT:
            return Outcome(MAV_RESULT_ACCEPTED)
        return self._switch(ORBIT, "Orbit")

    def land(self) -> Outcome:
        """NAV_LAND: AUTO.LAND where the vehicle is (the position parameters are not used)."""
        if self.mode == LAND:
            return Outcome(MAV_RESULT_ACCEPTED)
        return self._switch(LAND, "Landing")

    def takeoff_complete(self) -> Outcome:
        """The takeoff altitude is reached: AUTO.LOITER there."""
        if self.mode != TAKEOFF:
            return Outcome(MAV_RESULT_ACCEPTED)
        self.main_mode, self.sub_mode = LOITER
        return Outcome(MAV_RESULT_ACCEPTED, "Takeoff complete: AUTO.LOITER", True, MAV_SEVERITY_INFO)

    # ---- failsafes -----------------------------------------------------------------------------------------
    def trigger_failsafe(self, cause: str, action: str, t_us: int) -> Outcome:
        """``cause`` (e.g. "offboard setpoints lost") happened at ``t_us``: hold now, ``action`` later. The text
        is "Failsafe: <cause>, <then>": PX4's STATUSTEXT is "Failsafe activated" (failsafe/framework.cpp
        ``notifyUser``, mavlink_log_critical), the cause and action only in its events, which fc does not speak;
        fc's names both within STATUSTEXT's 50 characters.

        A failsafe already in force keeps its start and its mode to go back to; a landing is never turned back
        into a hold."""
        if not self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        if self.failsafe is None:
            self._user_mode = self.mode
            self.failsafe_since_us = t_us
            self.failsafe_holding = self.mode != LAND
            self.failsafe_action = action
        elif action == ACTION_LAND:
            self.failsafe_action = ACTION_LAND
        self.failsafe = cause
        then = _THEN[self.failsafe_action]
        if self.mode in (LOITER, LAND):
            return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe: {cause}, {then}", False, MAV_SEVERITY_CRITICAL)
        self.main_mode, self.sub_mode = LOITER
        return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe: {cause}, {then}", True, MAV_SEVERITY_CRITICAL)

    def failsafe_step(self, t_us: int, hold_us: int) -> Outcome | None:
        """After ``hold_us`` of holding, take the failsafe's action; ``None`` when nothing changes."""
        if self.failsafe is None or not self.failsafe_holding or t_us - self.failsafe_since_us < hold_us:
            return None
        self.failsafe_holding = False
        if self.failsafe_action == ACTION_RTL and self.mode not in (LAND, RTL):
            self.main_mode, self.sub_mode = RTL
            return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe: {self.failsafe}: returning", True,
                           MAV_SEVERITY_CRITICAL)
        action = self.failsafe_action
        if action == ACTION_DISARM:
            out = self.disarm(reason=f"failsafe: {self.failsafe}")
            return out._replace(severity=MAV_SEVERITY_CRITICAL)
        if action == ACTION_POSITION and self.mode != LAND:
            self.main_mode, self.sub_mode = POSCTL
            return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe: {self.failsafe}: Position mode", True,
                           MAV_SEVERITY_CRITICAL)
        if action != ACTION_LAND or self.mode == LAND:
            return None
        self.main_mode, self.sub_mode = LAND
        return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe: {self.failsafe}: landing", True, MAV_SEVERITY_CRITICAL)

    def clear_failsafe(self, cause: str, *, resume: bool = True) -> Outcome | None:
        """The cause is gone: while still holding, back to the mode the vehicle was in (if ``resume``)."""
        if self.failsafe != cause:
            return None
        if not self.failsafe_holding:
            return None  # already acting (landing): stays until the user changes mode or the vehicle disarms
        mode = self._user_mode
        self._end_failsafe()
        if not resume or mode == self.mode:
            return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe cleared: {cause} back", False, MAV_SEVERITY_INFO)
        self.main_mode, self.sub_mode = mode
        return Outcome(MAV_RESULT_ACCEPTED, f"Failsafe cleared: {cause} back, {self.mode_name}", True,
                       MAV_SEVERITY_INFO)

    def _end_failsafe(self) -> None:
        self.failsafe = None
        self.failsafe_holding = False

    def command(self, command: int, params: tuple[float, ...], ready: Readiness) -> Outcome:
        """One COMMAND_LONG / COMMAND_INT (``params`` = param1..param4 at least); always one result."""
        p = (*params, 0.0, 0.0, 0.0, 0.0)
        if command == MAV_CMD_COMPONENT_ARM_DISARM:
            action, force = _as_int(p[0]), _as_int(p[1]) == FORCE_MAGIC
            if action == 1:
                return self.arm(ready, force=force)
            if action == 0:
                return self.disarm(reason="forced" if force else "")
            return Outcome(MAV_RESULT_DENIED, f"ARM_DISARM: param1 {p[0]!r} is neither 0 nor 1")
        if command == MAV_CMD_DO_SET_MODE:
            base, main, sub = _as_int(p[0]), _as_int(p[1]), _as_int(p[2])
            if base is None or main is None or sub is None:
                return Outcome(MAV_RESULT_DENIED, "DO_SET_MODE: parameters are not numbers")
            return self.set_mode(base, main, sub, ready)
        if command == MAV_CMD_NAV_TAKEOFF:
            if not ready.plant_ok:
                return Outcome(MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: no plant state")
            alt = p[6] if len(p) > 6 and isinstance(p[6], float) else None
            if alt is not None and math.isfinite(alt) and abs(alt) > TARGET_ALT_LIMIT_M:
                return Outcome(MAV_RESULT_DENIED, f"Takeoff denied: altitude beyond "
                                                  f"+-{TARGET_ALT_LIMIT_M / 1e3:.0f} km")
            return self.takeoff(alt)
        if command == MAV_CMD_NAV_LAND:
            if not self.armed:
                return Outcome(MAV_RESULT_DENIED, "Land denied: not armed")
            return self.land()
        if command == MAV_CMD_NAV_RETURN_TO_LAUNCH:
            if not self.armed:
                return Outcome(MAV_RESULT_DENIED, "Return denied: not armed")
            return Outcome(MAV_RESULT_ACCEPTED) if self.mode == RTL else self._switch(RTL, "Returning to launch")
        if command == MAV_CMD_MISSION_START:
            if not ready.has_mission:
                return Outcome(MAV_RESULT_DENIED, "Mission start denied: no mission")
            return Outcome(MAV_RESULT_ACCEPTED) if self.mode == MISSION else self._switch(MISSION, "Mission start")
        return Outcome(MAV_RESULT_UNSUPPORTED)


# ---- the land detector -----------------------------------------------------------------------------------------
AIRBORNE, GROUND_CONTACT, LANDED = 0, 1, 2


class LandDetector:
    """PX4's multicopter land detector, simplified: states AIRBORNE -> GROUND_CONTACT -> LANDED.

    A tick is a ground-contact candidate when the vehicle does not move vertically (``|vz| < max_vz``) nor fast
    horizontally (``|v_xy| < max_vxy``) although the thrust command is low (below ``low_thrust`` of hover) or a
    descent is commanded (AUTO.LAND: the vehicle should be sinking). Candidates for ``contact_s`` make
    GROUND_CONTACT (the observers are then held at the measured state, so the support's reaction is not learnt as
    a disturbance that the controller would compensate by pushing on); ``landed_s`` more with low thrust make
    LANDED. A non-candidate tick is AIRBORNE again, except that LANDED leaves
    only on a thrust that is no longer low (a takeoff). Free fall with low thrust is never a candidate for long:
    the vertical speed grows past ``max_vz`` within a few tens of milliseconds.
    """

    state = field("land_state")
    low_thrust = field("low_thrust")
    max_vz = field("max_vz")
    max_vxy = field("max_vxy")
    contact_s = field("contact_s")
    landed_s = field("landed_s")
    since_us = field("land_since", optional=True)

    def __init__(self, *, low_thrust: float = 0.3, max_vz: float = 0.25, max_vxy: float = 0.5,
                 contact_s: float = 0.35, landed_s: float = 1.0, record: np.ndarray | None = None) -> None:
        """``record``: the record (``fc.state``) holding the detector's fields (a fresh one if None)."""
        self.record = record if record is not None else new_state()
        self.views = views(self.record)
        self.low_thrust = low_thrust
        self.max_vz = max_vz
        self.max_vxy = max_vxy
        self.contact_s = contact_s
        self.landed_s = landed_s
        self.reset()

    def reset(self, state: int = LANDED) -> None:
        self.state = state
        self.since_us = None

    @property
    def on_ground(self) -> bool:
        return self.state != AIRBORNE

    def update(self, t_us: int, thrust_mps2: float, hover_mps2: float, vel: tuple[float, float, float], *,
               descending: bool = False) -> int:
        """One tick: the thrust commanded (m/s^2), hover thrust, the measured velocity and whether a descent is
        commanded (AUTO.LAND); returns the state (:func:`land_step`)."""
        v = self.views
        state, since = land_step(v["land_state"].item(0), v["land_since"].item(0), t_us, thrust_mps2, hover_mps2,
                                 vel[0], vel[1], vel[2], descending, self.low_thrust, self.max_vz, self.max_vxy,
                                 self.contact_s, self.landed_s)
        v["land_state"][0] = state
        v["land_since"][0] = since
        return state


def land_step(state: int, since_us: int, t_us: int, thrust_mps2: float, hover_mps2: float, vx: float, vy: float,
              vz: float, descending: bool, low_thrust: float, max_vz: float, max_vxy: float, contact_s: float,
              landed_s: float) -> tuple[int, int]:
    """:class:`LandDetector`'s step on plain values: (state, since_us) after one tick (``since_us`` -1: none).
    The one implementation: the detector calls it, and fc's compiled exchange kernel (``fc.exchange``)."""
    low = thrust_mps2 < low_thrust * hover_mps2
    if state == LANDED:
        if not low:
            return AIRBORNE, -1
        return state, since_us
    still = abs(vz) < max_vz and vx * vx + vy * vy < max_vxy * max_vxy
    if not (still and (low or descending)):
        return AIRBORNE, -1
    since = since_us
    if since < 0:
        since = t_us
    held = (t_us - since) * 1e-6
    if low and held >= contact_s + landed_s:
        state = LANDED
    elif held >= contact_s:
        state = GROUND_CONTACT
    return state, since
