"""MAV_CMD_INJECT_FAILURE's units and types, and the one table of which of them this stack implements and where.

fc checks a command against :data:`UNITS` (:func:`check`) and acts on the units it owns (battery, its MAVLink
links); it forwards the plant's units (GPS, the odometry fc flies on) to simlink as a COMMAND_LONG on the plant
link (:func:`encode_command`, answered by a COMMAND_ACK: docs/sitl.md "Failure injection on the plant link"),
whose world applies them in its sensor step (``simlink.world.faults``). A scenario schedules failures at case
times by the same names (``world.faults``, :class:`FaultWindow`, checked by :func:`window_problem`): simlink's
world applies the plant's windows, fc its own (it reads the same scenario file); :func:`in_force` says which
failure of a unit acts, on both sides. A new failure is one more entry here and its effect where it acts.
Plain data and arithmetic: no I/O.
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from typing import Annotated, Any, Literal, NamedTuple

from pydantic import ConfigDict, Field, Strict, field_validator, model_validator
from pydantic.dataclasses import dataclass

from mavlean import Encoder, Frame, get_layout

MAV_CMD_INJECT_FAILURE = 420

# FAILURE_UNIT (MAVLink common.xml; PX4's names in its `failure` shell command)
UNIT_NAMES: dict[int, str] = {
    0: "gyro", 1: "accel", 2: "mag", 3: "baro", 4: "gps", 5: "optical_flow", 6: "vio", 7: "distance_sensor",
    8: "airspeed", 100: "battery", 101: "motor", 102: "servo", 103: "avoidance", 104: "rc_signal",
    105: "mavlink_signal",
}
UNIT_GPS = 4
UNIT_VIO = 6
UNIT_BATTERY = 100
UNIT_MOTOR = 101
UNIT_MAVLINK_SIGNAL = 105

# FAILURE_TYPE
TYPE_NAMES: dict[int, str] = {0: "ok", 1: "off", 2: "stuck", 3: "garbage", 4: "wrong", 5: "slow", 6: "delayed",
                              7: "intermittent"}
TYPE_OK, TYPE_OFF, TYPE_STUCK, TYPE_GARBAGE, TYPE_WRONG, TYPE_SLOW, TYPE_DELAYED, TYPE_INTERMITTENT = range(8)

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

PLANT = "plant"  # simlink's world applies it (the sensors it simulates)
FC = "fc"  # fc applies it (its battery model, its MAVLink links)


class Unit(NamedTuple):
    """One failure unit: ``where`` it acts, the failure ``types`` implemented (besides OK, which clears), and how
    many ``instances`` it has (param3: 0 = all of them, 1..instances one)."""

    where: str
    types: frozenset[int]
    instances: int


_SENSOR_TYPES = frozenset({TYPE_OFF, TYPE_STUCK, TYPE_GARBAGE, TYPE_WRONG, TYPE_DELAYED, TYPE_INTERMITTENT})

#: What is implemented. A unit not here, a type not in its entry, an instance beyond its count: UNSUPPORTED.
#: The motor unit acts on the rotor-level vehicle's rotors (instance 1..4: rotor 0..3, PX4's quad X order): off
#: and wrong on the effectiveness (0, ``1 - SIM_MOT_LOSS``), stuck holds the rotor's command (``simlink.world.rotors``).
UNITS: dict[int, Unit] = {
    UNIT_GPS: Unit(PLANT, _SENSOR_TYPES, 1),
    UNIT_VIO: Unit(PLANT, _SENSOR_TYPES, 1),  # the odometry fc flies on; WRONG: it drifts away from the truth
    UNIT_BATTERY: Unit(FC, frozenset({TYPE_OFF, TYPE_WRONG}), 1),  # WRONG: reads just below BAT_CRIT_THR
    UNIT_MAVLINK_SIGNAL: Unit(FC, frozenset({TYPE_OFF}), 2),  # instance 1 the GCS link, 2 the API link
    UNIT_MOTOR: Unit(PLANT, frozenset({TYPE_OFF, TYPE_STUCK, TYPE_WRONG}), 4),
}


class Failure(NamedTuple):
    unit: int
    type: int
    instance: int

    def describe(self) -> str:
        inst = f" {self.instance}" if self.instance else ""
        return f"{UNIT_NAMES.get(self.unit, str(self.unit))}{inst} {TYPE_NAMES.get(self.type, str(self.type))}"


def _whole(x: float) -> int | None:
    """PX4's ``static_cast<int>(param + 0.5f)`` for a finite number within int16; None for anything else."""
    if not isinstance(x, (int, float)) or not math.isfinite(x) or abs(x) > 32767:
        return None
    return math.floor(x + 0.5)


