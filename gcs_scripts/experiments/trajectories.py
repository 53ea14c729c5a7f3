"""Reference trajectories as functions of case time (paper frame, ENU): ``traj(t_s) -> Setpoint``.

Every trajectory gives position, velocity and acceleration feed-forward and yaw, so a flight controller can
propagate a setpoint between samples and the PD law of Eq. 19 gets its feed-forward terms; ``reference_at``
gives position and yaw at many times at once (the reference a trace's metrics hold the true state to).
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import ConfigDict, Field, Strict
from pydantic.dataclasses import dataclass

from fc.control.samples import Setpoint

_CFG = ConfigDict(extra="forbid")
_Real = Annotated[float, Strict()]
_Vec3 = tuple[_Real, _Real, _Real]


@dataclass(frozen=True, config=_CFG)
class Hold:
    """Go to and hold ``position_m`` with yaw ``yaw_deg`` (a step for a vehicle that starts elsewhere)."""

    kind: Literal["hold"]
    position_m: _Vec3 = (0.0, 0.0, 0.0)
    yaw_deg: _Real = 0.0

    def __call__(self, t_s: float) -> Setpoint:
        return Setpoint(pos=self.position_m, yaw_rad=math.radians(self.yaw_deg))

    def reference_at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (N, 3) and yaw (N,) at the times ``t_s`` (N,), as ``__call__`` gives them one by one."""
        n = len(t_s)
        return np.tile(np.array(self.position_m, dtype=float), (n, 1)), np.full(n, math.radians(self.yaw_deg))


@dataclass(frozen=True, config=_CFG)
class Helix:
    """``x = cx + r sin(w t)``, ``y = cy + r cos(w t)``, ``z = cz + climb t`` (the paper's Case II: r=1, w=3)."""

    kind: Literal["helix"]
    radius_m: Annotated[float, Strict(), Field(gt=0, le=1e3)] = 1.0
    omega_radps: Annotated[float, Strict(), Field(ge=-100, le=100)] = 3.0
    climb_mps: Annotated[float, Strict(), Field(ge=-100, le=100)] = 1.0
    center_m: _Vec3 = (0.0, 0.0, 0.0)
    yaw_deg: _Real = 0.0

    def __call__(self, t_s: float) -> Setpoint:
        r, w = self.radius_m, self.omega_radps
        s, c = math.sin(w * t_s), math.cos(w * t_s)
        cx, cy, cz = self.center_m
        return Setpoint(
            pos=(cx + r * s, cy + r * c, cz + self.climb_mps * t_s),
            vel=(r * w * c, -r * w * s, self.climb_mps),
            acc=(-r * w * w * s, -r * w * w * c, 0.0),
            yaw_rad=math.radians(self.yaw_deg),
        )

    def reference_at(self, t_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Position (N, 3) and yaw (N,) at the times ``t_s`` (N,), as ``__call__`` gives them one by one."""
        r, w = self.radius_m, self.omega_radps
        cx, cy, cz = self.center_m
        pos = np.column_stack([cx + r * np.sin(w * t_s), cy + r * np.cos(w * t_s), cz + self.climb_mps * t_s])
        return pos, np.full(len(t_s), math.radians(self.yaw_deg))


Trajectory = Annotated[Hold | Helix, Field(discriminator="kind")]
