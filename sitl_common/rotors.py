"""The quadrotor's rotors as both sides of the plant link see them: PX4's numbering, geometry and effectiveness.

With rotors (``world.rotors.enabled`` in simlink, ``allocation.rotor_count = 4`` in fc: docs/sitl.md),
HIL_ACTUATOR_CONTROLS ``controls[0..3]`` are the commands of rotors 0..3 in [0, 1] (thrust ``m_i T_max``), in
PX4's quad X order (airframe ``4001_quad_x``, ``CA_ROTORn_PX/PY/KM``): 0 front right, 1 rear left (both
counter-clockwise seen from above, ``KM > 0``), 2 front left, 3 rear right (clockwise, ``KM < 0``). Positions
are body FRD (x forward, y right), in metres.

``effectiveness`` is the one matrix from rotor commands to the paper's virtual inputs (U1 m/s^2, U2..U4 rad/s^2,
paper frame FLU): fc's allocation inverts it, the plant's rotor model applies it. Thrust along body up; the
roll moment ``-py T``, the FRD pitch and yaw moments ``px T`` and ``km T`` (PX4's ``ActuatorEffectivenessRotors``
with axis (0, 0, -1)), FLU pitch and yaw their negatives. numpy only.
"""

from __future__ import annotations

import math

import numpy as np

__all__ = ["effectiveness", "quad_x_geometry"]


def quad_x_geometry(arm_length_m: float, km_m: float = 0.05) -> tuple[tuple[float, ...], tuple[float, ...],
                                                                       tuple[float, ...]]:
    """PX4's quad X rotor positions and moment ratios for arms of ``arm_length_m`` at 45 degrees:
    ``(px_m, py_m, km_m)`` per rotor 0..3 (body FRD)."""
    a = arm_length_m / math.sqrt(2.0)
    return (a, -a, a, -a), (a, -a, -a, a), (km_m, km_m, -km_m, -km_m)


def effectiveness(*, px_m: tuple[float, ...], py_m: tuple[float, ...], km_m: tuple[float, ...],
                  thrust_max_n: float, mass_kg: float, inertia_kgm2: tuple[float, float, float]) -> np.ndarray:
    """``B`` (4 x 4): the paper-frame virtual inputs (U1 m/s^2, U2..U4 rad/s^2) per unit command of each rotor."""
    ix, iy, iz = inertia_kgm2
    b = np.empty((4, 4))
    for i in range(4):
        b[0, i] = thrust_max_n / mass_kg
        b[1, i] = -py_m[i] * thrust_max_n / ix
        b[2, i] = -px_m[i] * thrust_max_n / iy
        b[3, i] = -km_m[i] * thrust_max_n / iz
    return b