def check(param1: float, param2: float, param3: float) -> tuple[int, str, Failure | None]:
    """``(MAV_RESULT, reason, failure)`` for INJECT_FAILURE's param1 unit, param2 type, param3 instance:
    ACCEPTED with the failure, DENIED for a parameter that is no number, UNSUPPORTED (PX4's answer) for a unit,
    type or instance that is not implemented; ``reason`` fits a STATUSTEXT."""
    unit, ftype, instance = _whole(param1), _whole(param2), _whole(param3)
    if unit is None or ftype is None or instance is None:
        return DENIED, "Failure injection: parameters are not numbers", None
    entry = UNITS.get(unit)
    if entry is None:
        return UNSUPPORTED, f"Failure injection: unit {UNIT_NAMES.get(unit, unit)} unsupported", None
    if ftype != TYPE_OK and ftype not in entry.types:
        return UNSUPPORTED, (f"Failure injection: {UNIT_NAMES[unit]} {TYPE_NAMES.get(ftype, ftype)} "
                             "unsupported"), None
    if not 0 <= instance <= entry.instances:
        return UNSUPPORTED, f"Failure injection: no {UNIT_NAMES[unit]} instance {instance}", None
    return ACCEPTED, "", Failure(unit, ftype, instance)


def unit_by_name(name: str) -> int:
    """The FAILURE_UNIT of PX4's name (``gps``, ``vio``, ...); ``ValueError`` naming the allowed ones."""
    for code, n in UNIT_NAMES.items():
        if n == name:
            return code
    raise ValueError(f"unknown failure unit {name!r} (allowed: {', '.join(UNIT_NAMES.values())})")


def type_by_name(name: str) -> int:
    for code, n in TYPE_NAMES.items():
        if n == name:
            return code
    raise ValueError(f"unknown failure type {name!r} (allowed: {', '.join(TYPE_NAMES.values())})")


def window_problem(unit: str, ftype: str, instance: int) -> str:
    """Why a scheduled window of ``unit`` / ``ftype`` / ``instance`` (PX4's names) cannot be flown, or "": the
    one check of the scenario's ``world.faults`` for both processes (simlink's world, fc's units)."""
    try:
        code = unit_by_name(unit)
    except ValueError as exc:
        return str(exc)
    entry = UNITS.get(code)
    if entry is None:
        return f"fault {unit}: not implemented (units: {', '.join(UNIT_NAMES[u] for u in sorted(UNITS))})"
    try:
        t = type_by_name(ftype)
    except ValueError as exc:
        return str(exc)
    if t not in entry.types:
        allowed = ", ".join(TYPE_NAMES[x] for x in sorted(entry.types))
        return f"fault {unit} {ftype}: not implemented (allowed: {allowed})"
    if not 0 <= instance <= entry.instances:
        return f"fault {unit} instance {instance}: 0..{entry.instances}"
    return ""


FaultUnit = Literal["gps", "vio", "battery", "mavlink_signal"]
FaultType = Literal["off", "stuck", "garbage", "wrong", "delayed", "intermittent"]
_CaseTime = Annotated[float, Strict(), Field(ge=0.0, le=1e6, description="s (case time)")]


