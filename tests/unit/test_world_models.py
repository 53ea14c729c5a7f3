"""The world's pieces one by one (actuators, sensors, config) and the pipeline they make (simlink.world)."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
from reference.sim import Simulator

from simlink.disturbance import Disturbance, Pulse
from simlink.plant import VehicleParams
from simlink.world.actuators import Actuators
from simlink.world.config import (
    ActuatorsConfig,
    SensorChannel,
    SensorsConfig,
    WorldConfig,
    load_world,
    realistic,
    world_layer,
    world_names,
    world_params,
)
from simlink.world.pipeline import World
from simlink.world.sensors import Sensors
from sitl_common.config import ConfigError

P = VehicleParams()
HOVER = math.atanh(P.gravity_mps2 / P.thrust_max_mps2)  # normalised U1 whose tanh image balances gravity

# Every model on: the world the determinism and SITL agreement tests fly.
EVERY_MODEL_ON = Path(__file__).parent.parent / "data" / "every_model_on.yaml"
EVERYTHING = world_layer(EVERY_MODEL_ON)


def test_actuator_lag_follows_the_first_order_step_response() -> None:
    tau, h = 0.025, 1e-3
    act = Actuators(ActuatorsConfig(tau_s=(tau, tau, 0.0, tau)), h_s=h)
    act.reset((0.0, 0.0, 0.0, 0.0))
    for k in range(1, 101):
        out = act.step((1.0, -0.5, 0.3, 0.0))
        assert out[0] == pytest.approx(1.0 - math.exp(-k * h / tau), rel=1e-12)
        assert out[1] == pytest.approx(-0.5 * (1.0 - math.exp(-k * h / tau)), rel=1e-12)
        assert out[2] == 0.3  # tau = 0: instant, exactly the command
        assert out[3] == 0.0


def test_actuator_rate_limit_caps_the_slope() -> None:
    act = Actuators(ActuatorsConfig(tau_s=(0.0, 0.01, 0.0, 0.0), rate_limit_per_s=(10.0, 10.0, 1e6, 1e6)), h_s=1e-3)
    act.reset()
    outs = np.array([act.step((1.0, 1.0, 0.0, 0.0)) for _ in range(200)])
    assert outs[:100, 0] == pytest.approx(0.01 * np.arange(1, 101))  # 10 /s x 1 ms per step, until it arrives
    assert outs[150, 0] == 1.0
    assert np.all(np.diff(outs[:, 1]) <= 0.01 + 1e-15)  # the lag's first steps would be faster: limited


def _sensors(**kw: object) -> Sensors:
    s = Sensors(SensorsConfig(**kw), period_s=0.002)
    s.reset(np.random.default_rng(5))
    return s


def test_sensor_noise_and_bias_have_their_statistics() -> None:
    s = _sensors(position=SensorChannel(noise_sigma=(0.005, 0.01, 0.0), bias=(0.0, 0.0, 0.2)))
    truth = np.linspace(1.0, 2.0, 12)
    samples = np.array([s.measure(truth)[0] for _ in range(20000)])
    err = samples - truth
    assert err[:, 0].std() == pytest.approx(0.005, rel=0.03)
    assert err[:, 1].std() == pytest.approx(0.01, rel=0.03)
    assert abs(err[:, 0].mean()) < 3 * 0.005 / math.sqrt(20000)
    assert np.allclose(err[:, 2], 0.2)  # bias alone
    assert np.array_equal(samples[:, 3:], np.tile(truth[3:], (20000, 1)))  # untouched channels are exact


def test_sensor_bias_walk_grows_with_the_square_root_of_time() -> None:
    """Over 400 runs of 0.5 s at 500 samples/s: the walk's spread at the end is bias_walk_sigma * sqrt(0.5 s)
    (10 %: about three standard errors of a 400-sample spread)."""
    ends = []
    for seed in range(400):
        s = Sensors(SensorsConfig(attitude=SensorChannel(bias_walk_sigma=(0.01, 0.0, 0.0))), period_s=0.002)
        s.reset(np.random.default_rng(seed))
        for _ in range(250):
            m, _ = s.measure(np.zeros(12))
        ends.append(m[3])
    assert np.std(ends) == pytest.approx(0.01 * math.sqrt(0.5), rel=0.1)


def test_sensor_dropouts_hold_the_previous_measurement_at_their_rate() -> None:
    s = _sensors(position=SensorChannel(noise_sigma=(0.01, 0.01, 0.01)), dropout_prob=0.2)
    prev, dropped = s.measure(np.zeros(12), commit=False)[0], 0
    for k in range(5000):
        m, d = s.measure(np.full(12, float(k)))
        if d:
            dropped += 1
            assert np.array_equal(m, prev)
        else:
            assert m[5] == float(k)
        prev = m
    assert dropped / 5000 == pytest.approx(0.2, abs=0.02)


def _world(world: WorldConfig | dict | None = None, **kw: object) -> World:
    wc = world if isinstance(world, WorldConfig) or world is None else load_world("ideal", overrides=world)
    return World(params=P, world=wc, **kw)


def test_ideal_world_is_todays_plant_bit_for_bit() -> None:
    dist = Disturbance((Pulse(channel="z", start_s=0.01, end_s=0.05, amplitude=3.0),))
    start = (0.0, 1.0, 2.0, 0.01, -0.02, 0.3, 0.1, 0.0, 0.0, 0.0, 0.1, 0.0)
    w = _world(initial_state=start, disturbance=dist)
    sim = Simulator(params=P, initial_state=start, disturbance=dist)
    sim.release()
    controls = (HOVER + 0.01, 0.001, -0.002, 0.003)
    for _ in range(60):
        assert w.measurement == w.state == sim.state
        w.exchange(controls, True)
        sim.advance(controls, 2)
    assert w.state == sim.state


def _fly_open_loop(world: World, n: int, controls: tuple[float, ...] = (HOVER, 0.0, 0.0, 0.0)) -> np.ndarray:
    rows = []
    for _ in range(n):
        world.exchange(controls, True)
        rows.append((*world.state, *world.measurement))
    return np.array(rows)


def test_every_model_on_is_deterministic_per_seed() -> None:
    a = _fly_open_loop(_world(EVERYTHING, initial_state=(0.0, 0.0, 5.0, *(0.0,) * 9)), 1500)
    b = _fly_open_loop(_world(EVERYTHING, initial_state=(0.0, 0.0, 5.0, *(0.0,) * 9)), 1500)
    other = _fly_open_loop(_world({**EVERYTHING, "seed": 12}, initial_state=(0.0, 0.0, 5.0, *(0.0,) * 9)), 1500)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, other)
    w = _world(EVERYTHING)
    first = _fly_open_loop(w, 300)
    w.reset()
    assert np.array_equal(first, _fly_open_loop(w, 300))  # reset re-seeds every generator


def test_pre_release_exchanges_do_not_shift_the_noise() -> None:
    """However long fc takes to arm, the case sees the same measurements."""
    quick, slow = _world(EVERYTHING), _world(EVERYTHING)
    for _ in range(777):
        slow.exchange((0.0, 0.0, 0.0, 0.0), False)
    assert slow.measurement == quick.measurement and not slow.released
    assert np.array_equal(_fly_open_loop(quick, 400), _fly_open_loop(slow, 400))


def test_measurement_delay_is_whole_physics_steps() -> None:
    w = _world({"sensors": {"delay_steps": 6}}, initial_state=(0.0, 0.0, 5.0, *(0.0,) * 9))
    truth = [w.state]
    for _ in range(20):
        w.exchange((HOVER + 0.1, 0.0, 0.0, 0.0), True)
        truth.append(w.state)
        if len(truth) > 4:
            assert w.measurement == truth[-4]  # 6 physics steps = 3 exchanges of 2 steps


def test_compute_delay_applies_controls_k_exchanges_late() -> None:
    start = (0.0, 0.0, 5.0, *(0.0,) * 9)
    late, now = _world({"compute_delay_exchanges": 2}, initial_state=start), _world(initial_state=start)
    commands = [(HOVER + 0.05 * k, 0.01 * k, 0.0, 0.0) for k in range(12)]
    late.exchange(commands[0], True)
    late.exchange(commands[0], True)  # the releasing command fills the queue: these two apply it
    for c in commands:
        late.exchange(c, True)
    for c in [commands[0], commands[0], *commands[:-2]]:
        now.exchange(c, True)
    assert late.state == now.state


def test_mismatch_and_rotor_drag_scale_the_plant() -> None:
    """With mass 10 % above fc's model, the hover command accelerates the vehicle at g (1 / 1.1 - 1); with
    rotor drag in a steady wind the vehicle drifts to the wind's speed (drag acts on the air-relative velocity)."""
    start = (0.0, 0.0, 100.0, *(0.0,) * 9)
    w = _world({"mismatch": {"mass_scale": 1.1}}, initial_state=start)
    w.exchange((HOVER, 0.0, 0.0, 0.0), True)
    t = 0.5
    _fly_open_loop(w, round(t / 0.002) - 1)
    expected_az = P.gravity_mps2 / 1.1 - P.gravity_mps2
    assert w.state[8] == pytest.approx(expected_az * t, rel=0.01)
    drift = _world({"wind": {"mean_mps": [4.0, 0.0, 0.0]}, "aero": {"rotor_drag_xy_kgps": 0.5}},
                   initial_state=start)
    _fly_open_loop(drift, 15000)  # 30 s, time constant m / K = 2 s
    assert drift.state[6] == pytest.approx(4.0, rel=1e-4)
    assert drift.state[7] == pytest.approx(0.0, abs=1e-9)


