"""Parameters: every tunable of :class:`fc.config.FcConfig` (and the commander's failsafe settings) under a
stable PX4/ArduPilot-style name, and the MAVLink parameter protocol over them.

The table
---------
:data:`CONFIG_PARAMS` is generated from the FcConfig schema: one parameter per scalar and per tuple element,
its default, range, unit and type read from the pydantic field metadata (``Field(ge/gt/le, description=unit)``,
``bool`` -> INT32 0/1, ``Literal`` -> INT32 enum, ``int`` -> INT32, ``float`` -> REAL32). Only the *names* are
written here (:data:`_NAMES`); a schema leaf without a name is listed in :data:`UNNAMED` (a unit test keeps it
empty). Names are at most 16 characters, upper case, ``GROUP_WHAT[_AXIS]``:

========  ===================================================================================================
group     parameters (config path)
========  ===================================================================================================
``MDL_``  ``MDL_MASS``, ``MDL_ARM``, ``MDL_G``, ``MDL_K1..K3`` (drag_xyz: x, y, z), ``MDL_K4..K6`` (drag_rpy:
          roll, pitch, yaw; the paper's K1..K6), ``MDL_IXX/IYY/IZZ`` (inertia)
``POS_``  ``POS_KP_X/Y/Z``, ``POS_KD_X/Y/Z`` (position PD gains)
``ATT_``  ``ATT_KP_R/P/Y``, ``ATT_KD_R/P/Y`` (roll, pitch, yaw), ``ATT_FF`` (INT32 0/1: rate feed-forward),
          ``ATT_FF_SRC`` (INT32 enum: 0 command, 1 reference: what the rate fed forward is the change of),
          ``ATT_FF_ACC`` (INT32 0/1: with ATT_FF_SRC 1, the reference tilt's acceleration fed forward too)
``ESO_``  ``ESO_EN`` (INT32 0/1), ``ESO_B1..B3`` (beta), ``ESO_A1..A3`` (alpha), ``ESO_DELTA``,
          ``ESO_K_X/Y/Z/R/P/YAW`` (compensation k_i of the six channels), ``ESO_OUT`` (INT32 enum: 0 position,
          1 filtered_velocity), ``ESO_TAU``; per channel: ``ESO_W_X/Y/Z/R/P/YAW`` (linear-ESO bandwidth,
          0 = Han's), ``ESO_DLT_X..YAW`` (fal delta, 0 = ESO_DELTA), ``ESO_PF_X..YAW`` (prefilter tau, 0 = off)
``LIM_``  ``LIM_THR_MAX``, ``LIM_ACC_R/P/Y``, ``LIM_TILT``
``RATE_`` ``RATE_POS``, ``RATE_ATT``, ``RATE_ESO`` (INT32 Hz; must divide 1e6)
``CA_``   PX4's: ``CA_ROTOR_COUNT`` (0: virtual inputs, 4: quad X allocation), ``CA_ROTORn_PX/PY/KM``
``HTE_``  PX4's hover thrust estimator: ``MPC_USE_HTE`` (INT32 0/1), ``HTE_HT_NOISE``, ``HTE_ACC_GATE``,
          ``HTE_HT_ERR_INIT``, ``HTE_VXY_THR``, ``HTE_VZ_THR``, ``HTE_THR_RANGE``
========  ===================================================================================================

Axis suffixes: ``_X/_Y/_Z`` in a translational group, ``_R/_P/_Y`` (roll, pitch, yaw) in a rotational one; the
six-channel ``ESO_K_`` group spells yaw ``_YAW`` so ``_Y`` stays the y axis there.

:data:`FAILSAFE_PARAMS` are PX4's names and enum values for the commander's failsafes (not part of FcConfig;
read with ``ParamStore.get(name)``): ``COM_OF_LOSS_T``, ``COM_OBL_RC_ACT``, ``COM_FAIL_ACT_T``,
``COM_DL_LOSS_T``, ``NAV_DLL_ACT``, ``GF_MAX_HOR_DIST``, ``GF_MAX_VER_DIST``, ``GF_ACTION``, ``MIS_TAKEOFF_ALT``,
``MPC_TKO_SPEED``, ``MPC_LAND_SPEED``, ``COM_DISARM_LAND``; the navigator's (``MPC_XY_CRUISE``, ``MPC_ACC_HOR``,
``MPC_Z_V_AUTO_UP/DN``, ``MPC_ACC_UP_MAX``, ``MPC_ACC_DOWN_MAX``, ``MPC_JERK_AUTO``, ``NAV_ACC_RAD``,
``NAV_MC_ALT_RAD``, ``RTL_RETURN_ALT``, ``RTL_DESCEND_ALT``, ``RTL_TYPE``); the battery model's (``BAT1_*``, ``BAT_*``,
``COM_LOW_BAT_ACT``); and ``SIM_OF_WAIT`` (the SITL's deterministic script mode, no PX4 parameter). Their
defaults are the only ones (fc.vehicle, fc.failsafe, fc.navigator and fc.battery read them from here). An enum value PX4
documents that fc does not fly (``ParamDef.refused``: Terminate, the RC modes) is refused with its reason, like
any value outside the table, never mapped to another action.

The store
---------
:class:`ParamStore` holds the current values. ``set(name, value)`` range-checks (out of range, non-finite, a
non-integer for an INT32, an enum value not listed, a rate that does not divide 1e6: refused, the old value
stays) and validates the whole FcConfig the change would make; ``to_config()`` is that validated config (the
process hands it to ``Cascade.configure``, effective at the next tick). ``save_yaml`` / ``load_yaml`` write and
read a flat ``NAME: value`` file; an unknown name or a bad value is a :class:`ParamError` naming the parameter
and its range, and nothing is changed.

The protocol (PX4 conventions)
------------------------------
:class:`ParamServer`: PARAM_REQUEST_LIST streams every PARAM_VALUE (indexes 0..n-1, constant ``param_count``)
in bursts of :data:`LIST_BURST` every :data:`LIST_PERIOD_S` of wall time (a new request restarts the stream);
PARAM_REQUEST_READ by index (``param_index >= 0``) or by name (``-1``); PARAM_SET applies and echoes the
current value on every link (the new value, or the old one if refused). Unknown names/indexes get no
PARAM_VALUE (PX4), only a text for a STATUSTEXT. INT32 values travel bytewise in the float field (the int32
bytes reinterpreted as float32, as PX4 does) both ways; a PARAM_SET is decoded by the ``param_type`` it
declares. MAVLink FTP (``fc.mavlink.ftp``) serves no ``@PARAM/param.pck``: clients that try it first
(MAVProxy) get FileNotFound and fall back to the parameter protocol at once.
"""

