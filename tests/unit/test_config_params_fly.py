"""Every parameter of the configuration table changes what the cascade commands (it is flown, not only stored)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from reference.cascade import update as cascade_update

from fc.config import FcConfig
from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.params import CONFIG_PARAMS, ParamDef, ParamStore


def _changed_value(p: ParamDef) -> float | int:
    if p.name in CHANGED:
        return CHANGED[p.name]
    if p.values is not None:
        return next(v for v in p.values if v != p.default and (p.refused is None or v not in p.refused))
    if p.divides is not None:
        return next(v for v in range(int(p.default) + 1, int(p.max) + 1) if p.divides % v == 0)
    if p.is_int:
        return int(p.default) + 1 if p.default < p.max else int(p.default) - 1
    base = float(p.default)
    if p.name.startswith("LIM_"):  # a limit flies only where it binds
        return max(base * 0.001, float(p.min) * 1.01 if p.min_exclusive else float(p.min))
    value = base * 1.5 if base != 0.0 else 0.05
    return value if value < float(p.max) else base * 0.5


def _flight(config: FcConfig, ticks: int = 600, speed: float = 1.0, turning: bool = False) -> np.ndarray:
    """The commands before and after saturation: 600 ms of the cascade at 1 kHz, tilted, drifting and yawed,
    towards an offset setpoint."""
    cascade = Cascade(config)
    sp = Setpoint(pos=(0.6, -0.4, 1.2), yaw_rad=0.3)
    out = np.empty((ticks, 8))
    for k in range(ticks):
        t_s = k * 1e-3
        wave = math.sin(7.0 * t_s)  # every channel's measurement moves, so every filter sees a signal
        meas = Measurement((0.1 * t_s + 0.01 * wave, 0.05 - 0.02 * wave, 0.2 * t_s),
                           (0.1 * speed, 0.07 * wave * speed, 0.2 * speed),
                           (0.08 * math.cos(3.0 * t_s), -0.05 + 0.03 * wave, 0.1 + 0.2 * t_s), (0.3, -0.2, 0.2))
        if turning:  # a reference whose acceleration turns (its tilt has an acceleration to feed forward)
            sp = Setpoint(pos=(0.6, -0.4, 1.2), acc=(2.0 * math.cos(3.0 * t_s), 2.0 * math.sin(3.0 * t_s), 0.0),
                          yaw_rad=0.3)
        cascade_update(cascade, k * 1000, meas, sp)
        out[k] = cascade.u_raw + cascade.u_clip  # the law, and what leaves the saturation
    return out


# Parameters that act only when another one selects them: flown with that one set, against the same base.
DEPENDS: dict[str, dict[str, float]] = {
    "ESO_TAU": {"ESO_OUT": 1},
    "ATT_FF_SRC": {"ATT_FF": 1},
    "ATT_FF_ACC": {"ATT_FF": 1, "ATT_FF_SRC": 1},
    # the hover thrust estimator's parameters, without z compensation (which would wind up against a measurement that
    # does not follow the thrust, and the estimate with it to its bound) and, for its speed thresholds, the flight
    # ten times faster (above the lowest threshold)
    **{p.name: {"MPC_USE_HTE": 1, "ESO_K_Z": 0.0} for p in CONFIG_PARAMS if p.name.startswith("HTE_")},
    **{p.name: {"CA_ROTOR_COUNT": 4} for p in CONFIG_PARAMS if p.name.startswith("CA_ROTOR") and p.name[8].isdigit()},
}
CHANGED: dict[str, float] = {"CA_ROTOR_COUNT": 4,  # 0 (virtual inputs) or 4 (quad X)
                             "HTE_VXY_THR": 1.0, "HTE_VZ_THR": 1.0, "HTE_THR_RANGE": 0.1, "HTE_ACC_GATE": 1.0}


def _base(name: str) -> np.ndarray:
    store = ParamStore()
    for other, needed in DEPENDS.get(name, {}).items():
        assert store.set(other, needed) == (True, "")
    return _flight(store.to_config(), *_how(name))


def _how(name: str) -> tuple[int, float, bool]:
    """Ticks, speed and a turning reference: the hover thrust estimator's scale acts once its estimate has been
    valid for 2 s (PX4), so its parameters fly 3 s; its speed thresholds act above 1 m/s; the tilt acceleration
    fed forward needs a reference whose tilt accelerates."""
    ticks = 3000 if name.startswith(("HTE_", "MPC_USE_HTE")) else 600
    return ticks, (10.0 if name in ("HTE_VXY_THR", "HTE_VZ_THR") else 1.0), name == "ATT_FF_ACC"


@pytest.mark.parametrize("param", CONFIG_PARAMS, ids=[p.name for p in CONFIG_PARAMS])
def test_parameter_changes_the_commands(param: ParamDef) -> None:
    store = ParamStore()
    for name, needed in DEPENDS.get(param.name, {}).items():
        assert store.set(name, needed) == (True, "")
    value = _changed_value(param)
    ok, why = store.set(param.name, value)
    assert ok, why
    diff = np.max(np.abs(_flight(store.to_config(), *_how(param.name)) - _base(param.name)))
    assert diff > 1e-6, f"{param.name} = {value} (default {param.default}) changes nothing the cascade commands"