def test_named_worlds_load_and_realistic_meets_the_issue_floor() -> None:
    assert {"ideal", "mocap", "rtk", "realistic"} <= set(world_names())
    assert load_world("ideal") == WorldConfig()
    for name in world_names():
        load_world(name)
    r = realistic()
    s = r.sensors
    assert min(s.position.noise_sigma) >= 0.005 and min(s.attitude.noise_sigma) >= 0.001
    assert min(s.velocity.noise_sigma) > 0 and min(s.rates.noise_sigma) > 0
    assert s.delay_steps >= 5  # 1 ms physics steps
    assert min(r.actuators.tau_s) >= 0.02
    assert r.wind.turbulence == "light" and math.hypot(*r.wind.mean_mps) >= 5.0
    assert r.aero.rotor_drag_xy_kgps > 0.1
    assert r.mismatch.mass_scale == r.mismatch.inertia_scale == 1.1
    assert r.compute_delay_exchanges == 1
    params = world_params(r)
    assert params["actuators"]["tau_s"] == [0.025] * 4 and params["wind"]["turbulence"] == "light"


@pytest.mark.parametrize(("override", "message"), [
    ({"sensors": {"position": {"noise_sigma": [-1.0, 0.0, 0.0]}}}, "sensors.position.noise_sigma.0"),
    ({"sensors": {"dropout_prob": 0.9}}, "sensors.dropout_prob"),
    ({"actuators": {"tau_s": [0.02, 0.02, 0.02, 2.0]}}, "actuators.tau_s.3"),
    ({"wind": {"turbulence": "light"}}, "needs |wind.mean_mps| >= 1 m/s"),
    ({"wind": {"turbulence": "hurricane", "mean_mps": [5.0, 0.0, 0.0]}}, "wind.turbulence"),
    ({"mismatch": {"mass_scale": 3.0}}, "mismatch.mass_scale"),
    ({"compute_delay_exchanges": -1}, "compute_delay_exchanges"),
    ({"sensor": {}}, "sensor"),
])
def test_bad_world_keys_are_refused_naming_key_and_range(override: dict, message: str) -> None:
    with pytest.raises(ConfigError, match=message.replace("|", r"\|").replace(".", r"\.")):
        load_world("ideal", overrides=override)