from __future__ import annotations

import math
import os
import struct
import typing
import zlib
from collections import deque
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal, NamedTuple, Protocol

import yaml
from pydantic import TypeAdapter, ValidationError

from fc.commander import (
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_FAILED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
)
from fc.config import FcConfig
from mavlean import Encoder, get_layout

__all__ = [
    "ALL_PARAMS",
    "CONFIG_PARAMS",
    "FAILSAFE_PARAMS",
    "MAV_PARAM_TYPE_INT32",
    "MAV_PARAM_TYPE_REAL32",
    "UNNAMED",
    "ParamDef",
    "ParamError",
    "ParamServer",
    "ParamStore",
    "crc32_part",
    "describe_table",
    "storage_command",
    "value_from_wire",
    "value_to_wire",
]

MAV_PARAM_TYPE_UINT8 = 1
MAV_PARAM_TYPE_INT8 = 2
MAV_PARAM_TYPE_UINT16 = 3
MAV_PARAM_TYPE_INT16 = 4
MAV_PARAM_TYPE_UINT32 = 5
MAV_PARAM_TYPE_INT32 = 6
MAV_PARAM_TYPE_REAL32 = 9

#: Longest parameter name (the MAVLink param_id field; no terminator when exactly 16).
NAME_LEN = 16

Value = float | int


class ParamError(ValueError):
    """A parameter file or value that cannot be applied; the message names the parameter and its range."""


# ---- the table -----------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class ParamDef:
    """One parameter. ``path`` is the FcConfig location (``section.field`` or ``section.field[i]``), None for
    the failsafe block. ``values`` lists an enum's allowed integers and their meaning (bool: 0/1)."""

    name: str
    type: int
    default: Value
    min: Value
    max: Value
    unit: str
    description: str
    path: str | None = None
    min_exclusive: bool = False
    max_exclusive: bool = False
    values: Mapping[int, str] | None = None
    # Values the reference (PX4) documents that fc does not fly: value -> why; refused with that reason.
    refused: Mapping[int, str] | None = None
    divides: int | None = None  # the value must divide this (loop rates: whole-microsecond periods)
    # Where the value goes in FcConfig: (section, field, element index or None) and how it converts.
    _section: str | None = field(default=None, repr=False, compare=False)
    _field: str | None = field(default=None, repr=False, compare=False)
    _element: int | None = field(default=None, repr=False, compare=False)
    _labels: tuple[Any, ...] | None = field(default=None, repr=False, compare=False)  # code -> config value

    @property
    def is_int(self) -> bool:
        return self.type == MAV_PARAM_TYPE_INT32

    def range_text(self) -> str:
        if self.values is not None:
            return "{" + ", ".join(f"{k} {v}" for k, v in self.values.items()) + "}"
        lo = "(" if self.min_exclusive else "["
        hi = ")" if self.max_exclusive else "]"
        return f"{lo}{self.min:g}, {self.max:g}{hi}"

    def check(self, value: Any) -> tuple[Value | None, str]:
        """``(normalised value, "")`` or ``(None, reason)``; ``reason`` names the parameter and its range."""
        if isinstance(value, str) and self.values is not None and self._labels is not None:
            for code, label in zip(self.values, self._labels):
                if str(label).lower() == value.strip().lower() or self.values[code].lower() == value.strip().lower():
                    return code, ""
            return None, f"{self.name} {value!r}: not one of {', '.join(map(str, self._labels))}"
        if isinstance(value, bool):
            value = int(value)
        if not isinstance(value, (int, float)):
            return None, f"{self.name} {value!r}: not a number"
        if not math.isfinite(value):
            return None, f"{self.name} {value}: not a finite number"
        if self.is_int:
            if value != int(value):
                return None, f"{self.name} {value:g}: not an integer"
            value = int(value)
            if self.refused is not None and value in self.refused:
                return None, f"{self.name} {value}: {self.refused[value]}"
            if self.values is not None:
                if value not in self.values:
                    return None, f"{self.name} {value}: not one of {', '.join(map(str, self.values))}"
                return value, ""
        else:
            value = float(value)
        low_bad = value <= self.min if self.min_exclusive else value < self.min
        high_bad = value >= self.max if self.max_exclusive else value > self.max
        if low_bad or high_bad:
            return None, f"{self.name} {value:g}: out of range {self.range_text()}"
        if self.divides is not None and self.divides % int(value):
            return None, f"{self.name} {value:g}: must divide {self.divides}"
        return value, ""

    def config_value(self, code: Value) -> Any:
        """The value as FcConfig holds it (bool, the Literal's string, int or float)."""
        if self._labels is not None and self.values is not None:
            return self._labels[list(self.values).index(int(code))]
        return code


