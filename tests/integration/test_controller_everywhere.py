"""A named controller is one configuration in every runner and every world (issue 23): the same (case,
controller, world, seed) flies the same flight in ``sitl paper``, ``run_case``, a campaign, its replay and through
SITL, with a world given as a file; each records the configuration as flown (digest and file)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
import yaml

from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.campaign.executors import run_campaign
from gcs_scripts.experiments.campaign.replay import replay
from gcs_scripts.experiments.campaign.results import CampaignDir
from gcs_scripts.experiments.campaign.spec import load_spec
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.flown import digest, flown_config
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.paper import run_paper
from gcs_scripts.station.zygote import Zygote
from simlink.world.config import load_world, world_params


def _world_file(tmp_path: Path) -> Path:
    """The realistic world as a file, with another seed (its lookup by name found nothing here before)."""
    path = tmp_path / "my_realistic.yaml"
    path.write_text(yaml.safe_dump({**world_params(load_world("realistic")), "seed": 2}), encoding="utf-8")
    return path


def test_paper_run_case_campaign_and_replay_fly_a_controller_alike_in_a_world_file(tmp_path: Path) -> None:
    world = _world_file(tmp_path)
    book = load_cases()
    # sitl paper --world FILE --case helix --controller pd_lag: PD tuned for lag and delay flies there (it
    # diverged to hundreds of metres when the file's world found no gains by name)
    doc = run_paper(tmp_path / "paper", cases=("helix",), world=str(world), controllers=("pd_lag",), progress=False)
    ref = run_case(book, "helix", controller="pd_lag", world=world)
    assert ref is not None
    paper = doc["cases"]["helix"]["pd_lag"]
    assert paper["rms_error_5_10s_m"] == METRICS["helix"](ref)["rms_error_5_10s_m"]
    assert 0.02 < paper["rms_error_5_10s_m"] < 0.15 and paper["late_error_max_m"] < 1.0
    flown = doc["fc_configs"]["helix"]["pd_lag"]
    config = flown_config(book, "helix", controller="pd_lag")
    assert flown["digest"] == digest(config)
    as_file = load_fc_config(tmp_path / "paper" / flown["file"])  # sitl-fc --config takes it as is
    assert digest(as_file) == flown["digest"] and as_file.position.kp == (10.0, 10.0, 100.0)
    # a campaign of that world file: its row is run_case with the run's seed, and records the same configuration
    spec_path = tmp_path / "one.yaml"
    spec_path.write_text(yaml.safe_dump({"name": "one", "case": "helix", "controllers": ["pd_lag"], "seed": 3,
                                         "world": str(world)}), encoding="utf-8")
    spec = load_spec(spec_path)
    run_campaign(spec, tmp_path / "camp", workers=1, progress=False)
    (row,) = CampaignDir(tmp_path / "camp").table().to_pylist()
    seeded = run_case(book, "helix", controller="pd_lag", world=world, seed=row["seed"])
    assert seeded is not None
    assert row["status"] == "ok" and row["rms_error_5_10s_m"] == METRICS["helix"](seeded)["rms_error_5_10s_m"]
    assert row["fc_digest"] == flown["digest"]
    assert digest(load_fc_config(tmp_path / "camp" / row["fc_file"])) == row["fc_digest"]
    again = replay(tmp_path / "camp", row["run_id"], tmp_path / "replay")
    assert again.agrees and again.row["rms_error_5_10s_m"] == row["rms_error_5_10s_m"]
    assert json.loads((tmp_path / "replay" / "row.json").read_text())["replay"]["fc_digest"] == row["fc_digest"]


def test_a_controller_file_flies_as_a_named_controller_in_paper_and_campaigns(tmp_path: Path) -> None:
    """A plain fc YAML (what ``sitl tune`` writes as tuned.yaml) is a controller: its stem names it; its position
    gains fly in every case."""
    book = load_cases()
    mine = tmp_path / "mine.yaml"
    mine.write_text(yaml.safe_dump(book.controller_overrides("z_gust", controller="pd_lag")), encoding="utf-8")
    doc = run_paper(tmp_path / "paper", cases=("z_gust",), controllers=(str(mine),), progress=False)
    ref = run_case(book, "z_gust", controller="pd_lag")
    assert ref is not None
    assert doc["cases"]["z_gust"]["mine"]["peak_deviation_m"] == METRICS["z_gust"](ref)["peak_deviation_m"]
    spec_path = tmp_path / "spec.yaml"
    spec_path.write_text(yaml.safe_dump({"name": "f", "case": "z_gust", "controllers": ["mine.yaml", "pd_lag"]}),
                         encoding="utf-8")
    spec = load_spec(spec_path)
    assert spec.controllers == ("mine", "pd_lag")
    bad = tmp_path / "bad.yaml"
    bad.write_text("attitude: {kd: [-1.0, 1.0, 1.0]}\n", encoding="utf-8")
    spec_path.write_text(yaml.safe_dump({"name": "f", "case": "z_gust", "controllers": ["bad.yaml"]}),
                         encoding="utf-8")
    with pytest.raises(Exception, match=r"bad\.yaml: .*attitude\.kd"):
        load_spec(spec_path)


def test_sitl_up_refuses_a_bad_fc_config_before_anything_starts(tmp_path: Path, capsys: pytest.CaptureFixture[str]
                                                                ) -> None:
    from gcs_scripts.cli import main

    bad = tmp_path / "bad.yaml"
    bad.write_text("attitude: {kd: [-1.0, 1.0, 1.0]}\n", encoding="utf-8")
    assert main(["up", "--fc-config", str(bad)]) == 2
    assert "attitude.kd.0 = -1.0: Input should be greater than or equal to 0" in capsys.readouterr().err


@pytest.mark.sitl
def test_a_controller_flies_the_same_through_sitl_in_a_world_file(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """Through simlink + fc, PD tuned for lag and delay on 2 s of the helix in the world file: the in-process
    flight up to the link's float32."""
    from gcs_scripts.experiments.sitl_flight import fly_case_sitl

    world = load_world(_world_file(tmp_path))
    book = load_cases(overrides={"cases": {"helix": {"duration_s": 2.0}}})
    sitl = fly_case_sitl(book, "helix", controller="pd_lag", flight_dir=tmp_path / "flight", world=world,
                         zygote=sitl_zygote)
    ref = run_case(book, "helix", controller="pd_lag", world=world)
    assert ref is not None
    steps = ref.state[::2]
    assert len(sitl.t_s) == len(steps) == 1001
    assert abs(sitl.state[:, :3] - steps[:, :3]).max() < 1e-4
    fc_yaml = yaml.safe_load((tmp_path / "flight" / "fc.yaml").read_text())
    assert fc_yaml["position"]["kp"] == [10.0, 10.0, 100.0] and fc_yaml["attitude"]["kp"] == [196.0, 196.0, 5.0]
