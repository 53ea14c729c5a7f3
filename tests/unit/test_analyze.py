"""sitl analyze (gcs_scripts.experiments.analyze) against loops with known answers, and against the simulation."""

from __future__ import annotations

import math

import numpy as np
import pytest

from fc.config import load_config
from gcs_scripts.cli import main
from gcs_scripts.experiments import analyze as an
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from sitl_common.config import merge

# Loop rates so high that the holds and the observer step are microseconds: the ideal world's loop is then the
# continuous double integrator under PD; no drag in the controller's model (c = 0).
FAST = {"rates": {"position_hz": 100_000, "attitude_hz": 100_000, "observer_hz": 100_000},
        "model": {"drag_xyz_kgps": [0.0, 0.0, 0.0]}}


def _slow_poles(result: an.ChannelResult, config: object, world: an.LoopWorld, channel: int) -> np.ndarray:
    closed = an._system(config, world, channel, open_loop=False)  # type: ignore[arg-type]
    poles = closed.poles()
    return np.sort_complex(poles[np.abs(poles) < 1000.0])  # drop the Pade poles of the microsecond delays


def test_double_integrator_under_pd_has_the_analytic_poles_margins_and_noise_gain() -> None:
    """z'' = u, u = -kp z - kd z' with kp = kd = 1: poles -1/2 +- j sqrt(3)/2; crossover w^4 = w^2 + 1
    (w = 1.272 rad/s), PM = atan(w) = 51.83 deg, no phase crossover (GM infinite), delay margin PM / w; noise to
    command -kp s^2 / (s^2 + s + 1), whose peak is 2 / sqrt(3) at w = sqrt(2)."""
    config = load_config(None, overrides=merge(FAST, {"observer": {"enabled": False},
                                                      "position": {"kp": [1.0, 1.0, 1.0], "kd": [1.0, 1.0, 1.0]}}))
    world = an.WORLDS["ideal"]
    r = an.analyze_channel(config, world, 2)
    assert r.stable
    poles = _slow_poles(r, config, world, 2)
    assert poles == pytest.approx([complex(-0.5, -math.sqrt(3) / 2), complex(-0.5, math.sqrt(3) / 2)], abs=1e-3)
    wc = math.sqrt((1 + math.sqrt(5)) / 2)
    assert r.crossover_radps == pytest.approx(wc, rel=2e-3)
    assert r.phase_margin_deg == pytest.approx(math.degrees(math.atan(wc)), abs=0.1)
    assert math.isinf(r.gain_margin_db)
    assert r.delay_margin_ms == pytest.approx(math.atan(wc) / wc * 1e3, rel=5e-3)
    assert r.noise_peak_gain == pytest.approx(2 / math.sqrt(3), rel=1e-3)
    assert not r.circle["applies"]


def test_linear_eso_loop_separates_into_the_pd_poles_and_the_observer_triple_pole() -> None:
    """With the model exact, the estimation error obeys its own dynamics (s + w)^3 whatever the command: the
    closed loop's poles are the PD's and the observer's. A linear ESO's sector is [1, 1]: the circle criterion
    is then the loop's stability."""
    w = 20.0
    config = load_config(None, overrides=merge(FAST, {
        "position": {"kp": [4.0, 4.0, 4.0], "kd": [4.0, 4.0, 4.0]},
        "observer": {"bandwidth_radps": [w] * 6}}))
    world = an.WORLDS["ideal"]
    r = an.analyze_channel(config, world, 2)
    poles = _slow_poles(r, config, world, 2)
    assert len(poles) == 5
    # (s + 2)^2 (s + w)^3. Compared as polynomial coefficients: a triple root moves by the cube root of any
    # perturbation (here the microsecond delays' Pade poles), its coefficients only by the perturbation.
    assert np.poly(poles).real == pytest.approx(np.polymul(np.poly([-2.0, -2.0]), np.poly([-w] * 3)), rel=2e-3)
    slow = poles[np.abs(poles) < 5.0]
    assert slow == pytest.approx([-2.0, -2.0], abs=0.05)
    assert r.circle["applies"] and r.circle["linear"] and r.circle["passed"]


