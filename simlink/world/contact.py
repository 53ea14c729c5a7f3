"""The world around the plant: an optional flat ground plane at z = 0 (paper frame, ENU, z up).

The paper's model has no ground (its cases start held in the air and are released, DECISIONS.md "ground"); the
ground plane is an option of the plant process (scenario ``ground: true``) for flights that start landed.

The model is deliberately simple and is applied *between* lockstep exchanges, on the state the Simulator reached
(the physics steps inside one exchange integrate free flight):

- airborne (z > 0): nothing changes;
- at or below the ground (z <= 0) with the net vertical force on the vehicle pointing down or zero, i.e.
  ``U1 cos(phi) cos(theta) - g + d_z <= 0``: **landed**. The vehicle sits on the ground: z = 0, velocity zero,
  roll and pitch zero, all angular rates zero (ground friction also holds yaw; x, y and yaw keep their values);
- at or below the ground with a net upward force (thrust exceeds weight): **lifting off**. z is clamped to 0
  and a downward vertical velocity is removed (an inelastic touch); the rest of the state flies on.

So a vehicle that touches down with thrust below its weight stops dead (no bounce, no skid), and one on the
ground lifts off in the first exchange its thrust exceeds its weight. While landed the sensors see zero
acceleration (the ground carries the weight), as while held before release.
"""

from __future__ import annotations

import math

from simlink.plant import VehicleParams

State = tuple[float, ...]


def apply_ground(
    state: State,
    applied_inputs: tuple[float, float, float, float],
    *,
    params: VehicleParams,
    disturbance_z: float = 0.0,
) -> tuple[State, bool]:
    """The ground plane's effect on ``state``: ``(new_state, landed)``.

    ``applied_inputs`` are the inputs the plant applies (``u_M tanh(U / u_M)``; U1 in m/s^2) and
    ``disturbance_z`` the injected vertical disturbance (m/s^2) at this instant; only ``params.gravity_mps2``
    is used. ``new_state`` is ``state`` itself when the ground does not act.
    """
    acts, landed, new = ground_core(state, applied_inputs[0], params.gravity_mps2, disturbance_z)
    return (new if acts else state), landed


def ground_core(state, u1_mps2, gravity_mps2, disturbance_z):
    """Positional, plain-float form of ``apply_ground`` (``simlink.world.kernel`` compiles this very source):
    ``(acts, landed, new_state)``; ``new_state`` is only meaningful when ``acts``."""
    if state[2] > 0.0:
        return False, False, state
    phi = state[3]
    theta = state[4]
    net_up = u1_mps2 * math.cos(phi) * math.cos(theta) - gravity_mps2 + disturbance_z
    if net_up <= 0.0:
        return True, True, (state[0], state[1], 0.0, 0.0, 0.0, state[5], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    if state[2] == 0.0 and state[8] >= 0.0:
        return False, False, state
    vz = state[8] if state[8] > 0.0 else 0.0
    return True, False, (state[0], state[1], 0.0, state[3], state[4], state[5], state[6], state[7], vz, state[9],
                         state[10], state[11])
