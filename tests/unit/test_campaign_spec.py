"""Campaign specs: validation before any run, stable ids and seeds, samples crossed with the grid."""

from __future__ import annotations

import numpy as np
import pytest

from gcs_scripts.experiments.campaign.spec import SpecError, build_spec
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case


def _spec(**over):
    data = {
        "name": "t", "case": "z_gust", "controllers": ["pd", "pd_eso"], "samples": 5, "seed": 7,
        "dimensions": {
            "scenario.disturbance[0].amplitude": {"uniform": [0.0, 6.0]},
            "sim.vehicle.mass_kg": {"normal": [1.06, 0.1], "low": 0.9, "high": 1.2},
            "fc.observer.beta": {"choice": [[100.0, 950.0, 6800.0], [45.0, 675.0, 3375.0]]},
            "fc.position.kp": {"grid": [[5.0, 5.0, 5.0], [8.0, 8.0, 8.0], [10.0, 10.0, 10.0]]},
            "scenario.disturbance[0].start_s": {"grid": [4.0, 5.0]},
        },
    }
    data.update(over)
    return build_spec(data)


def test_same_spec_gives_same_run_ids_values_and_seeds():
    a, b = _spec(), _spec()
    assert a.digest == b.digest
    runs_a, runs_b = a.runs(), b.runs()
    assert [r.run_id for r in runs_a] == [r.run_id for r in runs_b]
    assert [r.seed for r in runs_a] == [r.seed for r in runs_b]
    assert [r.values for r in runs_a] == [r.values for r in runs_b]
    assert len({r.run_id for r in runs_a}) == len(runs_a)
    assert len({r.seed for r in runs_a}) == len(runs_a)
    other = _spec(seed=8)
    assert other.digest != a.digest
    assert [r.seed for r in other.runs()] != [r.seed for r in runs_a]


def test_samples_are_crossed_with_every_grid_point_and_controller():
    spec = _spec()
    runs = spec.runs()
    assert spec.total == len(runs) == 2 * (3 * 2) * 5
    kp = "fc.position.kp"
    start = "scenario.disturbance[0].start_s"
    points = {(tuple(r.values[kp]), r.values[start]) for r in runs}
    assert len(points) == 6
    # each sample draws the same random values at every grid point and for every controller (paired design)
    for s in range(5):
        same = [r for r in runs if r.sample == s]
        assert len(same) == 12
        amplitudes = {r.values["scenario.disturbance[0].amplitude"] for r in same}
        assert len(amplitudes) == 1
    assert len({r.values["scenario.disturbance[0].amplitude"] for r in runs}) == 5


def test_a_run_is_a_function_of_spec_and_index_alone():
    spec = _spec()
    forward = spec.runs()
    fresh = _spec()
    backward = [fresh.run(i) for i in reversed(range(fresh.total))][::-1]
    assert forward == backward


def test_draws_stay_in_their_distributions_support():
    spec = _spec(samples=400, dimensions={
        "scenario.disturbance[0].amplitude": {"uniform": [1.0, 3.0]},
        "fc.observer.delta": {"loguniform": [0.001, 0.1]},
        "sim.vehicle.mass_kg": {"normal": [1.06, 0.1], "low": 1.0, "high": 1.1},
        "fc.observer.alpha": {"choice": [[1.0, 0.5, 0.25], [1.0, 0.75, 0.5]], "p": [0.8, 0.2]},
    }, controllers=["pd_eso"])
    values = [spec.values(i)[3] for i in range(spec.total)]
    amp = np.array([v["scenario.disturbance[0].amplitude"] for v in values])
    delta = np.array([v["fc.observer.delta"] for v in values])
    mass = np.array([v["sim.vehicle.mass_kg"] for v in values])
    alpha = [v["fc.observer.alpha"] for v in values]
    assert amp.min() >= 1.0 and amp.max() <= 3.0 and abs(amp.mean() - 2.0) < 0.1
    assert delta.min() >= 0.001 and delta.max() <= 0.1
    assert abs(np.log10(delta).mean() - (-2.0)) < 0.1  # uniform in log: mean of log10 in the middle
    assert mass.min() >= 1.0 and mass.max() <= 1.1
    share = sum(a == [1.0, 0.5, 0.25] for a in alpha) / len(alpha)
    assert 0.73 < share < 0.87


