"""Campaigns on this machine: the local pool, result parts, resume after SIGKILL, report, replay, the CLI."""

from __future__ import annotations

import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pyarrow.parquet as pq
import pytest
from campaign_helpers import rows_without_wall, write_spec

from gcs_scripts.cli import main
from gcs_scripts.experiments.campaign.executors import LocalPool, run_campaign
from gcs_scripts.experiments.campaign.replay import replay
from gcs_scripts.experiments.campaign.report import write_report
from gcs_scripts.experiments.campaign.results import CampaignDir
from gcs_scripts.experiments.campaign.spec import SpecError, load_spec
from gcs_scripts.experiments.inprocess import DivergedError, run_case
from gcs_scripts.experiments.metrics import METRICS

ROOT = Path(__file__).resolve().parents[2]


def test_a_pool_kept_across_campaigns_flies_them_on_the_same_workers_with_the_same_rows(tmp_path):
    """``sitl tune``'s pool: campaigns on one LocalPool fly on the same two worker processes (which keep their
    prepared worlds) and write the rows a campaign writes on a pool of its own."""
    spec = load_spec(write_spec(tmp_path, samples=1))
    other = load_spec(write_spec(tmp_path, name="other", samples=1, seed=6))
    run_campaign(spec, tmp_path / "own", workers=2, progress=False)
    with LocalPool(2) as pool:
        run_campaign(other, tmp_path / "other", progress=False, pool=pool)
        first = {pool.get().submit(os.getpid).result() for _ in range(8)}
        run_campaign(spec, tmp_path / "kept", progress=False, pool=pool)
        later = {pool.get().submit(os.getpid).result() for _ in range(8)}
        assert len(first | later) <= 2  # the pool's two workers, never new ones
    assert pq.read_table(tmp_path / "other" / "results.parquet").num_rows == other.total == 6
    assert rows_without_wall(pq.read_table(tmp_path / "kept" / "results.parquet")) == rows_without_wall(
        pq.read_table(tmp_path / "own" / "results.parquet"))


def test_local_pool_rows_equal_run_case_run_by_run(tmp_path):
    spec = load_spec(write_spec(tmp_path))
    summary = run_campaign(spec, tmp_path / "out", workers=2, chunk=2, progress=False)
    table = pq.read_table(tmp_path / "out" / "results.parquet")
    rows = table.to_pylist()
    assert summary.flown == len(rows) == spec.total == 18
    assert [r["index"] for r in rows] == list(range(18))
    assert [r["run_id"] for r in rows] == [spec.run_id(i) for i in range(18)]
    assert {r["status"] for r in rows} == {"ok", "diverged", "failed"}
    assert summary.counts == {s: sum(r["status"] == s for r in rows) for s in ("ok", "diverged", "failed")}
    for row in rows:
        run = spec.run(row["index"])
        assert row["controller"] == run.controller and row["seed"] == run.seed
        for key, value in run.values.items():
            assert row[key] == value
        try:
            trace = run_case(spec.book, "z_gust", controller=run.controller, fc_overrides=run.fc_overrides,
                             sim_overrides=run.sim_overrides, scenario_overrides=run.scenario_overrides,
                             divergence_m=2.0)
        except DivergedError as exc:
            assert row["status"] == "diverged" and row["error"] == str(exc)
            continue
        if run.values["scenario.disturbance[0].amplitude"] == 0.0:
            assert row["status"] == "failed"
            assert row["error"] == "ValueError: no disturbance on channel 2 in this trace"
            assert row["peak_deviation_m"] is None
            continue
        assert row["status"] == "ok" and row["error"] == ""
        assert {k: row[k] for k in METRICS["z_gust"](trace)} == METRICS["z_gust"](trace)
        assert row["wall_s"] > 0


