"""report.md for the controllers flown: columns and labels from the metrics, realistic-world targets."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from gcs_scripts.experiments.report import controllers_of, evaluate, markdown, write_figures
from gcs_scripts.experiments.trace import Trace


def _doc(*, robust_late: float = 0.02, robust_yaw: float = 2.0) -> dict:
    cases = {
        "helix": {"pd_lag": {"rms_error_5_10s_m": 0.17, "late_error_max_m": 0.2},
                  "pd_eso": {"rms_error_5_10s_m": 370.0, "late_error_max_m": 500.0},
                  "pd_eso_robust": {"rms_error_5_10s_m": 0.09, "late_error_max_m": robust_late}},
        "yaw_gust": {"pd_lag": {"peak_deviation_deg": 25.0, "late_error_max_m": 0.3},
                     "pd_eso": {"peak_deviation_deg": math.nan, "late_error_max_m": math.inf},
                     "pd_eso_robust": {"peak_deviation_deg": robust_yaw, "late_error_max_m": 0.01}},
    }
    return {"mode": "in-process", "world": "realistic", "controllers": ["pd_lag", "pd_eso", "pd_eso_robust"],
            "labels": {"pd_lag": "PD lag-tuned", "pd_eso": "PD+ESO", "pd_eso_robust": "PD+ESO robust"}, "cases": cases}


def test_the_report_has_a_column_per_controller_flown_with_the_case_books_labels() -> None:
    doc = _doc()
    assert controllers_of(doc) == ("pd_lag", "pd_eso", "pd_eso_robust")
    text = markdown(doc)
    assert "# The paper's five cases: PD lag-tuned vs PD+ESO vs PD+ESO robust" in text
    assert "World: **realistic**" in text
    assert ("| target PD lag-tuned | PD lag-tuned | target PD+ESO | PD+ESO | target PD+ESO robust | PD+ESO robust |"
            in text)
    assert "| yaw_gust | peak_deviation_deg PD lag-tuned / PD+ESO robust | >= 5 | 12.5 ✅ |" in text
    assert "| helix | rms_error_5_10s_m PD+ESO robust <= PD lag-tuned | <= 0.17 | 0.09 ✅ |" in text


def test_realistic_targets_flag_a_diverged_flight_and_a_weak_cut() -> None:
    rows = {(r["case"], r["metric"], r["controller"]): r for r in evaluate(_doc())}
    assert rows[("helix", "nothing diverges", "pd_eso_robust")]["passed"]
    assert not rows[("helix", "rms_error_5_10s_m", "pd_lag")]["passed"]  # 0.17 > 0.10
    assert ("helix", "nothing diverges", "pd_eso") not in rows  # the paper's ESO is reported, not held
    bad = {(r["case"], r["metric"], r["controller"]): r for r in evaluate(_doc(robust_late=3.0, robust_yaw=6.0))}
    diverged = bad[("helix", "nothing diverges", "pd_eso_robust")]
    assert not diverged["passed"] and "late_error_max_m = 3 m" in diverged["detail"]
    cut = bad[("yaw_gust", "peak_deviation_deg PD lag-tuned / PD+ESO robust", "ratio")]
    assert not cut["passed"] and cut["value"] == 25.0 / 6.0


def test_the_ideal_world_report_keeps_the_papers_two_columns() -> None:
    doc = {"mode": "in-process", "world": "ideal", "cases": {
        "z_gust": {"pd": {"peak_z_m": 10.52, "peak_deviation_m": 0.52, "eso_90pct_s": 0.1, "eso_error_at_6s": 0.0},
                   "pd_eso": {"peak_z_m": 10.01, "peak_deviation_m": 0.02, "eso_90pct_s": 0.1,
                              "eso_error_at_6s": 0.0}}}}
    text = markdown(doc)
    assert "| case | metric | paper | target PD | PD | target PD+ESO | PD+ESO |" in text
    assert "| z_gust | peak_deviation_m PD / PD+ESO | >= 10 | 26 ✅ |" in text


def _trace(n: int, *, blow_up: float = 0.0) -> Trace:
    t = np.arange(n) * 0.002
    state = np.zeros((n, 12))
    state[:, 2] = 10.0 + blow_up * t**3
    ref = np.zeros((n, 3))
    ref[:, 2] = 10.0
    d = np.zeros((n, 6))
    d[(t >= 5.0) & (t < 7.0), 2] = 3.0
    eso = np.zeros((n, 6, 3))
    eso[:, 2, 2] = d[:, 2] + blow_up * t**3
    return Trace(t_s=t, state=state, ref_pos=ref, ref_yaw=np.zeros(n), u_cmd=np.zeros((n, 4)), d_inj=d,
                 d_true=d, eso=eso)


def test_figures_show_every_controller_flown_even_with_uneven_lengths_and_a_diverged_flight(tmp_path: Path) -> None:
    """SITL traces differ in length by a few samples; a diverged flight must not flatten the others' axes."""
    traces = {("z_gust", "pd"): _trace(5011), ("z_gust", "pd_eso"): _trace(5013, blow_up=1.0),
              ("z_gust", "pd_eso_robust"): _trace(5012)}
    written = write_figures(tmp_path, traces, labels={"pd_eso_robust": "PD+ESO robust"})
    assert sorted(p.name for p in written) == ["fig12_z_eso_estimate.png", "fig13_z_response.png"]
    assert all(p.stat().st_size > 10_000 for p in written)