# Names of the FcConfig leaves: "section.field" -> (one name per element, or a single name; a human label;
# per-element words). Values, ranges, units and types are NOT here: they come from the schema.
_XYZ = ("x", "y", "z")
_RPY = ("roll", "pitch", "yaw")
_ROTORS = ("rotor 0", "rotor 1", "rotor 2", "rotor 3")
_NAMES: dict[str, tuple[tuple[str, ...], str, tuple[str, ...]]] = {
    "model.mass_kg": (("MDL_MASS",), "controller model: vehicle mass", ()),
    "model.arm_length_m": (("MDL_ARM",), "controller model: arm length l", ()),
    "model.gravity_mps2": (("MDL_G",), "controller model: gravity", ()),
    "model.drag_xyz_kgps": (("MDL_K1", "MDL_K2", "MDL_K3"), "controller model: translational drag K1..K3", _XYZ),
    "model.drag_rpy": (("MDL_K4", "MDL_K5", "MDL_K6"), "controller model: rotational drag K4..K6", _RPY),
    "model.inertia_kgm2": (("MDL_IXX", "MDL_IYY", "MDL_IZZ"), "controller model: moment of inertia", _RPY),
    "position.kp": (("POS_KP_X", "POS_KP_Y", "POS_KP_Z"), "position loop P gain", _XYZ),
    "position.kd": (("POS_KD_X", "POS_KD_Y", "POS_KD_Z"), "position loop D gain", _XYZ),
    "attitude.kp": (("ATT_KP_R", "ATT_KP_P", "ATT_KP_Y"), "attitude loop P gain", _RPY),
    "attitude.kd": (("ATT_KD_R", "ATT_KD_P", "ATT_KD_Y"), "attitude loop D gain", _RPY),
    "attitude.feedforward": (("ATT_FF",), "attitude: feed desired roll/pitch rates forward", ()),
    "attitude.feedforward_source": (("ATT_FF_SRC",), "attitude: roll/pitch rate feed-forward from the tilt "
                                    "command or the trajectory's own tilt", ()),
    "attitude.feedforward_acceleration": (("ATT_FF_ACC",), "attitude: with ATT_FF_SRC 1, the trajectory's tilt "
                                          "acceleration fed forward too", ()),
    "observer.enabled": (("ESO_EN",), "extended state observers on (0 = PD alone)", ()),
    "observer.beta": (("ESO_B1", "ESO_B2", "ESO_B3"), "ESO gain beta", ("beta1", "beta2", "beta3")),
    "observer.alpha": (("ESO_A1", "ESO_A2", "ESO_A3"), "ESO fal exponent alpha", ("alpha1", "alpha2", "alpha3")),
    "observer.delta": (("ESO_DELTA",), "ESO fal linear zone delta", ()),
    "observer.compensation": (("ESO_K_X", "ESO_K_Y", "ESO_K_Z", "ESO_K_R", "ESO_K_P", "ESO_K_YAW"),
                              "disturbance compensation gain k_i", (*_XYZ, *_RPY)),
    "observer.output": (("ESO_OUT",), "ESO output fed back", ()),
    "observer.tau_s": (("ESO_TAU",), "ESO filtered-velocity time constant", ()),
    "observer.bandwidth_radps": (("ESO_W_X", "ESO_W_Y", "ESO_W_Z", "ESO_W_R", "ESO_W_P", "ESO_W_YAW"),
                                 "linear ESO bandwidth (0 = Han's fal ESO)", (*_XYZ, *_RPY)),
    "observer.delta_per_channel": (("ESO_DLT_X", "ESO_DLT_Y", "ESO_DLT_Z", "ESO_DLT_R", "ESO_DLT_P",
                                    "ESO_DLT_YAW"), "ESO fal linear zone delta (0 = ESO_DELTA)", (*_XYZ, *_RPY)),
    "observer.prefilter_tau_s": (("ESO_PF_X", "ESO_PF_Y", "ESO_PF_Z", "ESO_PF_R", "ESO_PF_P", "ESO_PF_YAW"),
                                 "ESO prefilter time constant on y (0 = off)", (*_XYZ, *_RPY)),
    "limits.thrust_max_mps2": (("LIM_THR_MAX",), "thrust bound u_M of U1", ()),
    "limits.angular_accel_max_radps2": (("LIM_ACC_R", "LIM_ACC_P", "LIM_ACC_Y"), "angular acceleration bound u_M",
                                        _RPY),
    "limits.tilt_max_deg": (("LIM_TILT",), "tilt limit on the desired roll and pitch", ()),
    "rates.position_hz": (("RATE_POS",), "position loop rate", ()),
    "rates.attitude_hz": (("RATE_ATT",), "attitude loop rate", ()),
    "rates.observer_hz": (("RATE_ESO",), "observer rate", ()),
    "allocation.rotor_count": (("CA_ROTOR_COUNT",), "rotors allocated (0: virtual inputs sent, 4: quad X)", ()),
    "allocation.rotor_px_m": (tuple(f"CA_ROTOR{i}_PX" for i in range(4)), "rotor position x (body FRD)", _ROTORS),
    "allocation.rotor_py_m": (tuple(f"CA_ROTOR{i}_PY" for i in range(4)), "rotor position y (body FRD)", _ROTORS),
    "allocation.rotor_km_m": (tuple(f"CA_ROTOR{i}_KM" for i in range(4)), "rotor moment ratio (> 0 counter-clockwise)",
                              _ROTORS),
    "hover_thrust.enabled": (("MPC_USE_HTE",), "hover thrust estimator: thrust scaled by its estimate", ()),
    "hover_thrust.process_noise": (("HTE_HT_NOISE",), "hover thrust estimator: process noise", ()),
    "hover_thrust.acc_gate": (("HTE_ACC_GATE",), "hover thrust estimator: acceleration innovation gate", ()),
    "hover_thrust.err_init": (("HTE_HT_ERR_INIT",), "hover thrust estimator: initial 1-sigma uncertainty", ()),
    "hover_thrust.vxy_thr_mps": (("HTE_VXY_THR",), "hover thrust estimator: horizontal speed above which its "
                                 "measurement noise rises", ()),
    "hover_thrust.vz_thr_mps": (("HTE_VZ_THR",), "hover thrust estimator: vertical speed above which its "
                                "measurement noise rises", ()),
    "hover_thrust.thr_range": (("HTE_THR_RANGE",), "hover thrust estimator: largest deviation from the model's "
                               "hover thrust", ()),
}


def _bounds(metadata: Iterable[Any]) -> dict[str, float]:
    out: dict[str, float] = {}
    for item in metadata:
        for key in ("ge", "gt", "le", "lt"):
            value = getattr(item, key, None)
            if value is not None:
                out[key] = value
    return out


def _leaf(section: str, fname: str, element: int | None, name: str, label: str, word: str, annotation: Any,
          metadata: Sequence[Any], description: str | None, default: Any) -> ParamDef:
    """One ParamDef from a leaf's annotation (``float``, ``int``, ``bool``, ``Literal``) and its metadata."""
    path = f"{section}.{fname}" + (f"[{element}]" if element is not None else "")
    text = f"{label}" + (f", {word}" if word else "") + f" ({path})"
    unit = description or ""
    if annotation is bool:
        return ParamDef(name, MAV_PARAM_TYPE_INT32, int(default), 0, 1, "", text, path, values={0: "off", 1: "on"},
                        _section=section, _field=fname, _element=element, _labels=(False, True))
    if typing.get_origin(annotation) is Literal:
        labels = typing.get_args(annotation)
        values = {i: str(v) for i, v in enumerate(labels)}
        return ParamDef(name, MAV_PARAM_TYPE_INT32, labels.index(default), 0, len(labels) - 1, "", text, path,
                        values=values, _section=section, _field=fname, _element=element, _labels=labels)
    b = _bounds(metadata)
    lo, lo_x = (b["gt"], True) if "gt" in b else (b.get("ge", -math.inf), False)
    hi, hi_x = (b["lt"], True) if "lt" in b else (b.get("le", math.inf), False)
    if annotation is int:
        divides = 1_000_000 if "divide 1e6" in unit else None
        return ParamDef(name, MAV_PARAM_TYPE_INT32, int(default), lo, hi, unit, text, path, lo_x, hi_x,
                        divides=divides, _section=section, _field=fname, _element=element)
    if annotation is float:
        return ParamDef(name, MAV_PARAM_TYPE_REAL32, float(default), float(lo), float(hi), unit, text, path, lo_x,
                        hi_x, _section=section, _field=fname, _element=element)
    raise TypeError(f"{path}: no parameter type for {annotation!r}")


