"""The cascade stepped alone, as the tests drive it: ``update(cascade, t_us, meas, sp)`` loads the measurement and
the setpoint and runs the loops due at ``t_us`` through fc's own tick (``fc.exchange.control_step``, called from
Python: the exchange's dividers, the compiled ``fc.control.kernel.tick``; the cascade's record's land detector
steps too)."""

from __future__ import annotations

from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.exchange import control_step


def update(cascade: Cascade, t_us: int, meas: Measurement, sp: Setpoint) -> tuple[float, float, float, float]:
    """The loops due at ``t_us`` (case time ``t_us``); the normalised controls ``clip(U) / u_M`` (with
    ``allocation.rotor_count`` 4: the four motor commands in 0..1)."""
    cascade.load(meas, sp)
    control_step(cascade.record[0], cascade.arrays, t_us, t_us)
    return cascade.controls