def test_unknown_world_name_is_refused() -> None:
    with pytest.raises(ConfigError, match="not one of"):
        load_world("mars")


def test_a_scenario_carries_a_world_over_a_named_one_and_bad_keys_name_their_path() -> None:
    from simlink.config import load_scenario

    sc = load_scenario(world="realistic", overrides={"world": {"seed": 5, "wind": {"turbulence": "none"}}})
    assert sc.world.seed == 5 and sc.world.wind.turbulence == "none"
    assert sc.world.actuators.tau_s == realistic().actuators.tau_s  # the rest from the named world
    with pytest.raises(ConfigError, match=r"world\.mismatch\.mass_scale = 5\.0: Input should be less than or equal "
                                          r"to 2"):
        load_scenario(overrides={"world": {"mismatch": {"mass_scale": 5.0}}})


def test_timing_gives_the_realistic_worlds_lags_in_seconds() -> None:
    from simlink.world.config import timing

    t = timing(realistic())
    assert t["measurement_delay_s"] == pytest.approx(0.005)
    assert t["compute_delay_s"] == pytest.approx(0.002)
    assert t["total_delay_s"] == pytest.approx(0.007)
    assert t["actuator_tau_s"] == [0.025] * 4 and t["actuator_rate_limit_per_s"] is None


@pytest.mark.parametrize("name", world_names())
def test_every_named_world_flies_in_process(name: str) -> None:
    """Each shipped world, flown: the yaw gust with PD alone (attitude gains for lagged motors), every metric
    finite and the gust's yaw deviation in the band PD shows in the ideal world (23 deg) give or take the world."""
    from gcs_scripts.experiments.cases import load_cases
    from gcs_scripts.experiments.inprocess import run_case
    from gcs_scripts.experiments.metrics import METRICS

    book = load_cases(overrides={"cases": {"yaw_gust": {"duration_s": 8.0}}})
    soft = {"attitude": {"kp": [900.0, 900.0, 5.0], "kd": [42.0, 42.0, 5.0]}}
    m = METRICS["yaw_gust"](run_case(book, "yaw_gust", controller="pd", world=name, fc_overrides=soft))
    assert all(math.isfinite(v) for v in m.values()), m
    assert 18.0 < m["peak_deviation_deg"] < 30.0


def test_the_euler_integrator_is_refused_by_the_world_runners(tmp_path: Path) -> None:
    """``physics.integrator: euler`` stays the tests' reference plant's (``reference.sim.Simulator``); the
    compiled world integrates with RK4 only, and says so rather than flying something else."""
    from gcs_scripts.experiments.cases import load_cases
    from gcs_scripts.experiments.inprocess import run_case
    from simlink.app import main

    cfg = tmp_path / "sim.yaml"
    cfg.write_text("physics:\n  integrator: euler\n")
    with pytest.raises(ConfigError, match=r"physics\.integrator = 'euler'"):
        run_case(load_cases(), "step", controller="pd", sim_config=cfg)
    assert main(["--config", str(cfg), "--bind", "127.0.0.1:0"]) == 2