def _split_annotated(annotation: Any) -> tuple[Any, list[Any], str | None]:
    """``Annotated[T, Strict(), FieldInfo(...)]`` -> (T, metadata, description)."""
    if typing.get_origin(annotation) is typing.Annotated:
        base, *extra = typing.get_args(annotation)
        metadata: list[Any] = []
        description = None
        for item in extra:
            metadata.extend(getattr(item, "metadata", None) or [item])
            description = getattr(item, "description", None) or description
        return base, metadata, description
    return annotation, [], None


def _config_table() -> tuple[tuple[ParamDef, ...], tuple[str, ...]]:
    defs: list[ParamDef] = []
    unnamed: list[str] = []
    for section, sinfo in FcConfig.__pydantic_fields__.items():  # type: ignore[attr-defined]
        cls = sinfo.annotation
        for fname, finfo in cls.__pydantic_fields__.items():
            key = f"{section}.{fname}"
            ann = finfo.annotation
            default = finfo.default
            if typing.get_origin(ann) is tuple:
                elements = [_split_annotated(a) for a in typing.get_args(ann)]
            else:
                elements = [(ann, list(finfo.metadata), finfo.description)]
            spec = _NAMES.get(key)
            if spec is None or len(spec[0]) != len(elements):
                unnamed.append(key)
                continue
            names, label, words = spec
            tuple_field = typing.get_origin(ann) is tuple
            for i, ((base, metadata, description), name) in enumerate(zip(elements, names, strict=True)):
                value = default[i] if tuple_field else default
                word = words[i] if words else ""
                defs.append(_leaf(section, fname, i if tuple_field else None, name, label, word, base, metadata,
                                  description, value))
    return tuple(defs), tuple(unnamed)


CONFIG_PARAMS, UNNAMED = _config_table()

# PX4's documented failsafe actions that fc does not fly: a PARAM_SET or a parameter file with one is refused
# with this reason (never mapped to another action). PX4: COM_OBL_RC_ACT 0 Position, 1 Altitude, 2 Manual,
# 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm; NAV_DLL_ACT 0 Disabled, 1 Hold, 2 Return, 3 Land, 5 Terminate,
# 6 Disarm.
# A reason fits one STATUSTEXT (50 characters with the name and value); docs/sitl.md says more.
_NO_TERMINATE = "Terminate unsupported"
_OBL_REFUSED: dict[int, str] = {1: "Altitude unsupported (no RC)", 2: "Manual unsupported (no RC)", 6: _NO_TERMINATE}
_DLL_REFUSED: dict[int, str] = {5: _NO_TERMINATE}
# RTL_TYPE 1-3 return by a mission landing or the mission's path, which fc does not fly (no DO_LAND_START).
_RTL_REFUSED: dict[int, str] = {1: "mission landing unsupported", 2: "mission path unsupported",
                                3: "mission landing unsupported"}

