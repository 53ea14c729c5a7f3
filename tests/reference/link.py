"""The tests' reference state datagram: ``plantlink.state_fields`` of the world's measurement and the IMU's
acceleration from the true state's derivative (compiled, as the process once sent it), packed by
``plantlink.encode_state_fields`` in Python. ``simlink.link.fastlink`` writes the same bytes in one compiled call."""

from __future__ import annotations

from typing import Any

import numba
from numba.extending import register_jitable

from mavlean import Encoder
from reference import jitcheck
from simlink.fast import derivative
from simlink.world.pipeline import World
from sitl_common import frames, plantlink

for _fn in (frames.wrap_pi, frames.yaw_enu_to_ned, frames.euler_enu_to_ned, frames.quat_from_euler, frames.enu_to_ned,
            frames.ned_to_enu, frames.flu_to_frd, frames.body_rates_flu, frames.rotate_world_to_body,
            plantlink.state_fields):
    register_jitable(_fn)  # plain Python when called from Python; compiled into _measured_fields


@numba.njit(cache=True)
def _measured_fields(meas, x, u, d, damping, gravity, supported):
    if supported:
        accel = (0.0, 0.0, 0.0)
    else:
        k = derivative(x, u, d, damping, gravity)
        accel = (k[6], k[7], k[8])
    return plantlink.state_fields(meas, accel, gravity)


def measured_fields(
    measured: tuple[float, ...],
    truth: tuple[float, ...],
    u_applied: tuple[float, float, float, float],
    d: tuple[float, ...],
    *,
    damping: tuple[float, ...],
    gravity_mps2: float,
    supported: bool,
) -> tuple[float, ...]:
    """``plantlink.state_fields`` of the ``measured`` 12-state (what the sensors report), with the IMU's
    acceleration from the true state's derivative under ``u_applied`` and the environment ``d`` (zero when
    ``supported``), compiled."""
    return _measured_fields(measured, truth, u_applied, d, damping, gravity_mps2, supported)


def world_datagram(world: World, enc: Encoder, t_us: int, *, landed: bool, gravity_mps2: float) -> bytes:
    """The state datagram of ``world`` at ``t_us`` as LinkServer sends it (held before release, or ``landed``:
    no acceleration), frames numbered from ``enc``'s sequence."""
    supported = not world.released or landed
    d = (0.0,) * 6 if supported else world.environment()
    fields = measured_fields(world.measurement, world.state, world.applied, d, damping=world.damping,
                             gravity_mps2=gravity_mps2, supported=supported)
    return plantlink.encode_state_fields(enc, t_us, fields, world.dropped)


def _probe(fn: Any) -> tuple[float, ...]:
    x = tuple(0.1 * (i + 1) for i in range(12))
    return fn(tuple(v * 1.01 for v in x), x, (10.0, 0.5, -0.3, 0.2), (0.1, -0.2, 0.3, 0.01, -0.02, 0.03),
              (0.01, 0.01, 0.01, 0.15, 0.15, 0.06), 9.8, False)


jitcheck.verify(_measured_fields, _probe, name="reference.link")  # cached on this file only: check today's source
