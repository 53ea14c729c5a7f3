"""A flown case as arrays: the plant's true state and what the controller did, one row per physics step.

The in-process runner fills it directly; the SITL path rebuilds it from logs. Metrics read only this.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class Trace:
    """Time series on a common time base (case time, s).

    ``state`` is the true 12-state (ENU; x y z phi theta psi vx vy vz p q r); ``u_cmd`` the clipped commands
    the flight controller sent (U1 m/s^2, U2..U4 rad/s^2); ``d_inj`` the injected disturbance and ``d_true`` the
    lumped disturbance the observers should see (injected plus the tanh actuator shortfall ``g(u) - u`` mapped
    into each channel); ``eso`` the observer states (N, 6, 3) as z1, z2, z3.
    """

    t_s: np.ndarray
    state: np.ndarray
    ref_pos: np.ndarray
    ref_yaw: np.ndarray
    u_cmd: np.ndarray
    d_inj: np.ndarray
    d_true: np.ndarray
    eso: np.ndarray

    @property
    def pos(self) -> np.ndarray:
        return self.state[:, 0:3]

    @property
    def att(self) -> np.ndarray:
        return self.state[:, 3:6]

    @property
    def d_hat(self) -> np.ndarray:
        return self.eso[:, :, 2]

    def save(self, path: str) -> None:
        np.savez_compressed(path, **{k: getattr(self, k) for k in self.__dataclass_fields__})

    @classmethod
    def load(cls, path: str) -> Trace:
        with np.load(path) as data:
            return cls(**{k: data[k] for k in cls.__dataclass_fields__})


def lumped_disturbance(
    state: np.ndarray, u_cmd: np.ndarray, d_inj: np.ndarray, *, bounds: tuple[float, ...]
) -> np.ndarray:
    """Injected disturbance plus the actuator shortfall ``u_M tanh(u/u_M) - u`` in each channel's units."""
    b = np.asarray(bounds, dtype=float)
    shortfall = b * np.tanh(u_cmd / b) - u_cmd
    phi, theta, psi = state[:, 3], state[:, 4], state[:, 5]
    cph, sph, cth, sth, cps, sps = np.cos(phi), np.sin(phi), np.cos(theta), np.sin(theta), np.cos(psi), np.sin(psi)
    direction = np.stack([cph * sth * cps + sph * sps, cph * sth * sps - sph * cps, cph * cth], axis=1)
    out = d_inj.copy()
    out[:, 0:3] += shortfall[:, 0:1] * direction
    out[:, 3:6] += shortfall[:, 1:4]
    return out


def tilt_deg(state: np.ndarray) -> np.ndarray:
    """Angle between the body z axis and the vertical, degrees."""
    return np.degrees(np.arccos(np.clip(np.cos(state[:, 3]) * np.cos(state[:, 4]), -1.0, 1.0)))


__all__ = ["Trace", "lumped_disturbance", "tilt_deg"]