def test_bad_spec_is_refused_with_one_line_per_problem():
    with pytest.raises(SpecError) as err:
        build_spec({
            "case": "z_gust", "controllers": ["pd", "pdx"], "samples": 4, "colour": "red",
            "dimensions": {
                "scenario.disturbance[0].amplitud": {"uniform": [0.0, 6.0]},
                "scenario.disturbance[1].start_s": {"uniform": [3.0, 6.0]},
                "fc.observer.delta": {"grid": [0.01, -1.0]},
                "fc.position.kq": {"grid": [1.0]},
                "sim.vehicle.drag_x_kgps": {"uniform": [2.0, 1.0]},
                "fc.limits.tilt_max_deg": {"beta": [1, 2]},
                "sim.vehicle.mass_kg": {"normal": [1.06, 0.5]},
                "fc.observer.tau_s": {"loguniform": [0.0, 1.0]},
                "foo.bar": {"grid": [1]},
            },
        }, source="bad.yaml")
    lines = str(err.value).splitlines()
    expected = [
        "colour: unknown spec key",
        "controllers: 'pdx' is not one of pd, pd_eso",
        "dimensions.scenario.disturbance[0].amplitud: unknown key 'amplitud' in disturbance[0]",
        "dimensions.scenario.disturbance[1].start_s: disturbance has 1 entries (index 1 out of range)",
        "dimensions.fc.observer.delta: grid value -1.0 refused: fc.observer.delta = -1.0: Input should be greater "
        "than 0",
        "dimensions.fc.position.kq: unknown key 'kq' in position (known: kd, kp)",
        "dimensions.sim.vehicle.drag_x_kgps: uniform [low, high] needs low < high",
        "dimensions.fc.limits.tilt_max_deg: exactly one distribution of grid, choice, uniform, loguniform, normal",
        "dimensions.sim.vehicle.mass_kg: normal support bound -1.94 refused: sim.vehicle.mass_kg = -1.94: Input "
        "should be greater than 0",
        "dimensions.fc.observer.tau_s: loguniform [low, high] needs 0 < low < high",
        "dimensions.foo.bar: key path must start with one of fc., sim., scenario.",
    ]
    assert len(lines) == len(expected)
    for want in expected:
        assert sum(line.startswith(f"bad.yaml: {want}") for line in lines) == 1, want


def test_support_bound_out_of_range_names_key_value_and_range():
    with pytest.raises(SpecError) as err:
        _spec(dimensions={"fc.limits.tilt_max_deg": {"uniform": [30.0, 95.0]}})
    assert str(err.value) == ("spec: dimensions.fc.limits.tilt_max_deg: uniform support bound 95.0 refused: "
                              "fc.limits.tilt_max_deg = 95.0: Input should be less than or equal to 89")


def test_values_that_clash_together_are_refused_per_run_before_flying():
    with pytest.raises(SpecError) as err:
        _spec(samples=20, dimensions={"scenario.disturbance[0].start_s": {"uniform": [5.0, 6.9]},
                                      "scenario.disturbance[0].end_s": {"uniform": [5.5, 8.0]}})
    text = str(err.value)
    assert "must be greater than start_s" in text
    assert "of 40)" in text