#: The commander's failsafe and AUTO-mode settings (PX4 names, units and enum values; a subset of PX4's actions;
#: the defaults here are the only ones: fc/app.py reads them from this table).
FAILSAFE_PARAMS: tuple[ParamDef, ...] = (
    ParamDef("COM_OF_LOSS_T", MAV_PARAM_TYPE_REAL32, 1.0, 0.0, 60.0, "s",
             "offboard loss timeout: no setpoint for this long while in OFFBOARD triggers COM_OBL_RC_ACT"),
    ParamDef("COM_OBL_RC_ACT", MAV_PARAM_TYPE_INT32, 4, 0, 7, "",
             "offboard loss action (after holding COM_FAIL_ACT_T)",
             values={0: "Position", 3: "Return", 4: "Land", 5: "Hold", 7: "Disarm"}, refused=_OBL_REFUSED),
    ParamDef("COM_FAIL_ACT_T", MAV_PARAM_TYPE_REAL32, 5.0, 0.0, 25.0, "s",
             "failsafe reaction delay: hold position this long before the failsafe action"),
    ParamDef("COM_DL_LOSS_T", MAV_PARAM_TYPE_INT32, 10, 5, 300, "s",
             "GCS connection loss time: no GCS HEARTBEAT for this long triggers NAV_DLL_ACT"),
    ParamDef("NAV_DLL_ACT", MAV_PARAM_TYPE_INT32, 0, 0, 6, "", "GCS connection loss action",
             values={0: "Disabled", 1: "Hold", 2: "Return", 3: "Land", 6: "Disarm"}, refused=_DLL_REFUSED),
    ParamDef("GF_MAX_HOR_DIST", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 10000.0, "m",
             "geofence: largest horizontal distance from home (0 = off)"),
    ParamDef("GF_MAX_VER_DIST", MAV_PARAM_TYPE_REAL32, 0.0, 0.0, 10000.0, "m",
             "geofence: largest vertical distance from home (0 = off)"),
    ParamDef("GF_ACTION", MAV_PARAM_TYPE_INT32, 2, 0, 5, "", "geofence violation action (fc.fence)",
             values={0: "None", 1: "Warning", 2: "Hold mode", 3: "Return mode", 5: "Land mode"},
             refused={4: _NO_TERMINATE}),
    ParamDef("MIS_TAKEOFF_ALT", MAV_PARAM_TYPE_REAL32, 2.5, 0.0, 100.0, "m", "takeoff altitude above home"),
    ParamDef("MPC_TKO_SPEED", MAV_PARAM_TYPE_REAL32, 1.5, 0.1, 5.0, "m/s", "takeoff climb speed"),
    ParamDef("MPC_LAND_SPEED", MAV_PARAM_TYPE_REAL32, 0.7, 0.1, 5.0, "m/s",
             "landing descent speed below MPC_LAND_ALT2"),
    # PX4's FlightTaskAuto landing profile: MPC_Z_V_AUTO_DN above MPC_LAND_ALT1, MPC_LAND_SPEED below MPC_LAND_ALT2.
    ParamDef("MPC_LAND_ALT1", MAV_PARAM_TYPE_REAL32, 10.0, 0.0, 122.0, "m",
             "landing: height above home below which the descent slows from MPC_Z_V_AUTO_DN"),
    ParamDef("MPC_LAND_ALT2", MAV_PARAM_TYPE_REAL32, 5.0, 0.0, 122.0, "m",
             "landing: height above home below which the descent is at MPC_LAND_SPEED"),
    ParamDef("COM_DISARM_LAND", MAV_PARAM_TYPE_REAL32, 2.0, -1.0, 20.0, "s",
             "time landed before the automatic disarm (-1 = never)"),
    # The navigator (fc.navigator): PX4's names and defaults (NAV_ACC_RAD: 2 m, PX4's 10 m is for big vehicles).
    ParamDef("MPC_XY_CRUISE", MAV_PARAM_TYPE_REAL32, 5.0, 0.5, 20.0, "m/s", "mission/goto horizontal speed"),
    ParamDef("MPC_ACC_HOR", MAV_PARAM_TYPE_REAL32, 3.0, 0.5, 15.0, "m/s^2", "mission horizontal acceleration"),
    ParamDef("MPC_Z_V_AUTO_UP", MAV_PARAM_TYPE_REAL32, 3.0, 0.5, 8.0, "m/s", "auto modes' climb speed"),
    ParamDef("MPC_Z_V_AUTO_DN", MAV_PARAM_TYPE_REAL32, 1.5, 0.5, 4.0, "m/s", "auto modes' descent speed"),
    ParamDef("MPC_ACC_UP_MAX", MAV_PARAM_TYPE_REAL32, 4.0, 1.0, 15.0, "m/s^2", "auto modes' up acceleration"),
    ParamDef("MPC_ACC_DOWN_MAX", MAV_PARAM_TYPE_REAL32, 3.0, 1.0, 15.0, "m/s^2", "auto modes' down acceleration"),
    # PX4 v1.14 mc_pos_control: MPC_JERK_AUTO 4 m/s^3, 1..80 (each axis; fc.navigator.trajectory)
    ParamDef("MPC_JERK_AUTO", MAV_PARAM_TYPE_REAL32, 4.0, 1.0, 80.0, "m/s^3", "auto modes' jerk limit"),
    ParamDef("NAV_ACC_RAD", MAV_PARAM_TYPE_REAL32, 2.0, 0.05, 200.0, "m",
             "waypoint acceptance radius (horizontal) when the item gives none"),
    ParamDef("NAV_MC_ALT_RAD", MAV_PARAM_TYPE_REAL32, 0.8, 0.05, 200.0, "m", "waypoint acceptance (vertical)"),
    ParamDef("RTL_RETURN_ALT", MAV_PARAM_TYPE_REAL32, 60.0, 0.0, 150.0, "m", "RTL: return altitude above home"),
    ParamDef("RTL_DESCEND_ALT", MAV_PARAM_TYPE_REAL32, 30.0, 0.0, 100.0, "m",
             "RTL: descend to this above home before landing"),
    # PX4 1.14+ (navigator rtl): within RTL_MIN_DIST of home the return altitude is the cone's.
    ParamDef("RTL_CONE_ANG", MAV_PARAM_TYPE_INT32, 45, 0, 90, "deg",
             "RTL: half-angle of the return altitude cone above home (0: always climb to RTL_RETURN_ALT; PX4's "
             "choices 0, 25, 45, 65, 80, 90)"),
    ParamDef("RTL_MIN_DIST", MAV_PARAM_TYPE_REAL32, 10.0, 0.5, 100.0, "m",
             "RTL: horizontal radius from home within which the cone sets the return altitude"),
    ParamDef("RTL_TYPE", MAV_PARAM_TYPE_INT32, 0, 0, 3, "",
             "RTL destination: the closest of home and the rally points, direct path (fc.fence)",
             values={0: "Return to closest safe point (home or rally point) via direct path"},
             refused=_RTL_REFUSED),
    # The battery model (fc.battery) and the low-battery failsafe.
    ParamDef("BAT1_CAPACITY", MAV_PARAM_TYPE_REAL32, 5000.0, 1.0, 100000.0, "mAh", "battery capacity"),
    ParamDef("BAT1_N_CELLS", MAV_PARAM_TYPE_INT32, 4, 1, 14, "", "battery cells in series"),
    ParamDef("BAT1_V_EMPTY", MAV_PARAM_TYPE_REAL32, 3.5, 2.5, 4.0, "V", "cell voltage when empty"),
    ParamDef("BAT1_V_CHARGED", MAV_PARAM_TYPE_REAL32, 4.2, 3.0, 4.5, "V", "cell voltage when full"),
    ParamDef("BAT1_R_INTERNAL", MAV_PARAM_TYPE_REAL32, 0.02, 0.0, 0.5, "Ohm", "pack internal resistance"),
    ParamDef("BAT_I_IDLE", MAV_PARAM_TYPE_REAL32, 0.5, 0.0, 20.0, "A", "SITL battery: current at zero thrust"),
    ParamDef("BAT_I_HOVER", MAV_PARAM_TYPE_REAL32, 9.0, 0.0, 200.0, "A", "SITL battery: current at hover"),
    ParamDef("BAT_LOW_THR", MAV_PARAM_TYPE_REAL32, 0.15, 0.12, 0.5, "", "low battery level (fraction)"),
    ParamDef("BAT_CRIT_THR", MAV_PARAM_TYPE_REAL32, 0.07, 0.05, 0.25, "", "critical battery level (fraction)"),
    ParamDef("BAT_EMERGEN_THR", MAV_PARAM_TYPE_REAL32, 0.05, 0.03, 0.1, "",
             "emergency battery level (fraction)"),
    ParamDef("COM_LOW_BAT_ACT", MAV_PARAM_TYPE_INT32, 0, 0, 3, "", "low battery action (at the critical level)",
             values={0: "Warning", 2: "Land", 3: "Return at critical level, land at emergency level"}),
    ParamDef("SIM_OF_WAIT", MAV_PARAM_TYPE_INT32, 0, 0, 1, "",
             "SITL: simulated time waits for the offboard setpoint stream (docs/sitl.md); a script sets 1 before "
             "it streams and 0 when it is done", values={0: "Off (PX4: the vehicle waits for no one)", 1: "Wait"}),
    # PX4's failure injection switch (fc.failure_injection, docs/faults.md): MAV_CMD_INJECT_FAILURE is DENIED at 0.
    ParamDef("SYS_FAILURE_EN", MAV_PARAM_TYPE_INT32, 0, 0, 1, "", "failure injection (MAV_CMD_INJECT_FAILURE)",
             values={0: "Disabled", 1: "Enabled"}),
    ParamDef("SIM_MOT_LOSS", MAV_PARAM_TYPE_REAL32, 0.25, 0.0, 1.0, "",
             "SITL: an injected motor failure of type wrong loses this fraction of the rotor's thrust (no PX4 "
             "parameter)"),
)

