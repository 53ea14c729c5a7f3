"""The paper's 6-DOF quadrotor model (Eq. 1 with the errata of DECISIONS.md) and its tanh actuator (Eq. 3).

Pure functions of plain floats: no clock, no sockets, no controller. The frame is the paper's, read as ENU
(x East, y North, z Up); angles are ZYX Euler angles (roll phi, pitch theta, yaw psi) in radians.

State layout (a tuple of 12 floats)::

    0 x_m  1 y_m  2 z_m  3 phi_rad  4 theta_rad  5 psi_rad
    6 vx_mps  7 vy_mps  8 vz_mps  9 phi_dot_radps  10 theta_dot_radps  11 psi_dot_radps

Inputs ``U = (U1, U2, U3, U4)`` are what the paper calls the applied inputs: U1 the collective thrust per unit
mass in m/s^2, U2..U4 the angular accelerations about roll, pitch, yaw in rad/s^2. The additive disturbance
``d`` has one entry per channel (x, y, z in m/s^2; roll, pitch, yaw in rad/s^2).
"""

from __future__ import annotations

import math
from typing import Annotated

from pydantic import ConfigDict, Field, Strict
from pydantic.dataclasses import dataclass

State = tuple[float, ...]
CHANNELS = ("x", "y", "z", "roll", "pitch", "yaw")
ZERO_DISTURBANCE: tuple[float, ...] = (0.0,) * 6
_STRICT = ConfigDict(extra="forbid")


def _real(*, gt: float | None = None, ge: float | None = None, le: float, unit: str) -> object:
    return Annotated[float, Strict(), Field(gt=gt, ge=ge, le=le, description=unit)]


@dataclass(frozen=True, slots=True, config=_STRICT)
class VehicleParams:
    """Physical parameters of the plant (Table 1 of the paper, with the errata's reading).

    Drag enters as ``K_i * v / m`` for translation and ``l * K_i * omega / I`` for rotation (Eq. 1, 12 errata).
    """

    mass_kg: _real(gt=0, le=1000, unit="kg") = 1.06
    arm_length_m: _real(gt=0, le=10, unit="m") = 0.255
    gravity_mps2: _real(ge=0, le=100, unit="m/s^2") = 9.8
    drag_x_kgps: _real(ge=0, le=100, unit="kg/s") = 0.01
    drag_y_kgps: _real(ge=0, le=100, unit="kg/s") = 0.01
    drag_z_kgps: _real(ge=0, le=100, unit="kg/s") = 0.01
    drag_roll: _real(ge=0, le=100, unit="N s") = 0.012
    drag_pitch: _real(ge=0, le=100, unit="N s") = 0.012
    drag_yaw: _real(ge=0, le=100, unit="N s") = 0.012
    inertia_x_kgm2: _real(gt=0, le=1000, unit="kg m^2") = 0.02
    inertia_y_kgm2: _real(gt=0, le=1000, unit="kg m^2") = 0.02
    inertia_z_kgm2: _real(gt=0, le=1000, unit="kg m^2") = 0.05
    thrust_max_mps2: _real(gt=0, le=1000, unit="m/s^2") = 39.2
    roll_accel_max_radps2: _real(gt=0, le=1e6, unit="rad/s^2") = 1000.0
    pitch_accel_max_radps2: _real(gt=0, le=1e6, unit="rad/s^2") = 1000.0
    yaw_accel_max_radps2: _real(gt=0, le=1e6, unit="rad/s^2") = 1000.0

    @property
    def input_bounds(self) -> tuple[float, float, float, float]:
        """The saturation bounds u_M of (U1, U2, U3, U4)."""
        return (
            self.thrust_max_mps2,
            self.roll_accel_max_radps2,
            self.pitch_accel_max_radps2,
            self.yaw_accel_max_radps2,
        )

    def damping(self) -> tuple[float, float, float, float, float, float]:
        """Linear damping rates (1/s) per channel: K/m for translation, l K / I for rotation."""
        m, arm = self.mass_kg, self.arm_length_m
        return (
            self.drag_x_kgps / m,
            self.drag_y_kgps / m,
            self.drag_z_kgps / m,
            arm * self.drag_roll / self.inertia_x_kgm2,
            arm * self.drag_pitch / self.inertia_y_kgm2,
            arm * self.drag_yaw / self.inertia_z_kgm2,
        )


def actuator(u: tuple[float, float, float, float], *, bounds: tuple[float, ...]) -> tuple[float, ...]:
    """The smooth saturation of Eq. 3, ``g(u) = u_M tanh(u / u_M)``, per channel."""
    return tuple(b * math.tanh(ui / b) for ui, b in zip(u, bounds, strict=True))


def derivative(
    state: State,
    u_applied: tuple[float, float, float, float],
    d: tuple[float, ...],
    *,
    damping: tuple[float, ...],
    gravity_mps2: float,
) -> State:
    """Time derivative of the state (Eq. 1 with errata): ``f(state, U, d) -> d(state)/dt``.

    ``damping`` is ``VehicleParams.damping()`` (1/s per channel); pass it precomputed, it is on the hot path.
    Units: position m, velocity m/s, acceleration m/s^2; angles rad, rates rad/s, angular acceleration rad/s^2.
    """
    return derivative_kernel(state, u_applied, d, damping, gravity_mps2)


def derivative_kernel(state, u_applied, d, damping, gravity_mps2):
    """Positional form of ``derivative``; plain float math so ``simlink.fast`` can JIT-compile this very source."""
    phi = state[3]
    theta = state[4]
    psi = state[5]
    vx = state[6]
    vy = state[7]
    vz = state[8]
    p = state[9]
    q = state[10]
    r = state[11]
    U1 = u_applied[0]
    cph = math.cos(phi)
    sph = math.sin(phi)
    cth = math.cos(theta)
    sth = math.sin(theta)
    cps = math.cos(psi)
    sps = math.sin(psi)
    return (
        vx,
        vy,
        vz,
        p,
        q,
        r,
        U1 * (cph * sth * cps + sph * sps) - damping[0] * vx + d[0],
        U1 * (cph * sth * sps - sph * cps) - damping[1] * vy + d[1],
        U1 * cph * cth - gravity_mps2 - damping[2] * vz + d[2],
        u_applied[1] - damping[3] * p + d[3],
        u_applied[2] - damping[4] * q + d[4],
        u_applied[3] - damping[5] * r + d[5],
    )