def test_fixed_and_dimension_values_reach_run_case():
    spec = _spec(samples=1, fixed={"scenario.duration_s": 1.5, "scenario.initial_position_m": [5.0, 5.0, 10.0]},
                 dimensions={"scenario.disturbance[0].amplitude": {"grid": [2.0]},
                             "sim.vehicle.mass_kg": {"grid": [1.2]}})
    run = spec.run(0)
    assert run.scenario_overrides["disturbance"][0]["amplitude"] == 2.0
    assert run.scenario_overrides["disturbance"][0]["start_s"] == 5.0  # the rest of the list kept
    assert run.scenario_overrides["duration_s"] == 1.5
    assert run.sim_overrides == {"vehicle": {"mass_kg": 1.2}}
    trace = run_case(load_cases(), "z_gust", controller="pd", scenario_overrides=run.scenario_overrides,
                     sim_overrides=run.sim_overrides, fc_overrides=run.fc_overrides)
    assert trace.t_s[-1] == pytest.approx(1.5)
    assert trace.state[0, 0:3].tolist() == [5.0, 5.0, 10.0]


def test_a_dimension_over_the_controllers_gains_wins():
    spec = _spec(samples=1, dimensions={"fc.position.kp": {"grid": [[8.0, 8.0, 8.0]]},
                                        "fc.observer.enabled": {"grid": [False]}})
    for r in spec.runs():
        assert r.fc_overrides == {"position": {"kp": [8.0, 8.0, 8.0]}, "observer": {"enabled": False}}


def test_spec_cases_file_adds_a_controller_and_is_part_of_the_digest(tmp_path):
    from gcs_scripts.experiments.campaign.spec import load_spec

    (tmp_path / "my_cases.yaml").write_text(
        "controllers:\n  pd_eso_fast: {label: PD+ESO fast, fc: {observer: {enabled: true, beta: [200.0, 3800.0, "
        "54400.0]}}}\n", encoding="utf-8")
    (tmp_path / "spec.yaml").write_text(
        "name: c\ncase: step\ncases: my_cases.yaml\ncontrollers: [pd_eso, pd_eso_fast]\n"
        "dimensions:\n  fc.position.kd: {grid: [[5.0, 5.0, 5.0]]}\n", encoding="utf-8")
    spec = load_spec(tmp_path / "spec.yaml")
    assert spec.total == 2
    assert spec.base("fc", "pd_eso_fast")["observer"]["beta"] == [200.0, 3800.0, 54400.0]
    assert spec.base("fc", "pd_eso")["observer"]["beta"] == [100.0, 950.0, 6800.0]
    (tmp_path / "other.yaml").write_text(
        "controllers:\n  pd_eso_fast: {label: PD+ESO fast, fc: {observer: {enabled: true, beta: [300.0, 3800.0, "
        "54400.0]}}}\n", encoding="utf-8")
    other = load_spec(tmp_path / "spec.yaml", cases=tmp_path / "other.yaml")  # --cases wins over the spec's
    assert other.base("fc", "pd_eso_fast")["observer"]["beta"][0] == 300.0
    assert other.digest != spec.digest


def test_grid_linspace_and_geomspace_spread_values():
    spec = _spec(samples=1, controllers=["pd"], dimensions={
        "scenario.disturbance[0].amplitude": {"grid": {"linspace": [0.5, 2.0, 4]}},
        "fc.observer.delta": {"grid": {"geomspace": [0.001, 0.1, 3]}}})
    amps = sorted({r.values["scenario.disturbance[0].amplitude"] for r in spec.runs()})
    deltas = sorted({r.values["fc.observer.delta"] for r in spec.runs()})
    assert amps == [0.5, 1.0, 1.5, 2.0]
    assert deltas == pytest.approx([0.001, 0.01, 0.1], rel=1e-12)
    assert spec.total == 12
    with pytest.raises(SpecError, match=r"grid takes a list of values, \{linspace"):
        _spec(dimensions={"fc.observer.delta": {"grid": {"geomspace": [0.0, 0.1, 3]}}})