#: Every parameter in protocol order: ``param_index`` is the position here.
ALL_PARAMS: tuple[ParamDef, ...] = CONFIG_PARAMS + FAILSAFE_PARAMS

_ADAPTER = TypeAdapter(FcConfig)


def _check_table(table: Sequence[ParamDef]) -> None:
    seen: set[str] = set()
    for d in table:
        if not 0 < len(d.name) <= NAME_LEN or not d.name.isascii() or d.name in seen:
            raise ValueError(f"parameter name {d.name!r} is empty, too long, not ASCII or repeated")
        seen.add(d.name)


_check_table(ALL_PARAMS)


# ---- the store -----------------------------------------------------------------------------------------------
class ParamStore:
    """Current values of :data:`ALL_PARAMS` (by default); ``version`` counts accepted changes."""

    def __init__(self, config: FcConfig | None = None, table: Sequence[ParamDef] = ALL_PARAMS) -> None:
        self.table: tuple[ParamDef, ...] = tuple(table)
        self._index = {d.name: i for i, d in enumerate(self.table)}
        self._values: dict[str, Value] = {d.name: d.default for d in self.table}
        self.version = 0
        # What the table does not cover (a leaf in UNNAMED) keeps the value of the config given here.
        self._base: dict[str, Any] = _ADAPTER.dump_python(config if config is not None else FcConfig())
        if config is not None:
            self._values.update(self._from_config(config))

    # ---- lookup ------------------------------------------------------------------------------------------
    @property
    def count(self) -> int:
        return len(self.table)

    def index_of(self, name: str) -> int | None:
        return self._index.get(name)

    def definition(self, name: str) -> ParamDef:
        i = self._index.get(name)
        if i is None:
            raise KeyError(f"unknown parameter {name!r}")
        return self.table[i]

    def __contains__(self, name: object) -> bool:
        return name in self._index

    def get(self, name: str) -> Value:
        """The current value (float for REAL32, int for INT32); ``KeyError`` for an unknown name."""
        try:
            return self._values[name]
        except KeyError:
            raise KeyError(f"unknown parameter {name!r}") from None

    def values(self) -> dict[str, Value]:
        return dict(self._values)

    # ---- changes -----------------------------------------------------------------------------------------
    def set(self, name: str, value: Any) -> tuple[bool, str]:
        """Apply one value: ``(True, "")``, or ``(False, reason)`` with the old value kept."""
        i = self._index.get(name)
        if i is None:
            return False, f"unknown parameter {name}"
        d = self.table[i]
        checked, reason = d.check(value)
        if checked is None:
            return False, reason
        if checked == self._values[name] and type(checked) is type(self._values[name]):
            return True, ""
        candidate = {**self._values, name: checked}
        if d.path is not None:
            reason = self._validate(candidate, d)
            if reason:
                return False, reason
        self._values = candidate
        self.version += 1
        return True, ""

    def update(self, values: Mapping[str, Any], *, source: str = "parameters") -> list[str]:
        """Apply several values at once, all or nothing; ``ParamError`` (one line per problem) otherwise.
        Returns the names whose value changed."""
        problems: list[str] = []
        candidate = dict(self._values)
        for name, value in values.items():
            i = self._index.get(str(name))
            if i is None:
                problems.append(f"{source}: unknown parameter {name!r}")
                continue
            d = self.table[i]
            checked, reason = d.check(value)
            if checked is None:
                problems.append(f"{source}: {reason}")
            else:
                candidate[d.name] = checked
        if not problems:
            reason = self._validate(candidate, None)
            if reason:
                problems.append(f"{source}: {reason}")
        if problems:
            raise ParamError("\n".join(problems))
        changed = [n for n, v in candidate.items() if v != self._values[n] or type(v) is not type(self._values[n])]
        if changed:
            self._values = candidate
            self.version += 1
        return changed

    def reset(self) -> list[str]:
        """Every parameter back to its default; returns the names that changed."""
        return self.update({d.name: d.default for d in self.table}, source="defaults")

    # ---- FcConfig ----------------------------------------------------------------------------------------
    def to_config(self) -> FcConfig:
        """The validated FcConfig of the current values."""
        return _ADAPTER.validate_python(self._config_dict(self._values))

    def _config_dict(self, values: Mapping[str, Value]) -> dict[str, Any]:
        tree = {k: {f: list(v) if isinstance(v, tuple) else v for f, v in sec.items()}
                for k, sec in self._base.items()}
        for d in self.table:
            if d._section is None or d._field is None:
                continue
            v = d.config_value(values[d.name])
            if d._element is None:
                tree[d._section][d._field] = v
            else:
                tree[d._section][d._field][d._element] = v
        return {k: {f: tuple(v) if isinstance(v, list) else v for f, v in sec.items()} for k, sec in tree.items()}

    def _validate(self, values: Mapping[str, Value], changed: ParamDef | None) -> str:
        try:
            _ADAPTER.validate_python(self._config_dict(values))
        except ValidationError as exc:
            msg = exc.errors()[0]["msg"].removeprefix("Value error, ")
            return f"{changed.name} {values[changed.name]:g}: {msg}" if changed is not None else msg
        return ""

    def _from_config(self, config: FcConfig) -> dict[str, Value]:
        out: dict[str, Value] = {}
        for d in self.table:
            if d._section is None or d._field is None:
                continue
            v = getattr(getattr(config, d._section), d._field)
            if d._element is not None:
                v = v[d._element]
            if d._labels is not None:
                v = d._labels.index(v)
            out[d.name] = int(v) if d.is_int else float(v)
        return out

    # ---- files -------------------------------------------------------------------------------------------
    def save_yaml(self, path: str | Path) -> None:
        """Write every value as ``NAME: value`` (table order), atomically."""
        path = Path(path)
        body = yaml.safe_dump(self.values(), sort_keys=False, default_flow_style=False)
        text = "# fc parameters (fc/params.py), NAME: value; load with sitl-fc --params FILE\n" + body
        tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
        tmp.write_text(text, encoding="utf-8")
        os.replace(tmp, path)

    def load_yaml(self, path: str | Path) -> list[str]:
        """Lay a ``NAME: value`` file over the current values (all or nothing); returns the changed names."""
        try:
            data = yaml.safe_load(Path(path).read_text(encoding="utf-8"))
        except (OSError, yaml.YAMLError) as exc:
            raise ParamError(f"{path}: cannot read parameters: {exc}") from exc
        if data is None:
            return []
        if not isinstance(data, dict):
            raise ParamError(f"{path}: top level must be a mapping NAME: value, got {type(data).__name__}")
        return self.update(data, source=str(path))


