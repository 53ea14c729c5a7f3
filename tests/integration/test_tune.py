"""``sitl tune`` on tiny specs (2 s hovers under a 1 s z gust, 4 worlds per trial): refusal of a bad spec, pruning
on the margins before flying, the same trials' values on the local pool and on a Dask cluster of two workers, a
killed tune resuming, and its outputs (tuned.yaml flies as a controller; report.md)."""

from __future__ import annotations

import copy
from pathlib import Path

import optuna
import pytest
import yaml

from fc.config import load_config as load_fc_config
from gcs_scripts.experiments.campaign.spec import SpecError
from gcs_scripts.experiments.cases import load_cases, with_controllers
from gcs_scripts.experiments.flown import digest
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.tune.report import write_outputs
from gcs_scripts.experiments.tune.spec import build_tune_spec
from gcs_scripts.experiments.tune.study import open_study, run_study
from sitl_common.config import ConfigError

TINY = {
    "name": "tiny",
    "start": "pd_eso_robust",
    "cases": ["z_gust"],
    "world": "realistic",
    "samples": 4,
    "seed": 11,
    "divergence": {"max_error_m": 2.0},
    "fixed": {"scenario.duration_s": 2.0, "scenario.initial_position_m": [5.0, 5.0, 10.0],
              "scenario.disturbance[0].start_s": 0.5, "scenario.disturbance[0].end_s": 1.5},
    "dimensions": {"scenario.world.mismatch.mass_scale": {"uniform": [0.85, 1.3]}},
    "params": {"kp_z": {"keys": ["fc.position.kp[2]"], "low": 2.0, "high": 20.0, "log": True}},
    "objective": [{"case": "z_gust", "metric": "peak_deviation_m", "quantile": 0.9, "weight": 1.0}],
    # the start's roll/pitch loops keep 25 deg at the realistic world (sitl analyze): 20 lets it fly
    "constraints": {"phase_margin_deg": 20.0, "gain_margin_db": 6.0},
    "optimizer": {"sampler": "tpe", "trials": 3, "seed": 1},
    "holdout": {"samples": 4, "seed": 12, "compare": ["pd_lag"]},
    "targets": [{"case": "z_gust", "metric": "peak_deviation_m", "stat": "p90", "max": 0.5}],
    "worst_no_worse_than": "pd_lag",
}


def _values(study: optuna.Study) -> list[tuple[int, str, float | None, dict]]:
    return [(t.number, t.state.name, t.value, t.params) for t in study.trials]


def test_a_bad_tune_spec_is_refused_naming_each_key_and_range(tmp_path: Path,
                                                               capsys: pytest.CaptureFixture[str]) -> None:
    from gcs_scripts.cli import main

    path = tmp_path / "t.yaml"
    path.write_text(yaml.safe_dump({**TINY, "trials": 3}), encoding="utf-8")
    assert main(["tune", str(path), "--out", str(tmp_path / "out")]) == 2  # sitl tune: nothing flies
    assert "t.yaml: trials = 3: Unexpected keyword argument" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()
    bad = copy.deepcopy(TINY)
    bad["optimizer"]["sampler"] = "grid"
    bad["params"]["kp_z"]["low"] = 30.0  # above high
    with pytest.raises(ConfigError) as err:
        build_tune_spec(bad, source="t.yaml")
    assert "t.yaml: optimizer.sampler = 'grid': Input should be 'tpe' or 'cmaes'" in str(err.value)
    assert "low < high needed, got [30, 20]" in str(err.value) and "t.yaml: params.kp_z = " in str(err.value)
    bad = copy.deepcopy(TINY)
    bad["params"]["att"] = {"keys": ["fc.attitude.kd[0]"], "low": -5.0, "high": 10.0}
    bad["holdout"]["seed"] = 11
    with pytest.raises(SpecError, match=r"holdout\.seed = 11: must differ from seed"):
        build_tune_spec(bad, source="t.yaml")
    del bad["holdout"]
    with pytest.raises(SpecError, match=r"params\.att: bound -5: .*attitude\.kd.*greater than or equal to 0"):
        build_tune_spec(bad, source="t.yaml")
    bad = copy.deepcopy(TINY)
    bad["objective"][0]["metric"] = "rms_error_5_10s_m"
    with pytest.raises(SpecError, match=r"metric 'rms_error_5_10s_m' of case z_gust: not one of .*peak_deviation_m"):
        build_tune_spec(bad, source="t.yaml")


