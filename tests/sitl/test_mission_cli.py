"""``sitl mission FILE --out DIR`` (gcs_scripts.station.mission, the pymavlink mission example): a QGC .plan flown
through
the stack, its report (legs, path deviation, tracking error) and logs; WPL files parsed; bad files refused."""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_scripts.station.mission import PlanError, load_plan

DATA = Path(__file__).resolve().parents[1] / "data"


@pytest.mark.sitl
def test_sitl_mission_flies_a_plan_and_reports_each_leg(tmp_path: Path) -> None:
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "mission", str(DATA / "square.plan"),
                           "--out", str(out), "--param", "RTL_RETURN_ALT=4", "--param", "RTL_DESCEND_ALT=2"],
                          capture_output=True, text=True, timeout=180)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert "4 of 4 items reached" in proc.stdout
    report = json.loads((out / "legs.json").read_text(encoding="utf-8"))
    assert report["reached"] == [0, 1, 2, 3]
    legs = {leg["seq"]: leg for leg in report["legs"]}
    assert legs[0]["to_enu_m"] == pytest.approx([0.0, 0.0, 2.5], abs=1e-3)  # takeoff straight up
    assert legs[1]["to_enu_m"] == pytest.approx([0.0, 5.0, 2.5], abs=0.01)  # 5 m north (the plan's lat/lon)
    assert legs[2]["to_enu_m"] == pytest.approx([5.0, 5.0, 2.5], abs=0.01)
    for seq in (0, 1, 2):  # straight legs: flown on the line, the reference tracked within centimetres
        assert legs[seq]["reached"] and legs[seq]["path_deviation_max_m"] < 0.1, legs[seq]
        assert legs[seq]["tracking_error_rms_m"] < 0.05, legs[seq]
        assert legs[seq]["duration_s"] > 0.5
    # A 5 m leg at MPC_XY_CRUISE 5 m/s, MPC_ACC_HOR 3 m/s^2, MPC_JERK_AUTO 4 m/s^3: the jerk-limited profile
    # reaches neither (Ruckig: 3.44 s; unlimited jerk would be the 2.67 s trapezoid 5/5 + 5/3), plus settling.
    assert 3.4 < legs[1]["duration_s"] < 4.2
    for seq in (1, 2):  # the reference fed forward: within MPC_ACC_HOR and MPC_JERK_AUTO (defaults), reaching both
        assert legs[seq]["ref_acc_h_max_mps2"] == pytest.approx(3.0, rel=1e-3), legs[seq]
        assert legs[seq]["ref_jerk_h_max_mps3"] == pytest.approx(4.0, rel=0.01), legs[seq]
        assert legs[seq]["ref_jerk_h_max_mps3"] <= 4.0 * 1.001 and legs[seq]["ref_jerk_v_max_mps3"] < 0.01
    assert legs[0]["ref_jerk_v_max_mps3"] == pytest.approx(4.0, rel=0.01)  # the takeoff leg: vertical
    assert legs[3]["reached"]  # RTL: home and landed
    track = [r.split(",") for r in (out / "track.csv").read_text(encoding="utf-8").splitlines()[1:]]
    assert max(float(r[4]) for r in track) == pytest.approx(4.0, abs=0.2)  # --param RTL_RETURN_ALT=4 took
    for name in ("report.md", "track.csv", "path.png", "fc.mcap", "sim.mcap"):
        assert (out / name).stat().st_size > 0, name
    rows = (out / "track.csv").read_text(encoding="utf-8").splitlines()
    last = rows[-1].split(",")
    assert math.hypot(float(last[2]), float(last[3])) < 0.3 and abs(float(last[4])) < 0.05  # landed at home


@pytest.mark.sitl
def test_mpc_jerk_auto_set_by_param_is_the_peak_jerk_flown(tmp_path: Path) -> None:
    plan = json.loads((DATA / "square.plan").read_text(encoding="utf-8"))
    plan["mission"]["items"] = plan["mission"]["items"][:2]  # take off, 5 m north; the mission ends hovering
    path = tmp_path / "leg.plan"
    path.write_text(json.dumps(plan), encoding="utf-8")
    out = tmp_path / "run"
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "mission", str(path), "--out", str(out),
                           "--param", "MPC_JERK_AUTO=8"], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    leg = json.loads((out / "legs.json").read_text(encoding="utf-8"))["legs"][1]
    assert leg["reached"] and leg["ref_jerk_h_max_mps3"] == pytest.approx(8.0, rel=0.01), leg
    assert leg["ref_acc_h_max_mps2"] == pytest.approx(3.0, rel=1e-3)
    # Ruckig's profile for 5 m at 5 m/s, 3 m/s^2, 8 m/s^3 takes 2.98 s (3.44 s at the default 4 m/s^3).
    assert 2.9 < leg["duration_s"] < 3.3 and leg["tracking_error_rms_m"] < 0.05


def test_wpl_files_are_read_and_bad_files_refused(tmp_path: Path) -> None:
    wpl = tmp_path / "m.waypoints"
    wpl.write_text("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t47.397742\t8.545594\t488.0\t1\n"
                   "1\t0\t3\t22\t0\t0\t0\t0\t0\t0\t2.5\t1\n", encoding="utf-8")
    items = load_plan(wpl)
    assert [(i.command, i.frame, i.alt) for i in items] == [(16, 0, 488.0), (22, 3, 2.5)]
    wpl.write_text("QGC WPL 110\n0\t1\t0\t16\t0\n", encoding="utf-8")
    with pytest.raises(PlanError, match="line 2: expected 12 fields"):
        load_plan(wpl)
    plan = tmp_path / "survey.plan"
    plan.write_text(json.dumps({"mission": {"items": [{"type": "ComplexItem", "complexItemType": "survey"}]}}),
                    encoding="utf-8")
    with pytest.raises(PlanError, match="item 0: type 'ComplexItem' not supported"):
        load_plan(plan)
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "mission", str(plan), "--out",
                           str(tmp_path / "o")], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "ComplexItem" in proc.stdout
