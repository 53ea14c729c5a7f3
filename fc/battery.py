"""A simple battery model (no I/O, no clock): what BATTERY_STATUS and SYS_STATUS report and what the
low-battery failsafe (``COM_LOW_BAT_ACT``) acts on.

The current drawn follows the thrust: ``I = BAT_I_IDLE + BAT_I_HOVER * (T / T_hover)^1.5`` (momentum theory:
rotor power ~ thrust^1.5); the charge used is its integral over simulated time; the remaining fraction is
``1 - used / BAT1_CAPACITY``. The terminal voltage is ``n_cells * (V_empty + (V_charged - V_empty) * remaining)
- I * R`` (an open-circuit voltage linear in the charge, sagging with the current through the pack's internal
resistance). PX4's names where they exist: ``BAT1_CAPACITY`` (mAh), ``BAT1_N_CELLS``, ``BAT1_V_EMPTY``,
``BAT1_V_CHARGED`` (V per cell), ``BAT1_R_INTERNAL`` (ohm), ``BAT_LOW_THR``, ``BAT_CRIT_THR``,
``BAT_EMERGEN_THR``.
"""

from __future__ import annotations

from collections.abc import Mapping

from fc.params import FAILSAFE_PARAMS

#: The model's parameters (defaults, units and ranges in fc.params, the one table).
BATTERY_NAMES = ("BAT1_CAPACITY", "BAT1_N_CELLS", "BAT1_V_EMPTY", "BAT1_V_CHARGED", "BAT1_R_INTERNAL", "BAT_I_IDLE",
                 "BAT_I_HOVER", "BAT_LOW_THR", "BAT_CRIT_THR", "BAT_EMERGEN_THR")
BATTERY_DEFAULTS: dict[str, float] = {d.name: float(d.default) for d in FAILSAFE_PARAMS if d.name in BATTERY_NAMES}

# Warning levels (MAV_BATTERY_CHARGE_STATE); UNHEALTHY: the pack is disconnected (an injected failure)
OK, LOW, CRITICAL, EMERGENCY, UNHEALTHY = 1, 2, 3, 4, 6
# The injected failure in force (FAILURE_TYPE, fc.failure_injection): none, disconnected, reading wrong
FAULT_NONE, FAULT_OFF, FAULT_WRONG = 0, 1, 4
#: A wrong pack reads this far below BAT_CRIT_THR (PX4's failure injection: "just below the threshold").
WRONG_MARGIN = 0.01


class Battery:
    """``update(t_us, thrust_ratio)`` integrates; ``voltage_v``, ``current_a``, ``used_mah``, ``remaining``."""

    def __init__(self, params: Mapping[str, float]) -> None:
        self.p = params
        self.reset()

    def reset(self) -> None:
        self.fault = FAULT_NONE
        self.used_mah = 0.0
        self.current_a = self.p["BAT_I_IDLE"]
        self._t_us: int | None = None

    @property
    def remaining(self) -> float:
        """The remaining fraction the pack reports (a wrong one: just below BAT_CRIT_THR, if not lower)."""
        left = max(0.0, 1.0 - self.used_mah / self.p["BAT1_CAPACITY"])
        if self.fault == FAULT_WRONG:
            return min(left, self.p["BAT_CRIT_THR"] - WRONG_MARGIN)
        return left

    @property
    def voltage_v(self) -> float:
        return self._voltage_v(self.remaining)

    @property
    def level(self) -> int:
        return self._level(self.remaining)

    def reading(self) -> tuple[float, float, int]:
        """(``remaining``, ``voltage_v``, ``level``) at once: the remaining fraction computed once (the status
        snapshot's)."""
        r = self.remaining
        return r, self._voltage_v(r), self._level(r)

    def _voltage_v(self, remaining: float) -> float:
        p = self.p
        ocv = p["BAT1_V_EMPTY"] + (p["BAT1_V_CHARGED"] - p["BAT1_V_EMPTY"]) * remaining
        return max(0.0, p["BAT1_N_CELLS"] * ocv - self.current_a * p["BAT1_R_INTERNAL"])

    def _level(self, r: float) -> int:
        if self.fault == FAULT_OFF:
            return UNHEALTHY
        p = self.p
        if r <= p["BAT_EMERGEN_THR"]:
            return EMERGENCY
        if r <= p["BAT_CRIT_THR"]:
            return CRITICAL
        if r <= p["BAT_LOW_THR"]:
            return LOW
        return OK

    def update(self, t_us: int, thrust_ratio: float) -> None:
        """``thrust_ratio``: the thrust commanded over hover thrust (0 disarmed)."""
        last, self._t_us = self._t_us, t_us
        p = self.p
        self.current_a = p["BAT_I_IDLE"] + p["BAT_I_HOVER"] * max(0.0, thrust_ratio) ** 1.5
        if last is not None and t_us > last:
            self.used_mah += self.current_a * (t_us - last) * 1e-6 / 3.6
