"""The campaigns shipped in campaigns/ validate against today's configuration schemas and sweep what they say."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_scripts.experiments.campaign.spec import load_spec

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"


@pytest.mark.parametrize("path", sorted(p for p in CAMPAIGNS.glob("*.yaml") if not p.stem.startswith("tune_")),
                         ids=lambda p: p.stem)
def test_shipped_campaign_validates_with_unique_runs(path):
    spec = load_spec(path)
    assert spec.name == path.stem
    runs = spec.runs()
    assert len(runs) == spec.total > 0
    assert len({r.run_id for r in runs}) == len(runs)


def test_gust_robustness_sweeps_amplitude_onset_and_mass_for_pd_and_pd_eso():
    spec = load_spec(CAMPAIGNS / "gust_robustness.yaml")
    assert spec.controllers == ("pd", "pd_eso")
    assert [d.key for d in spec.dimensions] == ["scenario.disturbance[0].amplitude",
                                                "scenario.disturbance[0].start_s",
                                                "scenario.world.mismatch.mass_scale"]
    run = spec.run(spec.samples)  # PD+ESO's first run flies PD's first sample
    assert run.controller == "pd_eso"
    assert run.values == spec.run(0).values
    assert run.scenario_overrides["disturbance"][0]["end_s"] == 9.5


def test_eso_noise_sweeps_sensor_noise_and_observer_bandwidth_for_pd_and_pd_eso():
    spec = load_spec(CAMPAIGNS / "eso_noise.yaml")
    assert spec.controllers == ("pd", "pd_eso")
    keys = [d.key for d in spec.dimensions]
    assert keys[:2] == ["scenario.world.sensors.position.noise_sigma", "fc.observer.bandwidth_radps"]
    assert spec.total == 2 * 4 * 4 * spec.samples
    noisy = next(r for r in spec.runs() if r.values[keys[0]] == [0.01, 0.01, 0.01])
    assert noisy.scenario_overrides["world"] == {"sensors": {"position": {"noise_sigma": [0.01, 0.01, 0.01]}}}


def test_tune_robust_tunes_pd_eso_robust_over_the_issues_distribution():
    """campaigns/tune_robust.yaml (a ``sitl tune`` spec): wind 1-10 m/s, light or moderate turbulence, position
    noise 2-15 mm, mass x0.85-1.3, motor lag 15-40 ms, delay 2-10 ms; helix RMS and z-gust peak; margins."""
    from gcs_scripts.experiments.tune.spec import load_tune_spec

    spec = load_tune_spec(CAMPAIGNS / "tune_robust.yaml")
    d = spec.data
    assert d.start == "pd_eso_robust" and d.cases == ("helix", "z_gust") and d.samples * len(d.cases) == 100
    dims = d.dimensions
    assert dims["scenario.world.wind.mean_mps[0]"] == {"uniform": [1.0, 10.0]}
    assert dims["scenario.world.wind.turbulence"] == {"choice": ["light", "moderate"]}
    noise = [v[0] for v in dims["scenario.world.sensors.position.noise_sigma"]["choice"]]
    tau = [v[0] for v in dims["scenario.world.actuators.tau_s"]["choice"]]
    assert (min(noise), max(noise), min(tau), max(tau)) == (0.002, 0.015, 0.015, 0.04)
    assert dims["scenario.world.mismatch.mass_scale"] == {"uniform": [0.85, 1.3]}
    assert dims["scenario.world.sensors.delay_steps"]["choice"] == list(range(2, 11))
    assert (d.constraints.phase_margin_deg, d.constraints.gain_margin_db, d.constraints.max_diverged) == (30, 6, 0)
    assert {(t.case, t.metric, t.stat, t.max) for t in d.targets} == {
        ("helix", "rms_error_5_10s_m", "p90", 0.09), ("z_gust", "peak_deviation_m", "p90", 0.18)}
    assert d.holdout.seed != d.seed and d.worst_no_worse_than == "pd_lag"
    assert spec.start_values()["att_kp"] == 196.0  # the start's roll/pitch kp, within its bounds
