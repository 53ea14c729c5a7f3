"""report.md for the controllers flown: columns and labels from the metrics, realistic-world targets."""

from __future__ import annotations

import math

from gcs_scripts.report import controllers_of, evaluate, markdown


def _doc(*, robust_late: float = 0.02, robust_yaw: float = 2.0) -> dict:
    cases = {
        "helix": {"pd": {"rms_error_5_10s_m": 0.17, "late_error_max_m": 0.2},
                  "pd_eso": {"rms_error_5_10s_m": 370.0, "late_error_max_m": 500.0},
                  "pd_eso_robust": {"rms_error_5_10s_m": 0.09, "late_error_max_m": robust_late}},
        "yaw_gust": {"pd": {"peak_deviation_deg": 25.0, "late_error_max_m": 0.3},
                     "pd_eso": {"peak_deviation_deg": math.nan, "late_error_max_m": math.inf},
                     "pd_eso_robust": {"peak_deviation_deg": robust_yaw, "late_error_max_m": 0.01}},
    }
    return {"mode": "in-process", "world": "realistic", "controllers": ["pd", "pd_eso", "pd_eso_robust"],
            "labels": {"pd": "PD", "pd_eso": "PD+ESO", "pd_eso_robust": "PD+ESO robust"}, "cases": cases}


def test_the_report_has_a_column_per_controller_flown_with_the_case_books_labels() -> None:
    doc = _doc()
    assert controllers_of(doc) == ("pd", "pd_eso", "pd_eso_robust")
    text = markdown(doc)
    assert "# The paper's five cases: PD vs PD+ESO vs PD+ESO robust" in text
    assert "World: **realistic**" in text
    assert "| target PD | PD | target PD+ESO | PD+ESO | target PD+ESO robust | PD+ESO robust |" in text
    assert "| yaw_gust | peak_deviation_deg PD / PD+ESO robust | >= 5 | 12.5 ✅ |" in text
    assert "| helix | rms_error_5_10s_m PD+ESO robust <= PD | <= 0.17 | 0.09 ✅ |" in text


def test_realistic_targets_flag_a_diverged_flight_and_a_weak_cut() -> None:
    rows = {(r["case"], r["metric"], r["controller"]): r for r in evaluate(_doc())}
    assert rows[("helix", "nothing diverges", "pd_eso_robust")]["passed"]
    assert not rows[("helix", "rms_error_5_10s_m", "pd")]["passed"]  # 0.17 > 0.10
    assert ("helix", "nothing diverges", "pd_eso") not in rows  # the paper's ESO is reported, not held
    bad = {(r["case"], r["metric"], r["controller"]): r for r in evaluate(_doc(robust_late=3.0, robust_yaw=6.0))}
    diverged = bad[("helix", "nothing diverges", "pd_eso_robust")]
    assert not diverged["passed"] and "late_error_max_m = 3 m" in diverged["detail"]
    cut = bad[("yaw_gust", "peak_deviation_deg PD / PD+ESO robust", "ratio")]
    assert not cut["passed"] and cut["value"] == 25.0 / 6.0


def test_the_ideal_world_report_keeps_the_papers_two_columns() -> None:
    doc = {"mode": "in-process", "world": "ideal", "cases": {
        "z_gust": {"pd": {"peak_z_m": 10.52, "peak_deviation_m": 0.52, "eso_90pct_s": 0.1, "eso_error_at_6s": 0.0},
                   "pd_eso": {"peak_z_m": 10.01, "peak_deviation_m": 0.02, "eso_90pct_s": 0.1,
                              "eso_error_at_6s": 0.0}}}}
    text = markdown(doc)
    assert "| case | metric | paper | target PD | PD | target PD+ESO | PD+ESO |" in text
    assert "| z_gust | peak_deviation_m PD / PD+ESO | >= 10 | 26 ✅ |" in text
