"""A small campaign flown both ways, in-process and through the real stack (simlink + fc over UDP, two vehicles
at once on their own ports), in a world with wind and position noise: the rows agree within the paper report's
SITL-vs-in-process tolerances."""

from __future__ import annotations

import re
from pathlib import Path

import pyarrow.parquet as pq
import pytest
import yaml

from gcs_scripts.experiments.campaign.executors import run_campaign
from gcs_scripts.experiments.campaign.replay import replay
from gcs_scripts.experiments.campaign.spec import load_spec
from gcs_scripts.experiments.report import agreement_tolerance

pytestmark = pytest.mark.sitl

SPEC = {
    "name": "sitl_check",
    "case": "z_gust",
    "controllers": ["pd", "pd_eso"],
    "samples": 1,
    "seed": 2,
    "fixed": {"scenario.duration_s": 2.0, "scenario.initial_position_m": [5.0, 5.0, 10.0],
              "scenario.disturbance[0].start_s": 0.5, "scenario.disturbance[0].end_s": 1.5,
              # the world reaches the processes too, the run's seed with it (the same noise both ways)
              "scenario.world.wind.mean_mps": [2.0, 0.0, 0.0],
              "scenario.world.sensors.position.noise_sigma": [0.001, 0.001, 0.001]},
    "dimensions": {"scenario.disturbance[0].amplitude": {"grid": [4.0]},
                   "sim.vehicle.mass_kg": {"uniform": [0.9, 1.2]}},
}


def fly_both_ways(spec: dict, root: Path, *, workers: int) -> tuple[Path, list[dict], list[dict]]:
    """The campaign ``spec`` (written to ``root/spec.yaml``) run in-process and through the stack: (the spec's
    path, the in-process rows, the SITL rows); every SITL run must end ok."""
    path = root / "spec.yaml"
    path.write_text(yaml.safe_dump(spec), encoding="utf-8")
    run_campaign(load_spec(path), root / "inprocess", workers=workers, progress=False)
    summary = run_campaign(load_spec(path), root / "sitl", workers=workers, through="sitl", progress=False)
    assert summary.counts == {"ok": len(load_spec(path).runs()), "diverged": 0, "failed": 0}
    return (path, pq.read_table(root / "inprocess" / "results.parquet").to_pylist(),
            pq.read_table(root / "sitl" / "results.parquet").to_pylist())


def test_campaign_through_sitl_agrees_with_in_process(tmp_path):
    path, ref, got = fly_both_ways(SPEC, tmp_path, workers=2)
    assert [r["run_id"] for r in got] == [r["run_id"] for r in ref] == ["pd-g0-s0", "pd_eso-g0-s0"]
    for a, b in zip(ref, got):
        assert a["sim.vehicle.mass_kg"] == b["sim.vehicle.mass_kg"]
        for m in ("peak_z_m", "peak_deviation_m", "eso_90pct_s", "eso_error_at_6s"):
            assert abs(b[m] - a[m]) <= agreement_tolerance(m, a[m]), (b["run_id"], m, b[m], a[m])
    # the ESO's advantage survives the trip through the stack
    assert got[1]["peak_deviation_m"] * 5 < got[0]["peak_deviation_m"]
    runs = load_spec(path).runs()
    for r in got:
        flight = tmp_path / "sitl" / "flights" / r["run_id"]
        world = yaml.safe_load((flight / "scenario.yaml").read_text())["world"]
        assert world["seed"] == next(x.seed for x in runs if x.run_id == r["run_id"]) == r["seed"]
        assert world["wind"]["mean_mps"] == [2.0, 0.0, 0.0]
        assert world["sensors"]["position"]["noise_sigma"] == [0.001, 0.001, 0.001]
    ports = set()
    for r in got:
        flight = tmp_path / "sitl" / "flights" / r["run_id"]
        assert (flight / "sim.mcap").stat().st_size > 0 and (flight / "fc.mcap").stat().st_size > 0
        ports.add(re.search(r"listening on udp://[\d.]+:(\d+)", (flight / "simlink.out").read_text()).group(1))
        assert yaml.safe_load((flight / "sim.yaml").read_text()) == {"vehicle": {"mass_kg": r["sim.vehicle.mass_kg"]}}
    assert len(ports) == 2
    again = replay(tmp_path / "sitl", "pd_eso-g0-s0", tmp_path / "replay", through="sitl")
    assert again.agrees, again.lines
    assert (tmp_path / "replay" / "logs" / "sim.mcap").exists()


def test_campaign_run_through_sitl_on_the_command_line_flies_each_run_through_the_processes(tmp_path, capsys):
    """``sitl campaign run SPEC --through sitl``: the flag reaches the runner (every run's flight logs and the
    processes' output in flights/RUN_ID), and the row is the in-process run's (``--through inprocess``)."""
    from gcs_scripts.cli import main

    spec = {**SPEC, "controllers": ["pd_eso"], "dimensions": {"scenario.disturbance[0].amplitude": {"grid": [4.0]}}}
    path = tmp_path / "spec.yaml"
    path.write_text(yaml.safe_dump(spec), encoding="utf-8")
    for through in ("sitl", "inprocess"):
        assert main(["campaign", "run", str(path), "--out", str(tmp_path / through), "--through", through,
                     "--workers", "1"]) == 0
    capsys.readouterr()
    (ref,) = pq.read_table(tmp_path / "inprocess" / "results.parquet").to_pylist()
    (got,) = pq.read_table(tmp_path / "sitl" / "results.parquet").to_pylist()
    assert got["run_id"] == ref["run_id"] == "pd_eso-g0-s0" and got["status"] == ref["status"] == "ok"
    flight = tmp_path / "sitl" / "flights" / got["run_id"]
    assert (flight / "sim.mcap").stat().st_size > 0 and (flight / "fc.mcap").stat().st_size > 0
    assert re.search(r"listening on udp://[\d.]+:\d+", (flight / "simlink.out").read_text())
    assert not (tmp_path / "inprocess" / "flights").exists()  # in-process: no processes, no flight logs
    for m in ("peak_z_m", "peak_deviation_m", "eso_90pct_s"):
        assert abs(got[m] - ref[m]) <= agreement_tolerance(m, ref[m]), (m, got[m], ref[m])
