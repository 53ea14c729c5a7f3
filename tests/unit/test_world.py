"""The ground plane: landed, lift-off, touch-down; and the scenario validation that goes with it."""

from __future__ import annotations

import math

import pytest
from reference.closed_forms import hover_thrust_mps2
from reference.sim import Simulator

from simlink.config import load_scenario
from simlink.plant import VehicleParams
from simlink.world import apply_ground
from sitl_common.config import ConfigError

P = VehicleParams()
G = P.gravity_mps2


def _state(**kw: float) -> tuple[float, ...]:
    names = ("x", "y", "z", "phi", "theta", "psi", "vx", "vy", "vz", "p", "q", "r")
    return tuple(float(kw.get(n, 0.0)) for n in names)


def test_airborne_is_untouched() -> None:
    s = _state(x=1, y=2, z=0.001, phi=0.1, vz=-3.0, p=0.5)
    out, landed = apply_ground(s, (0.0, 0.0, 0.0, 0.0), params=P)
    assert out is s and not landed


def test_on_the_ground_with_weight_exceeding_thrust_is_landed() -> None:
    s = _state(x=1, y=2, z=-0.01, phi=0.05, theta=-0.02, psi=0.7, vx=0.3, vy=-0.2, vz=-1.5, p=1.0, q=-1.0, r=0.4)
    out, landed = apply_ground(s, (0.5 * G, 3.0, -3.0, 1.0), params=P)
    assert landed
    assert out == (1.0, 2.0, 0.0, 0.0, 0.0, 0.7, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # Exactly balanced thrust on the ground: still landed (the net force is not upward).
    assert apply_ground(_state(), (G, 0.0, 0.0, 0.0), params=P)[1]
    # A tilted vehicle's vertical thrust component is what counts.
    tilt = math.acos(0.9)
    assert apply_ground(_state(z=-1e-6, phi=tilt), (1.05 * G, 0, 0, 0), params=P)[1]
    assert not apply_ground(_state(z=-1e-6, phi=tilt), (1.2 * G, 0, 0, 0), params=P)[1]


def test_thrust_above_weight_lifts_off_and_an_upward_gust_counts() -> None:
    s = _state(z=0.0, psi=0.3)
    out, landed = apply_ground(s, (1.01 * G, 0.0, 0.0, 0.0), params=P)
    assert not landed and out == s
    out, landed = apply_ground(s, (0.9 * G, 0.0, 0.0, 0.0), params=P, disturbance_z=0.2 * G)
    assert not landed
    # Below ground with thrust up and falling: clamped to the ground, the downward speed removed.
    s = _state(x=3.0, z=-0.02, phi=0.1, vx=1.0, vz=-0.5, p=0.2)
    out, landed = apply_ground(s, (2 * G, 0.0, 0.0, 0.0), params=P)
    assert not landed
    assert out == _state(x=3.0, z=0.0, phi=0.1, vx=1.0, vz=0.0, p=0.2)
    s = _state(z=-1e-9, vz=0.4)
    assert apply_ground(s, (2 * G, 0, 0, 0), params=P)[0] == _state(z=0.0, vz=0.4)


def test_a_simulated_drop_lands_and_a_climb_lifts_off() -> None:
    sim = Simulator(params=P, initial_state=_state(z=0.05))
    sim.release()
    landed_at = None
    for k in range(200):  # 2 ms exchanges with zero thrust: free fall, then sitting still
        sim.advance((0.0, 0.0, 0.0, 0.0), 2)
        sim.state, landed = apply_ground(sim.state, sim.applied, params=P)
        assert sim.state[2] >= 0.0
        if landed and landed_at is None:
            landed_at = k
    assert landed_at is not None and sim.state == _state()
    assert landed_at * 0.002 == pytest.approx(math.sqrt(2 * 0.05 / G), abs=0.005)
    climb = math.atanh(1.2 * G / P.thrust_max_mps2)
    for _ in range(50):
        sim.advance((climb, 0.0, 0.0, 0.0), 2)
        sim.state, landed = apply_ground(sim.state, sim.applied, params=P)
        assert not landed
    assert sim.state[2] > 0.0 and sim.state[8] > 0.0
    hover = hover_thrust_mps2(P) / P.thrust_max_mps2
    assert math.tanh(hover) * P.thrust_max_mps2 == pytest.approx(G)


def test_scenario_validation() -> None:
    sc = load_scenario(overrides={"initial_position_m": [1.0, 2.0, 0.0], "initial_yaw_deg": 90.0, "ground": True})
    assert sc.initial_state == pytest.approx((1.0, 2.0, 0.0, 0.0, 0.0, math.pi / 2, *(0.0,) * 6))
    assert load_scenario().ground is False  # the paper's cases fly without ground
    with pytest.raises(ConfigError, match=r"initial_position_m\[2\] = -1.0: must be >= 0 with ground: true"):
        load_scenario(overrides={"initial_position_m": [0.0, 0.0, -1.0], "ground": True})
    with pytest.raises(ConfigError, match=r"initial_yaw_deg = 400\.0"):
        load_scenario(overrides={"initial_yaw_deg": 400.0})
    with pytest.raises(ConfigError, match="grund"):
        load_scenario(overrides={"grund": True})
