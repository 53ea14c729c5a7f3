"""Position loop: the PD law with feed-forward of Eq. 19 and the inversion of the virtual inputs (Eq. 13).

Pure functions of plain floats, paper frame (ENU, z up). Units: m, m/s, m/s^2, rad. The ``*_core`` functions
hold the math with positional arguments so ``fc.control.kernel`` can compile it (numba); the keyword-only
functions are the readable interface to the same code.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]


def position_pd(
    *,
    pos: Vec3,
    vel: Vec3,
    ref_pos: Vec3,
    ref_vel: Vec3,
    ref_acc: Vec3,
    d_hat: Vec3,
    kp: Vec3,
    kd: Vec3,
    damping_per_s: Vec3,
    gravity_mps2: float,
    k_comp: Vec3,
) -> Vec3:
    """Eq. 19: ``u1 = -kp e - kd e_dot + a_ref + (K/m) v_ref - k d_hat`` (+ g on z). Returns (u1x, u1y, u1z).

    ``vel`` is whatever velocity the loop uses (the ESO's z2, or a measurement for PD alone).
    """
    return position_pd_core(pos, vel, ref_pos, ref_vel, ref_acc, d_hat, kp, kd, damping_per_s, gravity_mps2, k_comp)


def position_pd_core(pos: Vec3, vel: Vec3, ref_pos: Vec3, ref_vel: Vec3, ref_acc: Vec3, d_hat: Vec3, kp: Vec3,
                     kd: Vec3, damping_per_s: Vec3, gravity_mps2: float, k_comp: Vec3) -> Vec3:
    """:func:`position_pd` with positional arguments (compiled by ``fc.control.kernel``)."""
    out = [0.0, 0.0, 0.0]
    for i in range(3):
        out[i] = (
            -kp[i] * (pos[i] - ref_pos[i])
            - kd[i] * (vel[i] - ref_vel[i])
            + ref_acc[i]
            + damping_per_s[i] * ref_vel[i]
            - k_comp[i] * d_hat[i]
        )
    out[2] += gravity_mps2
    return (out[0], out[1], out[2])


def invert_virtual_inputs(u1: Vec3, psi_rad: float, *, tilt_max_rad: float) -> tuple[float, float, float]:
    """Solve Eq. 13 for (U1, phi_d, theta_d) given the current yaw; phi_d, theta_d clamped to the tilt limit.

    ``U1 = |u1|``, ``phi_d = asin((u1x sin psi - u1y cos psi) / U1)``,
    ``theta_d = atan2(u1x cos psi + u1y sin psi, u1z)``. A zero vector gives (0, 0, 0).

    Rotors do not pull downwards: a ``u1z < 0`` (a demand to fall faster than gravity) is taken as 0, so the
    thrust is what the horizontal demand needs and no more. Taken literally it would give a large ``U1`` with
    ``theta_d`` near 180 deg that the tilt limit cuts to 60: a hard push in the wrong direction, and on the ground
    (AUTO.LAND's leash below the vehicle at a high MPC_LAND_SPEED) never the land detector's low thrust.
    """
    return invert_core(u1, psi_rad, tilt_max_rad)


def invert_core(u1: Vec3, psi_rad: float, tilt_max_rad: float) -> tuple[float, float, float]:
    """:func:`invert_virtual_inputs` with positional arguments (compiled by ``fc.control.kernel``)."""
    ux, uy, uz = u1
    uz = max(uz, 0.0)  # no downward thrust (invert_virtual_inputs)
    thrust = math.sqrt(ux * ux + uy * uy + uz * uz)
    if thrust < 1e-9:
        return 0.0, 0.0, 0.0
    sps = math.sin(psi_rad)
    cps = math.cos(psi_rad)
    s = (ux * sps - uy * cps) / thrust
    phi_d = math.asin(min(1.0, max(-1.0, s)))
    theta_d = math.atan2(ux * cps + uy * sps, uz)
    phi_d = min(tilt_max_rad, max(-tilt_max_rad, phi_d))
    theta_d = min(tilt_max_rad, max(-tilt_max_rad, theta_d))
    return thrust, phi_d, theta_d
