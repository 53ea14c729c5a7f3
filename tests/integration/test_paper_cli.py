"""The main job end to end: ``sitl paper --in-process`` as a user runs it, in a subprocess."""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

from gcs_scripts.experiments.cases import PAPER_CASES
from gcs_scripts.experiments.report import FIGURE_HALVES
from simlink.world.config import WorldConfig, realistic, world_params

KEYS = {
    "step": {"settle_5pct_s", "settle_2pct_s", "overshoot_pct", "steady_error_m", "path_deviation_m"},
    "helix": {"error_at_1s_m", "last_error_above_5cm_s", "rms_error_5_10s_m", "steady_tilt_deg",
              "steady_thrust_mps2"},
    "yaw_gust": {"peak_yaw_deg", "peak_deviation_deg", "eso_max_error_ratio"},
    "z_gust": {"peak_z_m", "peak_deviation_m", "eso_90pct_s", "eso_error_at_6s"},
    "helix_z_gust": {"peak_z_deviation_m", "rms_error_5_9s_m"},
}


def test_sitl_paper_in_process_writes_metrics_report_and_figures(tmp_path: Path) -> None:
    out = tmp_path / "results"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "paper", "--in-process", "--out", str(out)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "[10/10]" in proc.stderr  # progress is shown
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["mode"] == "in-process"
    assert doc["world"] == "ideal" and doc["world_params"] == world_params(WorldConfig())  # the default world
    assert set(doc["cases"]) == set(PAPER_CASES)
    for case, keys in KEYS.items():
        for ctrl in ("pd", "pd_eso"):
            assert keys <= set(doc["cases"][case][ctrl])
    assert doc["cases"]["z_gust"]["pd"]["peak_z_m"] >= 10.5
    report = (out / "report.md").read_text()
    assert "| z_gust | peak_z_m | PD: peak over 10.5 m |" in report
    assert "targets met" in report
    figures = sorted(p.name for p in out.glob("fig*.png"))
    assert len(figures) == 9
    assert set(figures) == set(FIGURE_HALVES[0]) | set(FIGURE_HALVES[1])  # what the two drawing processes share out
    assert all((out / f).stat().st_size > 10_000 for f in figures)


def test_bad_config_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "fc.yaml"
    bad.write_text("observer:\n  delta: -1.0\n")
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "paper", "--in-process", "--out", str(tmp_path / "r"),
         "--fc-config", str(bad)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2
    assert "observer.delta = -1.0: Input should be greater than 0" in proc.stderr


def test_sitl_paper_flies_a_named_world_and_records_its_parameters(tmp_path: Path) -> None:
    out = tmp_path / "results"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "paper", "--in-process", "--world", "realistic", "--case",
         "yaw_gust", "--out", str(out)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["world"] == "realistic"
    params = doc["world_params"]
    assert params == world_params(realistic())
    assert params["actuators"]["tau_s"] == [0.025] * 4 and params["sensors"]["delay_steps"] == 5
    assert params["wind"]["mean_mps"] == [5.0, 0.0, 0.0] and params["mismatch"]["mass_scale"] == 1.1
    # The yaw loop is slow enough for the lagged motors: the case flies, and the world shows in its numbers.
    pd = doc["cases"]["yaw_gust"]["pd_lag"]
    assert 20.0 < pd["peak_deviation_deg"] < 40.0
    # Outside the ideal world PD tuned for lag and delay, the paper's PD+ESO and the recommended observer fly
    # (labels from the case book; the command says which), and the report says, from the loop analysis, why
    # the paper's PD+ESO fails there.
    assert doc["controllers"] == ["pd_lag", "pd_eso", "pd_eso_robust"]
    assert ("flying pd_lag (PD lag-tuned), pd_eso (PD+ESO), pd_eso_robust (PD+ESO robust)" in proc.stderr)
    assert doc["labels"]["pd_eso_robust"] == "PD+ESO robust"
    robust = doc["cases"]["yaw_gust"]["pd_eso_robust"]
    assert pd["peak_deviation_deg"] / robust["peak_deviation_deg"] >= 5.0
    report = (out / "report.md").read_text()
    assert "| target PD+ESO robust | PD+ESO robust |" in report
    assert "| yaw_gust | peak_deviation_deg PD lag-tuned / PD+ESO robust | >= 5 |" in report
    # one line per controller and gain set flown (here Case I's, the gust's), analysed as flown
    assert "**PD+ESO**, yaw_gust (position kp 5/5/5, kd 5/5/5): the loops of x, y, roll, pitch are unstable here" \
        in report
    assert "**PD lag-tuned**, yaw_gust (position kp 5/5/5, kd 5/5/5): every loop stable" in report
    assert "--case helix" not in report


def test_bad_world_key_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "world.yaml"
    bad.write_text("sensors:\n  dropout_prob: 0.9\n")
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "paper", "--in-process", "--out", str(tmp_path / "r"),
         "--world", str(bad)],
        capture_output=True, text=True, timeout=120, check=False,
    )
    assert proc.returncode == 2
    assert "sensors.dropout_prob = 0.9: Input should be less than or equal to 0.5" in proc.stderr


