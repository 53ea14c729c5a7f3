"""The commander: armed state and flight mode, PX4 conventions. A pure state machine (no I/O, no clock).

Modes use PX4's ``custom_mode`` encoding, ``main_mode << 16 | sub_mode << 24``. What flies for now:

- ``AUTO.LOITER`` (the boot mode) and ``POSCTL``: hold the position and yaw the vehicle had when it armed or
  when the mode was entered (the flight-controller process captures the hold point at its next tick);
- ``OFFBOARD``: follow ``SET_POSITION_TARGET_LOCAL_NED``; entering it needs a setpoint that arrived within the
  last 0.5 s (the caller judges freshness and passes it in); arming in it needs a stored setpoint.

Every other mode is refused. Each call returns an :class:`Outcome`: the ``MAV_RESULT`` to acknowledge with, a
STATUSTEXT to send (refusals and notices) and whether the armed state or the mode changed (the process then
sends a HEARTBEAT at once and logs an event).
"""

from __future__ import annotations

import math
from enum import IntEnum
from typing import NamedTuple

# MAV_RESULT
MAV_RESULT_ACCEPTED = 0
MAV_RESULT_TEMPORARILY_REJECTED = 1
MAV_RESULT_DENIED = 2
MAV_RESULT_UNSUPPORTED = 3
MAV_RESULT_FAILED = 4

# MAV_CMD
MAV_CMD_DO_SET_MODE = 176
MAV_CMD_COMPONENT_ARM_DISARM = 400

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
    {(MainMode.AUTO, AutoSubMode.LOITER), (MainMode.POSCTL, 0), (MainMode.OFFBOARD, 0)}
)
BOOT_MODE: tuple[int, int] = (MainMode.AUTO, AutoSubMode.LOITER)


def px4_custom_mode(main_mode: int, sub_mode: int = 0) -> int:
    """PX4's ``custom_mode``: ``main_mode << 16 | sub_mode << 24``."""
    return (int(main_mode) & 0xFF) << 16 | (int(sub_mode) & 0xFF) << 24


def decode_custom_mode(custom_mode: int) -> tuple[int, int]:
    """``custom_mode`` -> (main_mode, sub_mode)."""
    return (int(custom_mode) >> 16) & 0xFF, (int(custom_mode) >> 24) & 0xFF


def mode_name(main_mode: int, sub_mode: int = 0) -> str:
    """A readable name, e.g. ``AUTO.LOITER``, ``OFFBOARD``, ``MODE(9.0)`` for unknown values."""
    try:
        main = MainMode(main_mode).name
    except ValueError:
        return f"MODE({main_mode}.{sub_mode})"
    if main_mode == MainMode.AUTO:
        try:
            return f"{main}.{AutoSubMode(sub_mode).name}"
        except ValueError:
            return f"{main}.{sub_mode}"
    return main if sub_mode == 0 else f"{main}.{sub_mode}"


class Readiness(NamedTuple):
    """What the commander is told of the world when it decides (judged by the caller, with its clocks)."""

    plant_ok: bool = True  # a plant state arrived recently
    setpoint_fresh: bool = False  # an offboard setpoint arrived within the last 0.5 s
    has_setpoint: bool = False  # an offboard setpoint is stored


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
    """Armed state and mode. ``command`` dispatches COMMAND_LONG / COMMAND_INT; the rest are the operations."""

    def __init__(self, mode: tuple[int, int] = BOOT_MODE) -> None:
        self.armed = False
        self.main_mode, self.sub_mode = int(mode[0]), int(mode[1])

    # ---- views ---------------------------------------------------------------------------------------------
    @property
    def custom_mode(self) -> int:
        return px4_custom_mode(self.main_mode, self.sub_mode)

    @property
    def base_mode(self) -> int:
        return MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)

    @property
    def system_status(self) -> int:
        return MAV_STATE_ACTIVE if self.armed else MAV_STATE_STANDBY

    @property
    def offboard(self) -> bool:
        return self.main_mode == MainMode.OFFBOARD

    @property
    def mode_name(self) -> str:
        return mode_name(self.main_mode, self.sub_mode)

    # ---- operations ----------------------------------------------------------------------------------------
    def arm(self, ready: Readiness, *, force: bool = False) -> Outcome:
        if self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        if not force:
            if not ready.plant_ok:
                return Outcome(MAV_RESULT_DENIED, "Arming denied: no plant state")
            if self.offboard and not ready.has_setpoint:
                return Outcome(MAV_RESULT_DENIED, "Arming denied: OFFBOARD without a setpoint")
        self.armed = True
        return Outcome(MAV_RESULT_ACCEPTED, f"Armed ({self.mode_name})", True, MAV_SEVERITY_INFO)

    def disarm(self, *, reason: str = "") -> Outcome:
        if not self.armed:
            return Outcome(MAV_RESULT_ACCEPTED)
        self.armed = False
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
        if main_mode == MainMode.OFFBOARD and not ready.setpoint_fresh:
            return Outcome(MAV_RESULT_DENIED, "OFFBOARD denied: no setpoint in the last 0.5 s")
        self.main_mode, self.sub_mode = main_mode, sub_mode
        return Outcome(MAV_RESULT_ACCEPTED, f"Mode {name}", True, MAV_SEVERITY_INFO)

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
        return Outcome(MAV_RESULT_UNSUPPORTED)
