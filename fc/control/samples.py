"""What the cascade is told (``Measurement``) and asked to track (``Setpoint``), ENU: plain tuples, so a ground
station's script can build setpoints without importing the compiled controller (numba)."""

from __future__ import annotations

from typing import NamedTuple

Vec3 = tuple[float, float, float]


class Measurement(NamedTuple):
    """What the controller is told of the vehicle (ENU): position m, velocity m/s, ZYX Euler rad, rates rad/s."""

    pos: Vec3
    vel: Vec3
    att: Vec3
    rates: Vec3

    @classmethod
    def from_state(cls, s: tuple[float, ...]) -> Measurement:
        """From the plant's 12-state layout (x, y, z, phi, theta, psi, vx, vy, vz, p, q, r)."""
        return cls((s[0], s[1], s[2]), (s[6], s[7], s[8]), (s[3], s[4], s[5]), (s[9], s[10], s[11]))


class Setpoint(NamedTuple):
    """A trajectory sample (ENU): position m, velocity m/s, acceleration m/s^2, yaw rad, yaw rate rad/s."""

    pos: Vec3
    vel: Vec3 = (0.0, 0.0, 0.0)
    acc: Vec3 = (0.0, 0.0, 0.0)
    yaw_rad: float = 0.0
    yaw_rate_radps: float = 0.0