def test_a_gain_set_the_simulation_shows_unstable_is_flagged_unstable() -> None:
    """PD alone in the realistic world (25 ms motors, 7 ms of delays): with the paper's attitude gains (wn = 100
    rad/s) the simulation diverges (hundreds of metres in 10 s) and analyze finds roll/pitch unstable; with the
    case book's PD tuned for lag and delay (kp 196, kd 28) both agree it holds."""
    book = load_cases()
    world = an.load_world("realistic")
    verdicts = {}
    for settings in ("pd", "pd_lag"):  # the paper's PD, and PD tuned for lag and delay
        config = load_config(None, overrides=book.controller_overrides("yaw_gust", controller=settings))
        loops = [an.analyze_channel(config, world, c, circle=False) for c in (3, 4)]
        with np.errstate(all="ignore"):
            trace = run_case(book, "yaw_gust", controller=settings, world="realistic")
        assert trace is not None
        late = np.linalg.norm(trace.pos - trace.ref_pos, axis=1)[-2000:]  # the last 2 s
        verdicts[settings] = ([r.stable for r in loops], min(r.phase_margin_deg for r in loops),
                              float(np.nanmax(late)))
    assert verdicts["pd"][0] == [False, False] and verdicts["pd"][1] < 0.0
    assert not verdicts["pd"][2] < 10.0  # diverged (or not finite)
    assert verdicts["pd_lag"][0] == [True, True] and verdicts["pd_lag"][1] > 30.0
    assert verdicts["pd_lag"][2] < 1.0


def test_the_papers_attitude_loop_loses_its_phase_margin_to_the_realistic_worlds_lag_and_delay() -> None:
    book = load_cases()
    config = load_config(None, overrides=book.controller_overrides("step", controller="pd"))
    ideal = an.analyze_channel(config, an.WORLDS["ideal"], 3)
    real = an.analyze_channel(config, an.load_world("realistic"), 3)
    assert ideal.stable and ideal.phase_margin_deg > 45.0
    assert not real.stable and real.phase_margin_deg < 0.0


def test_the_papers_eso_passes_the_circle_criterion_only_near_its_linear_zone() -> None:
    """Table 3 with delta = 0.01: inside |e| <= delta the sector is [delta^(alpha3-1), delta^(alpha3-1)] (the
    linear loop, stable); over |e| <= 1 the fal gain falls to 1 and the frozen loops at the low end are unstable."""
    book = load_cases()
    config = load_config(None, overrides=book.controller_overrides("step", controller="pd_eso"))
    c = an.circle_criterion(config, an.WORLDS["ideal"], 2, e_max=1.0)
    assert c["sector"] == pytest.approx([1.0, 0.01 ** -0.75])
    assert not c["passed"] and c["unstable_k"]
    assert 0.01 < c["e_max_pass"] < 1.0
    inside = an.circle_criterion(config, an.WORLDS["ideal"], 2, e_max=0.01)
    assert inside["passed"] and inside["margin"] > 0.0


def test_cli_analyze_prints_the_table_and_refuses_an_unknown_world(capsys: pytest.CaptureFixture[str]) -> None:
    """PD tuned for lag and delay (cases.yaml) in the realistic world: every loop stable (the paper's attitude
    gains are not: the test above)."""
    assert main(["analyze", "--controller", "pd_lag", "--case", "step", "--world", "realistic"]) == 0
    out = capsys.readouterr().out
    assert "## step / pd_lag in world 'realistic'" in out and "| roll | yes |" in out
    assert "0 unstable channel loop(s)" in out
    assert main(["analyze", "--world", "nowhere"]) == 2
    assert "world = 'nowhere': not one of" in capsys.readouterr().err


def test_cli_analyze_json_is_the_table_as_numbers(tmp_path, capsys: pytest.CaptureFixture[str]) -> None:
    """``--json FILE``: strict JSON (no NaN or Infinity) by case, controller and channel, with the world it was
    analysed in; each channel's stability, margins and noise gains are the printed table's, to its digits."""
    import json

    out = tmp_path / "analyze.json"
    assert main(["analyze", "--controller", "pd_lag", "--case", "step", "--world", "realistic", "--json",
                 str(out)]) == 0
    table = capsys.readouterr().out

    def strict(name: str) -> None:
        raise AssertionError(f"{name} in the JSON")

    doc = json.loads(out.read_text(encoding="utf-8"), parse_constant=strict)
    assert list(doc) == ["step"] and list(doc["step"]) == ["pd_lag"]
    run = doc["step"]["pd_lag"]
    assert run["world"]["name"] == "realistic" and run["world"]["motor_tau_s"] > 0.0
    assert list(run["channels"]) == ["x", "y", "z", "roll", "pitch", "yaw"]
    for name, ch in run["channels"].items():
        assert ch["channel"] == name and ch["stable"] is True
        assert len(ch["rightmost_poles"]) >= 1 and all(re < 0.0 for re, _ in ch["rightmost_poles"])
        row = (f"| {name} | yes | ", f" | {ch['gain_margin_db']:.1f} | {ch['phase_margin_deg']:.1f} | "
               f"{ch['crossover_radps']:.1f} | {ch['delay_margin_ms']:.1f} | {ch['noise_rms_gain']:.4g} | "
               f"{ch['noise_to_command_rms']:.4g} | ")
        assert any(line.startswith(row[0]) and row[1] in line for line in table.splitlines()), (row, table)
