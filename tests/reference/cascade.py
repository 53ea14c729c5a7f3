"""The cascade stepped alone, as the tests drive it: ``update(cascade, t_us, meas, sp)`` loads the measurement and
the setpoint and runs the loops due at ``t_us`` through fc's own compiled tick (``fc.exchange.control_tick``:
the exchange's dividers, ``fc.control.kernel.tick``; the cascade's record's land detector steps too)."""

from __future__ import annotations

from fc.control.cascade import Cascade, Measurement, Setpoint
from fc.exchange import control_tick


def update(cascade: Cascade, t_us: int, meas: Measurement, sp: Setpoint) -> tuple[float, float, float, float]:
    """The loops due at ``t_us`` (case time ``t_us``); the normalised controls ``clip(U) / u_M`` (with
    ``allocation.rotor_count`` 4: the four motor commands in 0..1)."""
    cascade.load(meas, sp)
    override = cascade.attitude_override
    thrust, phi_d, theta_d = override if override is not None else (0.0, 0.0, 0.0)
    control_tick(cascade.record, cascade.arrays, t_us, t_us, override is not None, float(thrust), float(phi_d),
                 float(theta_d))
    return cascade.controls
