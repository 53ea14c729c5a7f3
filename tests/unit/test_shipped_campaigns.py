"""The campaigns shipped in campaigns/ validate against today's configuration schemas and sweep what they say."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_scripts.experiments.campaign.spec import load_spec

CAMPAIGNS = Path(__file__).resolve().parents[2] / "campaigns"


@pytest.mark.parametrize("path", sorted(CAMPAIGNS.glob("*.yaml")), ids=lambda p: p.stem)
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
