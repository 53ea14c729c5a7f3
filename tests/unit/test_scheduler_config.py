from __future__ import annotations

from pathlib import Path

import pytest

from fc.config import ConfigError, load_config
from fc.config import load_config as load_fc_config
from fc.scheduler import Divider
from gcs_scripts.experiments.cases import load_cases
from simlink.config import load_config as load_sim_config


def test_divider_ticks_at_its_rate_on_a_fake_clock() -> None:
    div = Divider(100)
    ticks = [t for t in range(0, 1_000_000, 1000) if div.due(t)]
    assert len(ticks) == 100 and ticks[:3] == [0, 10_000, 20_000]


def test_divider_runs_once_when_late_and_realigns() -> None:
    div = Divider(500)
    assert div.due(0) and not div.due(1000) and div.due(2000)
    assert div.due(9_500)  # late by several periods: one run, not a burst
    assert not div.due(9_900) and div.due(10_000)
    with pytest.raises(ValueError, match="divide"):
        Divider(300)


def test_defaults_reproduce_the_paper() -> None:
    cfg = load_config()
    assert cfg.observer.beta == (100.0, 950.0, 6800.0)
    assert cfg.limits.bounds == (39.2, 1000.0, 1000.0, 1000.0)
    assert (cfg.rates.position_hz, cfg.rates.attitude_hz, cfg.rates.observer_hz) == (100, 500, 500)
    assert load_sim_config().vehicle.mass_kg == 1.06


@pytest.mark.parametrize(
    ("override", "expected"),
    [
        ({"observer": {"betas": [1, 2, 3]}}, "observer.betas = [1, 2, 3]: Unexpected keyword argument"),
        ({"position": {"kp": [1.0, "a", 3.0]}}, "position.kp.1 = 'a': Input should be a valid number"),
        ({"limits": {"tilt_max_deg": 95.0}}, "limits.tilt_max_deg = 95.0: Input should be less than or equal to 89"),
        ({"rates": {"attitude_hz": 333}}, "rates.attitude_hz=333 must divide 1000000"),
        ({"observer": {"enabled": "yes"}}, "observer.enabled = 'yes': Input should be a valid boolean"),
    ],
)
def test_bad_config_names_key_value_and_range(override: dict, expected: str) -> None:
    with pytest.raises(ConfigError) as info:
        load_config(overrides=override)
    assert expected in str(info.value)


def test_bad_config_file_is_named(tmp_path: Path) -> None:
    path = tmp_path / "fc.yaml"
    path.write_text("position:\n  kd: [1.0, 2.0, -1.0]\n")
    with pytest.raises(ConfigError, match=r"fc.yaml: position.kd.2 = -1.0: Input should be greater than or equal"):
        load_config(path)
    path.write_text("position: [unclosed\n")
    with pytest.raises(ConfigError, match="cannot read configuration"):
        load_config(path)
    path.write_text("- a list\n")
    with pytest.raises(ConfigError, match="top level must be a mapping"):
        load_config(path)


def test_cases_reference_known_gain_sets() -> None:
    book = load_cases()
    assert book.gain_sets["case_II"].kp == (10.0, 20.0, 35.0)
    with pytest.raises(ConfigError, match="not one of gain_sets"):
        load_cases(overrides={"cases": {"step": {"gains": "case_III"}}})
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kg = 0\.0"):
        load_sim_config(overrides={"vehicle": {"mass_kg": 0.0}})


def test_named_controllers_lay_their_fc_configuration_over_the_case_gains() -> None:
    book = load_cases()
    pd = load_fc_config(overrides=book.controller_overrides("helix", controller="pd"))
    eso = load_fc_config(overrides=book.controller_overrides("helix", controller="pd_eso"))
    assert (pd.observer.enabled, eso.observer.enabled) == (False, True)
    assert pd.position.kp == eso.position.kp == (10.0, 20.0, 35.0)  # Table 2 Case II
    with pytest.raises(KeyError, match="not one of"):
        book.controller_overrides("helix", controller="pid")


def test_a_controller_with_an_invalid_fc_key_is_refused_by_name() -> None:
    bad = {"controllers": {"pd_fast": {"label": "PD fast", "fc": {"position": {"kp": [-1.0, 5.0, 5.0]}}}}}
    with pytest.raises(ConfigError, match=r"controllers\.pd_fast\.fc: .*position\.kp"):
        load_cases(overrides=bad)


def test_each_named_controller_is_one_configuration_in_every_world() -> None:
    """cases.yaml: a controller does not know its world. PD tuned for lag and delay flies the attitude gains the
    realistic world's lag allows and its own Case II row; the robust configuration flies its own rows; the
    paper's PD and PD+ESO fly Table 2; a controller's rows name gain sets of the book; a world key is refused."""
    book = load_cases()
    pd = load_fc_config(overrides=book.controller_overrides("helix", controller="pd"))
    assert pd.position.kp == (10.0, 20.0, 35.0) and pd.attitude.kp == (10000.0, 10000.0, 5.0)
    lag = load_fc_config(overrides=book.controller_overrides("helix", controller="pd_lag"))
    assert lag.position.kp == (10.0, 10.0, 100.0) and lag.position.kd == (6.0, 6.0, 25.0)
    assert lag.attitude.kp == (196.0, 196.0, 5.0) and lag.attitude.kd == (28.0, 28.0, 5.0)
    assert lag.attitude.feedforward is True and lag.observer.enabled is False
    lag_step = load_fc_config(overrides=book.controller_overrides("step", controller="pd_lag"))
    assert lag_step.position.kp == (5.0, 5.0, 5.0)  # no row of its own for Case I: Table 2's
    paper_eso = load_fc_config(overrides=book.controller_overrides("helix", controller="pd_eso"))
    assert paper_eso.attitude.kp == (10000.0, 10000.0, 5.0) and paper_eso.position.kp == (10.0, 20.0, 35.0)
    robust = load_fc_config(overrides=book.controller_overrides("z_gust", controller="pd_eso_robust"))
    assert robust.observer.bandwidth_radps[2] > 0.0 and robust.observer.compensation[3] == 0.0
    assert robust.position.kp == (5.0, 5.0, 5.0)
    robust_helix = load_fc_config(overrides=book.controller_overrides("helix", controller="pd_eso_robust"))
    assert robust_helix.position.kp == (5.0, 5.0, 10.0) and robust_helix.position.kd == (5.0, 5.0, 3.0)
    assert book.label("pd_eso_robust") == "PD+ESO robust"
    bad_row = {"controllers": {"pd": {"gain_sets": {"case_IX": {"kp": [1.0] * 3, "kd": [1.0] * 3}}}}}
    with pytest.raises(ConfigError, match=r"controllers\.pd\.gain_sets\.case_IX: not one of gain_sets"):
        load_cases(overrides=bad_row)
    with pytest.raises(ConfigError, match=r"controllers\.pd\.worlds"):
        load_cases(overrides={"controllers": {"pd": {"worlds": {"realistic": {}}}}})
    with pytest.raises(ConfigError, match="world_gain_sets"):
        load_cases(overrides={"world_gain_sets": {"realistic": {}}})
