"""Closed forms the tests hold the production code to, which production itself does not need."""

from __future__ import annotations

import math

import numpy as np

from simlink.plant import VehicleParams

Vec3 = tuple[float, float, float]


def virtual_inputs(thrust: float, phi: float, theta: float, psi: float) -> Vec3:
    """Eq. 13 (errata applied): the acceleration vector that thrust ``U1`` at attitude (phi, theta, psi) gives."""
    cph, sph = math.cos(phi), math.sin(phi)
    cth, sth = math.cos(theta), math.sin(theta)
    cps, sps = math.cos(psi), math.sin(psi)
    return (
        thrust * (cph * sth * cps + sph * sps),
        thrust * (cph * sth * sps - sph * cps),
        thrust * cph * cth,
    )


def hover_thrust_mps2(params: VehicleParams) -> float:
    """The commanded U1 whose tanh image exactly balances gravity: ``u_M artanh(g / u_M)``."""
    return params.thrust_max_mps2 * math.atanh(params.gravity_mps2 / params.thrust_max_mps2)


def psd_u(omega: np.ndarray, *, sigma: float, L: float, V: float) -> np.ndarray:
    """One-sided Dryden PSD of the longitudinal component, (m/s)^2 / (rad/s)."""
    x = L * omega / V
    return sigma**2 * (2.0 * L / (math.pi * V)) / (1.0 + x**2)


def psd_vw(omega: np.ndarray, *, sigma: float, L: float, V: float) -> np.ndarray:
    """One-sided Dryden PSD of the lateral and vertical components, (m/s)^2 / (rad/s)."""
    x = L * omega / V
    return sigma**2 * (L / (math.pi * V)) * (1.0 + 3.0 * x**2) / (1.0 + x**2) ** 2