@pytest.mark.sitl
def test_sitl_paper_through_the_stack_takes_speed_no_pin_sim_config_and_jobs(tmp_path: Path) -> None:
    """``sitl paper --case step --speed 8 --no-pin --sim-config FILE --jobs 2`` (SITL mode, as a user runs it):
    both controllers flown at once, each through its own simlink + fc at the speed given, on a plant with the
    given thrust limit (the flights agree with the in-process reference on that plant and differ from the
    default one's), with the report."""
    from gcs_scripts.experiments.cases import load_cases
    from gcs_scripts.experiments.inprocess import run_case
    from gcs_scripts.experiments.metrics import METRICS

    sim_config = tmp_path / "weak.yaml"
    sim_config.write_text("vehicle:\n  thrust_max_mps2: 14.0\n", encoding="utf-8")  # 39.2 by default
    out = tmp_path / "results"
    proc = subprocess.run(
        [sys.executable, "-m", "gcs_scripts.cli", "paper", "--case", "step", "--speed", "8", "--no-pin",
         "--sim-config", str(sim_config), "--jobs", "2", "--out", str(out)],
        capture_output=True, text=True, timeout=600, check=False,
    )
    assert proc.returncode == 0, proc.stderr
    assert "[2/2]" in proc.stderr and "(sitl)" in proc.stderr
    a, b = (json.loads((out / "logs" / f"step_{c}" / "run.json").read_text())["wall_unix_s"] for c in ("pd", "pd_eso"))
    assert a[0] < b[1] and b[0] < a[1]  # the two flights' wall-clock spans overlap: flown at once
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["mode"] == "sitl" and set(doc["cases"]) == {"step"}
    for ctrl in ("pd", "pd_eso"):
        flight = out / "logs" / f"step_{ctrl}"
        run = json.loads((flight / "run.json").read_text())
        assert run["speed"] == "8" and run["exit_codes"] == {"fc": 0, "simlink": 0}
        assert "listening on udp://" in (flight / "simlink.out").read_text()
        # The script was ready before its stack started: armed within seconds of simulated time (a reference
        # flown beside the starting stack let it run on unarmed for 35-90 s, every second of it read and logged).
        t_arm_us = int(re.search(r"t_arm = (\d+) us", (flight / "fc.out").read_text()).group(1))
        assert t_arm_us < 10_000_000
        got, ref = doc["cases"]["step"][ctrl], doc["in_process_reference"]["step"][ctrl]
        assert abs(got["path_deviation_m"] - ref["path_deviation_m"]) < 5e-6  # test_stack.AGREEMENT
        default = METRICS["step"](run_case(load_cases(), "step", controller=ctrl))
        assert abs(got["path_deviation_m"] - default["path_deviation_m"]) > 1e-2  # the weaker plant flew
    assert "step" in (out / "report.md").read_text()


@pytest.mark.parametrize("jobs", ["0", "-1", "two"])
def test_paper_refuses_a_jobs_count_below_one(jobs: str) -> None:
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "paper", "--jobs", jobs, "--out", "/nonexistent"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2 and "--jobs" in proc.stderr and "whole number >= 1" in proc.stderr


def _descendants(pid: int) -> set[int]:
    """Every live descendant of ``pid`` (Linux /proc)."""
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                fields = (entry / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if fields[0] != "Z":
                parents[int(entry.name)] = int(fields[1])
    found, frontier = set(), {pid}
    while frontier:
        frontier = {p for p, parent in parents.items() if parent in frontier} - found
        found |= frontier
    return found


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.sitl
def test_sitl_paper_killed_while_flying_leaves_no_process_behind(tmp_path: Path) -> None:
    """SIGKILL of ``sitl paper --jobs 2`` (two workers on any number of CPUs) while both flights fly: its forked
    workers stop their stacks and end, and its zygote ends (its lifeline is the run's alone): no process it started
    is left (as after Ctrl-C)."""
    import os
    import signal
    import time

    out = tmp_path / "results"
    proc = subprocess.Popen([sys.executable, "-m", "gcs_scripts.cli", "paper", "--case", "step", "--speed", "2",
                             "--jobs", "2", "--out", str(out)], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 120.0
        started: set[int] = set()
        # flying: both stacks' processes and log writers up (workers 2, zygote 1, fc + simlink 4, writers 4)
        while len(started) < 11 or not all((out / "logs" / f"step_{c}" / "fc.mcap").exists() for c in ("pd", "pd_eso")):
            assert proc.poll() is None and time.monotonic() < deadline, "sitl paper did not start both flights"
            started |= _descendants(proc.pid)
            time.sleep(0.05)
        started |= _descendants(proc.pid)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(timeout=10)
        deadline = time.monotonic() + 30.0
        while any(_alive(p) for p in started) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not [p for p in started if _alive(p)]
    finally:
        if proc.poll() is None:
            proc.kill()