def test_sweeping_the_cases_gain_set_flies_its_gains():
    spec = _spec(samples=1, controllers=["pd"], fixed={"scenario.duration_s": 0.5},
                 dimensions={"scenario.gains": {"grid": ["case_I", "case_II"]}})
    a, b = (run_case(spec.book, "z_gust", controller="pd", scenario_overrides=r.scenario_overrides)
            for r in spec.runs())
    assert not np.array_equal(a.u_cmd, b.u_cmd)
    direct = run_case(load_cases(overrides={"cases": {"z_gust": {"gains": "case_II", "duration_s": 0.5}}}),
                      "z_gust", controller="pd")
    assert np.array_equal(b.state, direct.state)
    with pytest.raises(SpecError, match=r"scenario\.gains = 'case_III': not one of the gain sets case_I, case_II"):
        _spec(dimensions={"scenario.gains": {"grid": ["case_III"]}})


def test_world_keys_sweep_and_each_runs_seed_drives_its_noise():
    from gcs_scripts.experiments.campaign.runner import run_case_args

    spec = _spec(samples=2, controllers=["pd_eso"],
                 fixed={"scenario.duration_s": 0.6, "scenario.initial_position_m": [5.0, 5.0, 10.0]},
                 dimensions={"scenario.world.sensors.position.noise_sigma[2]": {"grid": [0.0, 0.01]},
                             "scenario.world.wind.mean_mps[0]": {"grid": [2.0]}})
    quiet0, quiet1, noisy0, noisy1 = (run_case(spec.book, **run_case_args(spec, r)) for r in spec.runs())
    assert spec.run(2).scenario_overrides["world"]["sensors"] == {"position": {"noise_sigma": [0.0, 0.0, 0.01]}}
    assert np.array_equal(quiet0.state, quiet1.state)  # no noise: the seed changes nothing
    assert not np.array_equal(noisy0.state, noisy1.state)  # noise: each run's seed draws its own
    assert not np.array_equal(quiet0.state, noisy0.state)
    again = run_case(spec.book, **run_case_args(spec, spec.run(3)))
    assert np.array_equal(again.state, noisy1.state)
    with pytest.raises(SpecError, match=r"scenario\.world\.sensors\.position\.noise_sigma\.2 = 20\.0: Input should "
                                        r"be less than or equal to 10"):
        _spec(dimensions={"scenario.world.sensors.position.noise_sigma[2]": {"grid": [20.0]}})
    with pytest.raises(SpecError, match="world: world = 'realistc': not one of"):
        _spec(world="realistc")


def test_a_dimension_sets_one_failure_windows_onset_in_the_spec_world():
    """The spec's world schedules the odometry drifting (vio wrong); ``scenario.world.faults[0].start_s`` sweeps its
    onset: each run holds its point exactly until its own onset and is pushed off it after (0.5 m/s of drift the
    controller follows); an onset beyond the window's range is refused before flying."""
    from gcs_scripts.experiments.campaign.runner import run_case_args

    drift = {"faults": [{"unit": "vio", "type": "wrong", "start_s": 9.0}]}
    spec = _spec(samples=1, controllers=["pd_eso"], world=drift,
                 fixed={"scenario.duration_s": 0.8, "scenario.initial_position_m": [5.0, 5.0, 10.0]},
                 dimensions={"scenario.world.faults[0].start_s": {"grid": [0.2, 0.4]}})
    for run, onset in zip(spec.runs(), (0.2, 0.4), strict=True):
        assert run.scenario_overrides["world"]["faults"][0]["start_s"] == onset
        trace = run_case(spec.book, **run_case_args(spec, run))
        off = np.abs(trace.state[:, 0] - 5.0)
        assert off[trace.t_s < onset - 1e-9].max() < 1e-9 and off[-1] > 1e-3, onset
    with pytest.raises(SpecError, match=r"scenario\.world\.faults\.0\.start_s = 2000000\.0"):
        _spec(world=drift, dimensions={"scenario.world.faults[0].start_s": {"grid": [2e6]}})