# ---- wire encoding -------------------------------------------------------------------------------------------
_F32 = struct.Struct("<f")
_I32 = struct.Struct("<i")
_U32 = struct.Struct("<I")


def value_to_wire(d: ParamDef, value: Value) -> float:
    """The ``param_value`` field: REAL32 as is, INT32 bytewise (int32 bytes read as float32, PX4)."""
    if d.is_int:
        return _F32.unpack(_I32.pack(int(value)))[0]
    return float(value)


def value_from_wire(raw: float, param_type: int) -> Value | None:
    """A ``param_value`` as its declared ``param_type`` says: REAL32 numerically (shortest decimal that is the same
    float32), integer types bytewise. None for a type we do not take (64-bit, REAL64) or a REAL32 that does
    not fit a float32."""
    if param_type == MAV_PARAM_TYPE_REAL32:
        try:
            bits = _F32.pack(raw)
        except (OverflowError, struct.error):
            return None
        f = _F32.unpack(bits)[0]
        if not math.isfinite(f):
            return f
        for digits in range(6, 10):
            text = f"{f:.{digits}g}"
            if _F32.pack(float(text)) == bits:
                return float(text)
        return f
    try:
        bits = _F32.pack(raw)
    except (OverflowError, struct.error):
        return None
    word = _U32.unpack(bits)[0]
    if param_type == MAV_PARAM_TYPE_INT32:
        return _I32.unpack(bits)[0]
    if param_type == MAV_PARAM_TYPE_UINT32:
        return word
    if param_type == MAV_PARAM_TYPE_UINT16:
        return word & 0xFFFF
    if param_type == MAV_PARAM_TYPE_INT16:
        return (word & 0xFFFF) - ((word & 0x8000) << 1)
    if param_type == MAV_PARAM_TYPE_UINT8:
        return word & 0xFF
    if param_type == MAV_PARAM_TYPE_INT8:
        return (word & 0xFF) - ((word & 0x80) << 1)
    return None


def _param_id(name: str) -> bytes:
    """Null-padded 16 bytes (no terminator when exactly 16 characters)."""
    return name.encode("ascii")[:NAME_LEN].ljust(NAME_LEN, b"\0")


# ---- the protocol --------------------------------------------------------------------------------------------
MSG_ID_PARAM_REQUEST_READ = 20
MSG_ID_PARAM_REQUEST_LIST = 21
MSG_ID_PARAM_SET = 23
#: PARAM_VALUE messages per burst of a list stream, per link.
LIST_BURST = 10
#: Wall time between two bursts of a list stream.
LIST_PERIOD_S = 0.002
#: PX4's parameter-set hash: read by name it is answered with the hash (:func:`hash_check`); set, it stops a
#: list stream (the GCS has the list cached).
HASH_CHECK = "_HASH_CHECK"


def crc32_part(data: bytes, crc: int = 0) -> int:
    """NuttX's ``crc32part`` (PX4's and QGC's ``QGC::crc32``; PX4's MAVLink FTP CalcFileCRC32): CRC-32's
    reflected table update with no initial or final inversion, i.e. zlib's CRC-32 with both inversions undone."""
    return zlib.crc32(data, crc ^ 0xFFFFFFFF) ^ 0xFFFFFFFF


def hash_check(store: ParamStore) -> int:
    """PX4's ``param_hash_check``: the CRC over every parameter in name order (PX4's table is sorted; QGC walks
    its cache's QMap, sorted too) of its name's bytes and its 4 value bytes (int32 or float32, little-endian).
    QGC computes the same over its cache and, if equal, uses the cache instead of downloading the list."""
    crc = 0
    for d in sorted(store.table, key=lambda d: d.name.encode("ascii")):
        value = store.get(d.name)
        crc = crc32_part(d.name.encode("ascii"), crc)
        crc = crc32_part(_I32.pack(int(value)) if d.is_int else _F32.pack(float(value)), crc)
    return crc

_PARAM_VALUE = get_layout("PARAM_VALUE")


class _Link(Protocol):
    """What the server needs of a GCS link: its encoder (``outbox.encoder``) and ``send``."""

    @property
    def outbox(self) -> Any: ...

    def send(self, data: bytes) -> None: ...


class ParamOutcome(NamedTuple):
    """What a request did: ``changed`` names (the caller reconfigures), ``text`` for a STATUSTEXT."""

    changed: tuple[str, ...] = ()
    text: str | None = None