def test_a_candidate_short_of_the_margins_is_pruned_before_it_flies(tmp_path: Path) -> None:
    strict = {**TINY, "constraints": {"phase_margin_deg": 30.0, "gain_margin_db": 6.0}}
    out = tmp_path / "tune"
    study = run_study(build_tune_spec(strict), out, trials=1, progress=False)
    (first,) = study.trials
    assert first.state.name == "PRUNED" and "roll PM 25.0 deg" in first.user_attrs["pruned"]
    assert first.constraints["phase_margin_deficit_deg"] == pytest.approx(5.0, abs=0.1)  # 25.0 deg of 30
    assert not (out / "flights").exists()  # nothing flew
    with pytest.raises(SpecError, match="made by a different tune spec"):
        open_study(build_tune_spec(TINY), out)


def test_local_and_dask_give_the_same_trials_values_a_killed_tune_resumes_and_writes_its_outputs(tmp_path: Path
                                                                                                  ) -> None:
    spec = build_tune_spec(TINY)
    out = tmp_path / "local"
    local = run_study(spec, out, executor="local", workers=2, progress=False)
    dask = run_study(spec, tmp_path / "dask", executor="dask", workers=2, progress=False)
    assert len(local.trials) == 3 and all(t.state.name == "COMPLETE" for t in local.trials)
    assert _values(local) == _values(dask)  # 3 trials x 4 flights: the same values on both
    assert local.trials[0].params == {"kp_z": 5.0}  # trial 0: the start controller
    assert 0.01 < local.trials[0].value < 0.5
    # a tune killed mid-trial leaves it running: resumed, it is failed and the same candidate flies again
    stale = local.ask()
    kp_z = stale.suggest_float("kp_z", 2.0, 20.0, log=True)
    study = run_study(spec, out, trials=4, progress=False)
    assert [t.state.name for t in study.trials] == ["COMPLETE"] * 3 + ["FAIL", "COMPLETE"]
    assert study.trials[4].params == {"kp_z": kp_z}
    result = write_outputs(spec, study, out)
    tuned = load_fc_config(out / "tuned.yaml")  # sitl-fc --config takes it as is
    best = min((t for t in study.trials if t.value is not None), key=lambda t: (t.value, t.number))
    assert result["best"] == best.number and tuned.position.kp[2] == pytest.approx(best.params["kp_z"])
    assert digest(tuned) == best.user_attrs["fc_digest"]
    # the tuned file is a controller of the case book: flown, it is the best trial's candidate
    layer, (name,) = with_controllers(None, [str(out / "tuned.yaml")])
    book = load_cases(overrides={**layer, "cases": {"z_gust": {"duration_s": 2.0}}})
    assert name == "tuned" and run_case(book, "z_gust", controller="tuned") is not None
    report = (out / "report.md").read_text()
    for text in ("![convergence](convergence.png)", "## Importance", "## Margins at the nominal world",
                 "| z_gust | peak_deviation_m | tuned |", "| z_gust | peak_deviation_m | pd_lag |", "## Checks"):
        assert text in report
    assert (out / "convergence.png").stat().st_size > 1000
    held = result["holdout"]["z_gust"]
    assert held["tuned"]["runs"] == held["pd_lag"]["runs"] == 4
    assert held["tuned"]["peak_deviation_m"]["max"] < held["pd_lag"]["peak_deviation_m"]["max"]
    assert yaml.safe_load((out / "tune.json").read_text())["digest"] == spec.digest
