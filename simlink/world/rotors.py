"""The rotor-level vehicle: four rotors' commands -> the paper's virtual inputs, each rotor's effectiveness.

With ``world.rotors.enabled`` the plant is an X quadrotor (``sitl_common.rotors``: PX4's numbering, positions
from the vehicle's arm length at 45 degrees, spin directions): fc sends four commands in [0, 1]; per physics
step each is clipped to [0, 1] and lagged (``simlink.world.actuators.lag_step``, ``actuators.tau_s[i]`` of rotor
i), and rotor i delivers the thrust ``eff_i clip(a_i, 0, 1) T_max``; the virtual inputs are ``B`` (the
effectiveness, ``sitl_common.rotors.effectiveness`` of the true vehicle) times those fractions, then the mass /
inertia mismatch. No ``u_M tanh``: the rotors' limits are the saturation. With no rotor at a limit this is the
virtual-input model before Eq. 3 (``B B^-1 u = u``; the lag is linear).

``eff`` (``simlink.world.kernel.S_EFF``, one per rotor, 1 = healthy) is world state: a fault is one value.
``scheduled_fault`` applies the scenario's ``rotors.fault`` at its case time, inside the world's exchange (one
implementation for SITL, in-process and the batch engine); ``set_effectiveness`` is the entry point for anything
else that fails a rotor (MAV_CMD_INJECT_FAILURE motor off = 0, wrong = 1 - loss; ``World.set_rotor_effectiveness``
calls it). Plain float math (``simlink.world.kernel`` compiles it in); numpy only.
"""

from __future__ import annotations

import numpy as np

from simlink.plant import VehicleParams
from simlink.world.config import RotorsConfig
from sitl_common.rotors import effectiveness, quad_x_geometry

__all__ = ["rotor_effectiveness", "rotor_inputs", "scheduled_fault", "set_effectiveness"]


def rotor_effectiveness(params: VehicleParams, rotors: RotorsConfig) -> np.ndarray:
    """``B`` (4 x 4) of the configured vehicle: virtual inputs per unit command of each rotor (before mismatch)."""
    px, py, km = quad_x_geometry(params.arm_length_m, rotors.yaw_moment_m)
    return effectiveness(px_m=px, py_m=py, km_m=km, thrust_max_n=params.mass_kg * params.thrust_max_mps2 / 4.0,
                         mass_kg=params.mass_kg,
                         inertia_kgm2=(params.inertia_x_kgm2, params.inertia_y_kgm2, params.inertia_z_kgm2))


def rotor_inputs(act, eff, b, scale, applied):
    """The virtual inputs the rotors' lagged commands ``act`` deliver at effectiveness ``eff`` into ``applied``:
    ``scale_j sum_i B[j, i] eff_i clip(act_i, 0, 1)`` (``b`` flat, row-major; ``scale`` the mismatch)."""
    f0 = eff[0] * min(max(act[0], 0.0), 1.0)
    f1 = eff[1] * min(max(act[1], 0.0), 1.0)
    f2 = eff[2] * min(max(act[2], 0.0), 1.0)
    f3 = eff[3] * min(max(act[3], 0.0), 1.0)
    for j in range(4):
        r = 4 * j
        applied[j] = (b[r] * f0 + b[r + 1] * f1 + b[r + 2] * f2 + b[r + 3] * f3) * scale[j]


def set_effectiveness(eff, rotor, value):
    """Rotor ``rotor``'s effectiveness (``eff`` the world's four) to ``value`` in [0, 1]: 0 off, 1 healthy."""
    eff[rotor] = min(max(value, 0.0), 1.0)


def scheduled_fault(eff, fault, t_us):
    """The scenario's fault (``fault`` = rotor, loss, onset in us, done flag) once case time ``t_us`` reaches its
    onset: rotor ``fault[0]``'s effectiveness becomes ``1 - loss``, once (a later change stays)."""
    if fault[3] == 0.0 and fault[1] > 0.0 and t_us >= fault[2]:
        set_effectiveness(eff, int(fault[0]), 1.0 - fault[1])
        fault[3] = 1.0