@dataclass(frozen=True, config=ConfigDict(extra="forbid"))
class FaultWindow:
    """A failure injected from ``start_s`` to ``end_s`` (case time, s; PX4's MAV_CMD_INJECT_FAILURE unit and type
    names and its instance, 0 all, docs/faults.md), as a command would inject and clear it: an entry of the
    scenario's ``world.faults``. The plant's units (gps, vio) act in simlink's world, fc's (battery,
    mavlink_signal) in fc, which reads the same scenario file."""

    unit: FaultUnit
    type: FaultType
    start_s: _CaseTime
    end_s: _CaseTime = 1e6
    instance: Annotated[int, Strict(), Field(ge=0, le=16, description="FAILURE instance (0: all)")] = 0

    @field_validator("type", mode="before")
    @classmethod
    def _yaml_off(cls, value: Any) -> Any:
        return "off" if value is False else value  # YAML 1.1 (PyYAML) reads an unquoted off as false

    @model_validator(mode="after")
    def _ordered(self) -> FaultWindow:
        if not self.end_s > self.start_s:
            raise ValueError(f"fault end_s = {self.end_s} must be after start_s = {self.start_s}")
        problem = window_problem(self.unit, self.type, self.instance)
        if problem:
            raise ValueError(problem)
        return self


def in_force(cmd_type: int, cmd_onset_s: float, win_type: int, win_start_s: float, win_end_s: float,
             t_s: float) -> tuple[int, float]:
    """(FAILURE_TYPE, onset s) of one unit at case time ``t_s``: the commanded failure (``cmd_type`` != OK) first,
    else the scheduled window's while ``win_start_s <= t_s < win_end_s``, else (OK, 0). Plain float arithmetic
    (simlink's world compiles it in; fc evaluates its own units' windows with it)."""
    if cmd_type != TYPE_OK:
        return cmd_type, cmd_onset_s
    if win_type != TYPE_OK and win_start_s <= t_s < win_end_s:
        return win_type, win_start_s
    return TYPE_OK, 0.0



def windows_at(windows: Iterable[FaultWindow], where: str) -> tuple[FaultWindow, ...]:
    """The windows of ``windows`` whose unit acts ``where`` (:data:`PLANT`: simlink's world; :data:`FC`: fc)."""
    return tuple(w for w in windows if UNITS[unit_by_name(w.unit)].where == where)

# ---- the plant link's encoding --------------------------------------------------------------------------------
_LONG = get_layout("COMMAND_LONG")
_ACK = get_layout("COMMAND_ACK")
ID_COMMAND_LONG = _LONG.msg_id
ID_COMMAND_ACK = _ACK.msg_id


def encode_command(enc: Encoder, failure: Failure, *, request_id: int, loss: float = 0.0) -> bytes:
    """fc -> simlink: COMMAND_LONG INJECT_FAILURE (param1 unit, param2 type, param3 instance, param4 the request
    id simlink's COMMAND_ACK echoes in ``result_param2``, param5 a wrong motor's loss of thrust, 0..1)."""
    return enc.encode_fields("COMMAND_LONG", target_system=0, target_component=0, command=MAV_CMD_INJECT_FAILURE,
                             confirmation=0, param1=float(failure.unit), param2=float(failure.type),
                             param3=float(failure.instance), param4=float(request_id), param5=float(loss), param6=0.0,
                             param7=0.0)


def encode_ack(enc: Encoder, *, command: int, result: int, request_id: int) -> bytes:
    """simlink -> fc: the COMMAND_ACK of a plant-link command."""
    return enc.encode_fields("COMMAND_ACK", command=command, result=result, progress=0, result_param2=request_id,
                             target_system=0, target_component=0)


def decode_fields(frame: Frame) -> tuple[float, ...] | None:
    """A COMMAND_LONG frame's (command, param1..param5) or a COMMAND_ACK's (command, result, result_param2); the
    parser must decode these ids (``Parser(hot_ids=...)``); None for any other frame."""
    f = frame.fields
    if f is None:
        return None
    if frame.msg_id == ID_COMMAND_LONG:
        return (f.command, f.param1, f.param2, f.param3, f.param4, f.param5)
    if frame.msg_id == ID_COMMAND_ACK:
        return (f.command, f.result, f.result_param2)
    return None
