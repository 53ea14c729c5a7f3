"""The campaigns shipped in campaigns/ validate against today's configuration schemas and sweep what they say."""

from __future__ import annotations

from pathlib import Path

import pytest

from gcs_scripts.campaign.spec import load_spec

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
                                                "scenario.disturbance[0].start_s", "sim.vehicle.mass_kg"]
    run = spec.run(spec.samples)  # PD+ESO's first run flies PD's first sample
    assert run.controller == "pd_eso"
    assert run.values == spec.run(0).values
    assert run.scenario_overrides["disturbance"][0]["end_s"] == 9.5