def test_rerun_flies_only_missing_runs_and_another_spec_is_refused(tmp_path):
    path = write_spec(tmp_path)
    spec = load_spec(path)
    out = tmp_path / "out"
    run_campaign(spec, out, workers=2, chunk=4, progress=False)
    before = rows_without_wall(CampaignDir(out).table())
    parts = CampaignDir(out).part_files()
    lost = pq.read_table(parts[1]).num_rows
    parts[1].unlink()
    again = run_campaign(load_spec(path), out, workers=2, chunk=4, progress=False)
    assert again.flown == lost and again.skipped == spec.total - lost
    assert rows_without_wall(pq.read_table(out / "results.parquet")) == before
    nothing = run_campaign(load_spec(path), out, workers=2, progress=False)
    assert nothing.flown == 0
    with pytest.raises(SpecError, match="made by a different campaign spec"):
        run_campaign(load_spec(write_spec(tmp_path, seed=6)), out, progress=False)


def test_sigkilled_campaign_loses_only_runs_in_flight_and_continues(tmp_path):
    path = write_spec(tmp_path, samples=8)  # 48 runs, one per chunk
    out = tmp_path / "out"
    argv = [sys.executable, "-m", "gcs_scripts.cli", "campaign", "run", str(path), "--out", str(out),
            "--workers", "1", "--chunk", "1", "--no-progress"]
    proc = subprocess.Popen(argv, cwd=ROOT, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60.0
    store = CampaignDir(out)
    while len(store.part_files()) < 4:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < deadline, "no parts written within 60 s"
        time.sleep(0.02)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait(timeout=10)
    done = store.done()
    kept = {r["run_id"]: r for r in store.table().to_pylist()}
    assert len(kept) == len(done) >= 4
    assert len(done) < 48
    result = subprocess.run(argv[:-1], cwd=ROOT, capture_output=True, text=True, timeout=120)  # with progress
    assert result.returncode == 0, result.stderr
    assert f"{48 - len(done)} runs flown" in result.stdout
    assert "48/48" in result.stderr and "run/s" in result.stderr  # the progress bar: done/total, rate
    final = {r["run_id"]: r for r in pq.read_table(out / "results.parquet").to_pylist()}
    assert len(final) == 48
    for run_id, row in kept.items():
        assert final[run_id] == row


def test_report_counts_targets_heat_map_ranking_and_worst_runs(tmp_path, capsys):
    spec = load_spec(write_spec(tmp_path))
    out = tmp_path / "out"
    run_campaign(spec, out, workers=2, progress=False)
    path = write_report(out, tmp_path / "report")
    text = path.read_text()
    rows = pq.read_table(out / "results.parquet").to_pylist()
    for name in ("distributions.png", "heatmap.png", "sensitivity.png"):
        assert (tmp_path / "report" / name).stat().st_size > 5000
    eso = [r for r in rows if r["controller"] == "pd_eso"]
    met = [r for r in eso if r["status"] == "ok" and r["peak_deviation_m"] <= 0.03]
    ok = {c: sum(r["status"] == "ok" for r in rows if r["controller"] == c) for c in ("pd", "pd_eso")}
    div = {c: sum(r["status"] == "diverged" for r in rows if r["controller"] == c) for c in ("pd", "pd_eso")}
    fail = {c: sum(r["status"] == "failed" for r in rows if r["controller"] == c) for c in ("pd", "pd_eso")}
    assert f"| pd_eso | 9 | {ok['pd_eso']} | {div['pd_eso']} | {fail['pd_eso']} |" in text
    assert f"<= 0.03: {100 * len(met) / 9:.0f} %" in text
    assert "## Heat map: mean `peak_deviation_m` over `scenario.disturbance[0].amplitude` x `sim.vehicle.mass_kg`" \
        in text
    # the amplitude moves PD's peak deviation, and the ranking says so first
    ranking = text.split("## What moves what")[1].split("## Worst runs")[0]
    pd_line = next(line for line in ranking.splitlines() if line.startswith("| pd | peak_deviation_m |"))
    assert pd_line.split("|")[3].strip().startswith("`scenario.disturbance[0].amplitude` +")
    worst = [line for line in text.split("## Worst runs")[1].splitlines() if line.startswith("| `")]
    assert len(worst) == 10
    failed_ids = {r["run_id"] for r in rows if r["status"] == "failed"}
    first = worst[0].split("`")[1]
    assert first in failed_ids
    assert f"`sitl campaign replay {out} {first} --out {out}/replay/{first}`" in worst[0]
    ok_rows = sorted((r for r in rows if r["status"] == "ok"), key=lambda r: -r["peak_deviation_m"])
    n_bad = len(failed_ids) + sum(div.values())
    if n_bad < 10:
        assert worst[n_bad].split("`")[1] == ok_rows[0]["run_id"]
    assert main(["campaign", "report", str(out), "--out", str(tmp_path / "r2"), "--metric", "peak_z_m",
                 "--heatmap", "sim.vehicle.thrust_max_mps2,scenario.disturbance[0].amplitude"]) == 0
    text = (tmp_path / "r2" / "report.md").read_text()
    assert "## Heat map: mean `peak_z_m` over `sim.vehicle.thrust_max_mps2` x `scenario.disturbance[0].amplitude`" \
        in text
    assert "then by `peak_z_m`, largest first" in text
    assert main(["campaign", "report", str(out), "--heatmap", "sim.vehicle.mass"]) == 2
    assert main(["campaign", "report", str(out), "--metric", "peak"]) == 2
    err = capsys.readouterr().err
    assert "--heatmap sim.vehicle.mass: two dimension keys, comma-separated" in err
    assert "--metric 'peak': not a metric of this campaign (peak_z_m, peak_deviation_m" in err


def test_replay_reproduces_the_rows_metrics_exactly(tmp_path, capsys):
    spec = load_spec(write_spec(tmp_path))
    out = tmp_path / "out"
    run_campaign(spec, out, workers=2, progress=False)
    rows = pq.read_table(out / "results.parquet").to_pylist()
    ok_row = next(r for r in rows if r["status"] == "ok" and r["controller"] == "pd_eso")
    result = replay(out, ok_row["run_id"], tmp_path / "replay")
    assert result.agrees
    for m in ("peak_z_m", "peak_deviation_m", "eso_90pct_s", "eso_error_at_6s"):
        assert result.row[m] == ok_row[m]
    assert (tmp_path / "replay" / "trace.npz").exists() and (tmp_path / "replay" / "position.png").exists()
    assert math.isclose(result.trace.t_s[-1], 2.0)
    div_row = next(r for r in rows if r["status"] == "diverged")
    again = replay(out, div_row["run_id"], tmp_path / "replay2")
    assert again.agrees and again.row["error"] == div_row["error"]
    assert main(["campaign", "replay", str(out), div_row["run_id"], "--out", str(tmp_path / "replay3")]) == 0
    assert capsys.readouterr().out.splitlines()[-1] == "metrics agree with the table"


def test_cli_refuses_bad_spec_and_options_before_flying(tmp_path, capsys):
    bad = write_spec(tmp_path, dimensions={"fc.observer.delta": {"grid": [-1.0]}, "sim.vehicle.mas": {"grid": [1]}})
    out = tmp_path / "out"
    assert main(["campaign", "run", str(bad), "--out", str(out)]) == 2
    lines = capsys.readouterr().err.splitlines()
    assert lines[0] == "sitl: configuration error:"
    assert lines[1:] == [
        f"{bad}: dimensions.fc.observer.delta: grid value -1.0 refused: fc.observer.delta = -1.0: Input should be "
        "greater than 0",
        f"{bad}: dimensions.sim.vehicle.mas: unknown key 'mas' in vehicle (known: arm_length_m, drag_pitch, "
        "drag_roll, drag_x_kgps, drag_y_kgps, drag_yaw, drag_z_kgps, gravity_mps2, inertia_x_kgm2, inertia_y_kgm2, "
        "inertia_z_kgm2, mass_kg, pitch_accel_max_radps2, roll_accel_max_radps2, thrust_max_mps2, "
        "yaw_accel_max_radps2)",
    ]
    assert not out.exists()
    good = write_spec(tmp_path)
    assert main(["campaign", "run", str(good), "--out", str(out), "--scheduler", "tcp://127.0.0.1:1"]) == 2
    assert "--scheduler needs --executor dask" in capsys.readouterr().err
    assert main(["campaign", "run", str(good), "--out", str(out), "--workers", "0"]) == 2
    assert "--workers 0: must be >= 1" in capsys.readouterr().err
    assert not out.exists()


def test_local_pool_worker_killed_mid_campaign_costs_only_its_chunk(tmp_path, capsys):
    import threading

    import psutil

    path = write_spec(tmp_path, samples=6)  # 36 runs
    out = tmp_path / "out"
    store = CampaignDir(out)
    killed = {}

    def kill_a_pool_worker() -> None:
        deadline = time.monotonic() + 60.0
        while len(store.part_files()) < 3:
            if time.monotonic() > deadline:
                return
            time.sleep(0.02)
        workers = [p for p in psutil.Process().children() if "resource_tracker" not in " ".join(p.cmdline())]
        killed["parts_before"] = len(store.part_files())
        killed["pid"] = workers[0].pid
        os.kill(workers[0].pid, signal.SIGKILL)

    killer = threading.Thread(target=kill_a_pool_worker, daemon=True)
    killer.start()
    summary = run_campaign(load_spec(path), out, workers=2, chunk=1, progress=False)
    killer.join(timeout=30)
    assert "pid" in killed and killed["parts_before"] < 36
    assert "campaign: a worker process died; flying the" in capsys.readouterr().err
    rows = pq.read_table(out / "results.parquet").to_pylist()
    assert [r["index"] for r in rows] == list(range(36))
    assert summary.flown == 36
    reference = tmp_path / "reference"
    run_campaign(load_spec(path), reference, workers=2, progress=False)
    assert rows_without_wall(CampaignDir(out).table()) == rows_without_wall(CampaignDir(reference).table())


def test_chunk_flies_the_runs_its_spec_numbers_with_two_grid_dimensions(tmp_path):
    """The grid's numbering follows the order of the spec's dimensions (here not their sorted order): the chunk
    flyer (and so the table) and the spec (and so replay) give every index the same values."""
    from gcs_scripts.experiments.campaign.runner import fly_chunk
    from gcs_scripts.experiments.campaign.spec import spec_record

    data = {**MIXED_TWO_GRIDS}
    spec = load_spec(write_spec(tmp_path, data))
    rows = fly_chunk(spec_record(spec), range(spec.total))
    for i, row in enumerate(rows):
        values = spec.run(i).values
        assert row["sim.vehicle.mass_kg"] == pytest.approx(values["sim.vehicle.mass_kg"])
        assert row["scenario.disturbance[0].amplitude"] == pytest.approx(values["scenario.disturbance[0].amplitude"])
    assert {(r["sim.vehicle.mass_kg"], r["scenario.disturbance[0].amplitude"]) for r in rows} == {
        (m, a) for m in (1.0, 1.1) for a in (1.0, 3.0)}


MIXED_TWO_GRIDS = {
    "name": "two_grids",
    "case": "z_gust",
    "controllers": ["pd_eso"],
    "samples": 1,
    "seed": 3,
    "fixed": {
        "scenario.duration_s": 1.0,
        "scenario.initial_position_m": [5.0, 5.0, 10.0],
        "scenario.disturbance[0].start_s": 0.2,
        "scenario.disturbance[0].end_s": 0.8,
    },
    "dimensions": {  # sim. before scenario.: not the sorted order
        "sim.vehicle.mass_kg": {"grid": [1.0, 1.1]},
        "scenario.disturbance[0].amplitude": {"grid": [1.0, 3.0]},
    },
}
