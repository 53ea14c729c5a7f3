"""The one place that converts between the paper's frame and MAVLink's.

Paper/world frame: ENU (x East, y North, z Up); body FLU (x forward, y left, z up, thrust along +z); attitude
as ZYX Euler angles (phi, theta, psi), ``R = Rz(psi) Ry(theta) Rx(phi)``. MAVLink: local NED, body FRD.

With ``T = [[0,1,0],[1,0,0],[0,0,-1]]`` (ENU -> NED) and ``Tb = diag(1,-1,-1)`` (FLU -> FRD),
``R_ned_frd = T R_enu_flu Tb = Rz(pi/2 - psi) Ry(-theta) Rx(phi)``, so roll_ned = phi, pitch_ned = -theta,
yaw_ned = pi/2 - psi (wrapped). Vectors: ``N = y, E = x, D = -z``. Body rates: ``p_frd = p_flu``,
``q_frd = -q_flu``, ``r_frd = -r_flu``. Pure float math.
"""

from __future__ import annotations

import math

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


def wrap_pi(angle_rad: float) -> float:
    """Wrap to [-pi, pi)."""
    return (angle_rad + math.pi) % (2.0 * math.pi) - math.pi


def enu_to_ned(v: Vec3) -> Vec3:
    """A world vector (position, velocity, acceleration) from ENU to NED."""
    return (v[1], v[0], -v[2])


def ned_to_enu(v: Vec3) -> Vec3:
    """A world vector from NED to ENU (the same swap; its own inverse)."""
    return (v[1], v[0], -v[2])


def yaw_enu_to_ned(psi_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - psi_rad)


def yaw_ned_to_enu(yaw_rad: float) -> float:
    return wrap_pi(math.pi / 2.0 - yaw_rad)


def euler_enu_to_ned(att: Vec3) -> Vec3:
    """(phi, theta, psi) of the paper -> (roll, pitch, yaw) in NED/FRD."""
    return (att[0], -att[1], yaw_enu_to_ned(att[2]))


def euler_ned_to_enu(att: Vec3) -> Vec3:
    """(roll, pitch, yaw) in NED/FRD -> (phi, theta, psi) of the paper."""
    return (att[0], -att[1], yaw_ned_to_enu(att[2]))


def quat_from_euler(roll: float, pitch: float, yaw: float) -> Quat:
    """ZYX Euler -> unit quaternion (w, x, y, z), Hamilton convention (MAVLink's)."""
    cr, sr = math.cos(roll / 2), math.sin(roll / 2)
    cp, sp = math.cos(pitch / 2), math.sin(pitch / 2)
    cy, sy = math.cos(yaw / 2), math.sin(yaw / 2)
    return (
        cr * cp * cy + sr * sp * sy,
        sr * cp * cy - cr * sp * sy,
        cr * sp * cy + sr * cp * sy,
        cr * cp * sy - sr * sp * cy,
    )


def euler_from_quat(q: Quat) -> Vec3:
    """Unit quaternion (w, x, y, z) -> ZYX Euler (roll, pitch, yaw)."""
    w, x, y, z = q
    roll = math.atan2(2.0 * (w * x + y * z), 1.0 - 2.0 * (x * x + y * y))
    pitch = math.asin(max(-1.0, min(1.0, 2.0 * (w * y - z * x))))
    yaw = math.atan2(2.0 * (w * z + x * y), 1.0 - 2.0 * (y * y + z * z))
    return (roll, pitch, yaw)


def body_rates_flu(att: Vec3, euler_rates: Vec3) -> Vec3:
    """Euler-angle rates (phi_dot, theta_dot, psi_dot) -> body rates (FLU) for ``R = Rz Ry Rx``."""
    phi, theta = att[0], att[1]
    dphi, dtheta, dpsi = euler_rates
    sph, cph = math.sin(phi), math.cos(phi)
    sth, cth = math.sin(theta), math.cos(theta)
    return (dphi - dpsi * sth, dtheta * cph + dpsi * sph * cth, -dtheta * sph + dpsi * cph * cth)


def euler_rates_from_body(att: Vec3, rates_flu: Vec3) -> Vec3:
    """Body rates (FLU) -> Euler-angle rates; the inverse of ``body_rates_flu`` (|theta| < 90 deg)."""
    phi, theta = att[0], att[1]
    p, q, r = rates_flu
    sph, cph = math.sin(phi), math.cos(phi)
    tth, cth = math.tan(theta), math.cos(theta)
    return (p + (q * sph + r * cph) * tth, q * cph - r * sph, (q * sph + r * cph) / cth)


def flu_to_frd(v: Vec3) -> Vec3:
    """A body vector from FLU to FRD (its own inverse)."""
    return (v[0], -v[1], -v[2])


frd_to_flu = flu_to_frd


def rotate_world_to_body(att: Vec3, v_world: Vec3) -> Vec3:
    """``R^T v`` for the paper's ``R = Rz(psi) Ry(theta) Rx(phi)``: an ENU vector in body FLU axes."""
    phi, theta, psi = att
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    r = (
        (cth * cps, sph * sth * cps - cph * sps, cph * sth * cps + sph * sps),
        (cth * sps, sph * sth * sps + cph * cps, cph * sth * sps - sph * cps),
        (-sth, sph * cth, cph * cth),
    )
    x, y, z = v_world
    return (
        r[0][0] * x + r[1][0] * y + r[2][0] * z,
        r[0][1] * x + r[1][1] * y + r[2][1] * z,
        r[0][2] * x + r[1][2] * y + r[2][2] * z,
    )


def paper_state_from_ned(x: float, y: float, z: float, q: Quat, vx: float, vy: float, vz: float, p: float,
                         q_rate: float, r: float) -> tuple[Vec3, Vec3, Vec3, Vec3]:
    """An ODOMETRY-like NED state -> the paper's (pos, vel, att, euler_rates), ENU and ZYX Euler.

    NED position and velocity, the attitude quaternion (w, x, y, z; normalised here) of body FRD in NED and the
    FRD body rates. The composition ``ned_to_enu``, ``euler_from_quat``, ``euler_ned_to_enu``, ``frd_to_flu``,
    ``euler_rates_from_body`` in one function: it runs once per lockstep exchange in fc.
    """
    w, qx, qy, qz = q
    norm = math.sqrt(w * w + qx * qx + qy * qy + qz * qz) or 1.0
    w, qx, qy, qz = w / norm, qx / norm, qy / norm, qz / norm
    phi = math.atan2(2.0 * (w * qx + qy * qz), 1.0 - 2.0 * (qx * qx + qy * qy))
    theta = -math.asin(max(-1.0, min(1.0, 2.0 * (w * qy - qz * qx))))
    psi = wrap_pi(math.pi / 2.0 - math.atan2(2.0 * (w * qz + qx * qy), 1.0 - 2.0 * (qy * qy + qz * qz)))
    # Body rates FRD -> FLU (q, r flip), then to Euler-angle rates.
    q_flu, r_flu = -q_rate, -r
    sph, cph = math.sin(phi), math.cos(phi)
    tth, cth = math.tan(theta), math.cos(theta)
    s = q_flu * sph + r_flu * cph
    return ((y, x, -z), (vy, vx, -vz), (phi, theta, psi), (p + s * tth, q_flu * cph - r_flu * sph, s / cth))


def yaw_rate_ned_to_enu(rate_radps: float) -> float:
    """d/dt of ``yaw_ned_to_enu`` (yaw_enu = pi/2 - yaw_ned): the rate flips sign."""
    return -rate_radps


yaw_rate_enu_to_ned = yaw_rate_ned_to_enu
