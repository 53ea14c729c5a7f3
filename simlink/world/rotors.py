"""The rotor-level vehicle: four rotors' commands -> the paper's virtual inputs, each rotor's effectiveness.

With ``world.rotors.enabled`` the plant is an X quadrotor (``sitl_common.rotors``: PX4's numbering, positions
from the vehicle's arm length at 45 degrees, spin directions): fc sends four commands in [0, 1]; per physics
step each is clipped to [0, 1] and lagged (``simlink.world.actuators.lag_step``, ``actuators.tau_s[i]`` of rotor
i), and rotor i delivers the thrust ``eff_i clip(a_i, 0, 1) T_max``; the virtual inputs are ``B`` (the
effectiveness, ``sitl_common.rotors.effectiveness`` of the true vehicle) times those fractions, then the mass /
inertia mismatch. No ``u_M tanh``: the rotors' limits are the saturation. With no rotor at a limit this is the
virtual-input model before Eq. 3 (``B B^-1 u = u``; the lag is linear).

``eff`` (``simlink.world.kernel.S_EFF``, one per rotor, 1 = healthy) is world state: a fault is one value.
So is ``stuck`` (``S_STUCK``, one per rotor): negative, the rotor follows its command; else the command it
holds whatever fc sends (:func:`rotor_command`), set to the rotor's delivered command at the failure's onset
(:func:`stick`), so its thrust stays what it was. ``scheduled_fault`` applies the scenario's ``rotors.fault``
at its case time, inside the world's exchange (one implementation for SITL, in-process and the batch engine);
``set_effectiveness`` and ``stick`` are the entry points for anything else that fails a rotor
(MAV_CMD_INJECT_FAILURE motor off: effectiveness 0, wrong: 1 - loss, stuck: :func:`stick`; ``World`` calls
them). Plain float math (``simlink.world.kernel`` compiles it in); numpy only.
"""

from __future__ import annotations

import numpy as np

from simlink.plant import VehicleParams
from simlink.world.config import RotorsConfig
from sitl_common.rotors import effectiveness, quad_x_geometry

__all__ = ["rotor_command", "rotor_effectiveness", "rotor_inputs", "scheduled_fault", "set_effectiveness", "stick"]

FREE = -1.0  # ``stuck``: the rotor follows its command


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


def rotor_command(command, stuck):
    """What rotor's lag is driven to: fc's ``command`` clipped to [0, 1], or the ``stuck`` one (>= 0)."""
    if stuck >= 0.0:
        return stuck
    return min(max(command, 0.0), 1.0)


def stick(stuck, act, rotor):
    """Rotor ``rotor`` stuck (``stuck`` the world's four): it holds its delivered command ``act[rotor]`` (clipped
    to [0, 1]) from now on; :data:`FREE` again releases it."""
    stuck[rotor] = min(max(act[rotor], 0.0), 1.0)


def scheduled_fault(eff, stuck, act, fault, t_us):
    """The scenario's fault (``fault`` = rotor, loss, onset in us, done flag, stuck flag) once case time ``t_us``
    reaches its onset: rotor ``fault[0]``'s effectiveness becomes ``1 - loss`` and, with the stuck flag, the
    rotor holds its command (:func:`stick`); once (a later change stays)."""
    if fault[3] == 0.0 and (fault[1] > 0.0 or fault[4] != 0.0) and t_us >= fault[2]:
        rotor = int(fault[0])
        set_effectiveness(eff, rotor, 1.0 - fault[1])
        if fault[4] != 0.0:
            stick(stuck, act, rotor)
        fault[3] = 1.0