class ParamServer:
    """The parameter protocol over a :class:`ParamStore`, for any number of links."""

    def __init__(self, store: ParamStore) -> None:
        self.store = store
        self._streams: dict[Any, deque[int]] = {}
        self._next_burst = 0.0
        self.sent = 0

    @property
    def streaming(self) -> bool:
        return bool(self._streams)

    def param_value(self, encoder: Encoder, index: int) -> bytes:
        store = self.store
        d = store.table[index]
        payload = _PARAM_VALUE.pack_fields(_param_id(d.name), value_to_wire(d, store.get(d.name)), d.type,
                                           store.count, index)
        return encoder.encode_payload(_PARAM_VALUE.msg_id, payload)

    def _send(self, link: _Link, index: int) -> None:
        link.send(self.param_value(link.outbox.encoder, index))
        self.sent += 1

    # ---- requests ----------------------------------------------------------------------------------------
    def request_list(self, link: _Link) -> None:
        """Stream every parameter on ``link`` from index 0 (restarts a stream in progress)."""
        self._streams[link] = deque(range(self.store.count))

    def queue(self, link: _Link, indexes: Iterable[int]) -> None:
        """Add parameters to ``link``'s stream (e.g. the ones a file load changed)."""
        stream = self._streams.setdefault(link, deque())
        for i in indexes:
            if i not in stream:
                stream.append(i)

    def read(self, link: _Link, name: str, index: int) -> ParamOutcome:
        """PARAM_REQUEST_READ: by index if ``index >= 0``, else by name. Unknown: no answer, a text."""
        store = self.store
        if index >= 0:
            if index >= store.count:
                return ParamOutcome(text=f"unknown param index {index}")
        else:
            if name == HASH_CHECK:  # PX4: a PARAM_VALUE of type UINT32, index -1, the hash's bytes as the value
                payload = _PARAM_VALUE.pack_fields(_param_id(HASH_CHECK), 0.0, MAV_PARAM_TYPE_UINT32, store.count,
                                                   0xFFFF)  # PX4's -1 in the uint16
                # param_value leads the wire order: the hash's bytes as they are (through a Python float a
                # signalling-NaN pattern would come back quieted).
                payload = _U32.pack(hash_check(store)) + payload[4:]
                link.send(link.outbox.encoder.encode_payload(_PARAM_VALUE.msg_id, payload))
                self.sent += 1
                return ParamOutcome()
            found = store.index_of(name)
            if found is None:
                return ParamOutcome(text=f"unknown param {name}")
            index = found
        self._send(link, index)
        return ParamOutcome()

    def set(self, links: Iterable[_Link], name: str, raw: float, param_type: int, *,
            armed: bool = False) -> ParamOutcome:
        """PARAM_SET: apply, then PARAM_VALUE with the current value on every link (new, or old if refused).
        While ``armed``, a parameter of :func:`disarmed_only` is refused."""
        store = self.store
        if name == HASH_CHECK:  # PX4: the GCS has the list cached, stop streaming
            self._streams.clear()
            return ParamOutcome()
        index = store.index_of(name)
        if index is None:
            return ParamOutcome(text=f"unknown param {name}")
        value = value_from_wire(raw, param_type)
        if value is None:
            ok, reason = False, f"{name}: param_type {param_type} not supported"
        elif armed and disarmed_only(name):
            ok, reason = False, f"{name}: only while disarmed"
        else:
            before = store.version
            ok, reason = store.set(name, value)
            ok = ok and store.version != before
        for link in links:
            self._send(link, index)
        return ParamOutcome(changed=(name,) if ok else (), text=reason or None)

    # ---- pacing ------------------------------------------------------------------------------------------
    def pump(self, now: float) -> float:
        """Send the next burst of every stream if due; return the seconds until the next one (inf when idle)."""
        if not self._streams:
            return math.inf
        if now < self._next_burst:
            return self._next_burst - now
        for link, stream in list(self._streams.items()):
            for _ in range(min(LIST_BURST, len(stream))):
                self._send(link, stream.popleft())
            if not stream:
                del self._streams[link]
        self._next_burst = now + LIST_PERIOD_S
        return LIST_PERIOD_S if self._streams else math.inf


def disarmed_only(name: str) -> bool:
    """The parameters a PARAM_SET changes only while disarmed: the allocation's rotor count and geometry
    (``CA_ROTOR*``). The count decides what fc sends on the plant link (rotor commands or virtual inputs, which
    the world refuses if it takes the other: the lockstep would stall in flight), the geometry the matrix the
    rotors are flown with. PX4's control allocator takes them in flight (docs/faults.md)."""
    return name.startswith("CA_ROTOR")


# ---- MAV_CMD_PREFLIGHT_STORAGE -------------------------------------------------------------------------------
MAV_CMD_PREFLIGHT_STORAGE = 245
STORAGE_READ = 0
STORAGE_WRITE = 1
STORAGE_RESET_CONFIG = 2
STORAGE_RESET_ALL = 4


class StorageOutcome(NamedTuple):
    """The COMMAND_ACK result, a text for a STATUSTEXT, the names a read or reset changed."""

    result: int
    text: str | None = None
    changed: tuple[str, ...] = ()


def storage_command(store: ParamStore, action: float, *, load_path: Path | None,
                    save_path: Path | None, armed: bool = False) -> StorageOutcome:
    """MAV_CMD_PREFLIGHT_STORAGE param1: 0 reads the parameter file (``save_path`` if it exists, else
    ``load_path``), 1 writes ``save_path``, 2 or 4 resets every parameter to its default. No file configured:
    DENIED; a file that fails: FAILED (nothing changed); other param1 values: UNSUPPORTED. While ``armed``:
    TEMPORARILY_REJECTED, whatever param1 (PX4's Commander rejects the command while armed)."""
    if armed:
        return StorageOutcome(MAV_RESULT_TEMPORARILY_REJECTED, "Param storage denied: armed")
    code = round(action) if isinstance(action, (int, float)) and math.isfinite(action) else None
    if code == STORAGE_READ:
        source = save_path if save_path is not None and save_path.exists() else load_path
        if source is None:
            return StorageOutcome(MAV_RESULT_DENIED, "Param load denied: no parameter file")
        try:
            changed = store.load_yaml(source)
        except ParamError as exc:
            return StorageOutcome(MAV_RESULT_FAILED, f"Param load failed: {str(exc).splitlines()[0]}")
        return StorageOutcome(MAV_RESULT_ACCEPTED, f"Params loaded ({len(changed)} changed)", tuple(changed))
    if code == STORAGE_WRITE:
        if save_path is None:
            return StorageOutcome(MAV_RESULT_DENIED, "Param save denied: no --params-save file")
        try:
            store.save_yaml(save_path)
        except OSError as exc:
            return StorageOutcome(MAV_RESULT_FAILED, f"Param save failed: {exc.strerror or exc}")
        return StorageOutcome(MAV_RESULT_ACCEPTED, "Params saved")
    if code in (STORAGE_RESET_CONFIG, STORAGE_RESET_ALL):
        changed = store.reset()
        return StorageOutcome(MAV_RESULT_ACCEPTED, f"Params reset to defaults ({len(changed)} changed)",
                              tuple(changed))
    return StorageOutcome(MAV_RESULT_UNSUPPORTED)


def describe_table(table: Sequence[ParamDef] = ALL_PARAMS) -> str:
    """A readable listing: name, type, default, range, unit, description."""
    lines = []
    for i, d in enumerate(table):
        kind = "INT32" if d.is_int else "REAL32"
        lines.append(f"{i:3d} {d.name:<16} {kind:<6} {d.default!s:>10} {d.range_text():<24} {d.unit:<10} "
                     f"{d.description}")
    return "\n".join(lines)

