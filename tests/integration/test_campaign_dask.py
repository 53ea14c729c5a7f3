"""Campaigns on a real dask.distributed cluster: a `dask scheduler` and two `dask worker` processes on loopback."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import threading
import time

import pytest
from campaign_helpers import rows_without_wall, write_spec

from gcs_scripts.cli import main
from gcs_scripts.experiments.campaign.executors import run_campaign
from gcs_scripts.experiments.campaign.results import CampaignDir
from gcs_scripts.experiments.campaign.spec import load_spec


def _wait(condition, timeout_s: float, what: str) -> None:
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.05)


@pytest.fixture
def cluster(tmp_path):
    """A scheduler on a free loopback port and two single-threaded workers without nannies (a SIGKILL of one
    is the loss of a machine, not a restart)."""
    file = tmp_path / "scheduler.json"
    procs = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_scheduler", "--host", "127.0.0.1",
                               "--port", "0", "--no-dashboard", "--scheduler-file", str(file)],
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)]
    try:
        _wait(lambda: file.exists() and file.stat().st_size > 0, 60, "the scheduler file")
        address = json.loads(file.read_text())["address"]
        assert address.startswith("tcp://127.0.0.1:")
        workers = [subprocess.Popen([sys.executable, "-m", "distributed.cli.dask_worker", address, "--nthreads", "1",
                                     "--no-nanny", "--no-dashboard", "--host", "127.0.0.1", "--name", f"w{i}"],
                                    stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
                   for i in range(2)]
        procs += workers
        from distributed import Client

        with Client(address, timeout="30s") as client:
            client.wait_for_workers(2, timeout=60)
        yield address, workers
    finally:
        for p in procs:
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGKILL)
            p.wait(timeout=10)


def test_dask_cluster_gives_the_local_rows_and_survives_a_killed_worker(tmp_path, cluster, capsys):
    address, workers = cluster
    path = write_spec(tmp_path, samples=6)  # 36 runs
    local = run_campaign(load_spec(path), tmp_path / "local", executor="local", workers=2, progress=False)
    out = tmp_path / "dask"
    store = CampaignDir(out)
    killed: dict[str, int] = {}

    def kill_one_worker_mid_campaign() -> None:
        _wait(lambda: out.joinpath("parts").exists() and len(store.part_files()) >= 4, 120, "4 finished chunks")
        killed["parts_before"] = len(store.part_files())
        os.killpg(workers[0].pid, signal.SIGKILL)
        workers[0].wait(timeout=10)
        killed["rc"] = workers[0].returncode

    killer = threading.Thread(target=kill_one_worker_mid_campaign, daemon=True)
    killer.start()
    assert main(["campaign", "run", str(path), "--out", str(out), "--executor", "dask", "--scheduler", address,
                 "--chunk", "1", "--no-progress"]) == 0
    killer.join(timeout=30)
    summary_line = capsys.readouterr().out
    assert killed["rc"] == -signal.SIGKILL
    assert killed["parts_before"] < 36, "the worker was killed after the campaign had finished"
    assert local.flown == 36
    counts = ", ".join(f"{v} {k}" for k, v in local.counts.items())
    assert f"mixed: 36 runs flown ({counts})" in summary_line
    assert rows_without_wall(store.table()) == rows_without_wall(CampaignDir(tmp_path / "local").table())
    assert len(store.part_files()) == 36  # one part per chunk: nothing finished was lost or flown twice


def test_dask_without_scheduler_starts_a_local_cluster_with_the_same_rows(tmp_path):
    path = write_spec(tmp_path, samples=1, name="tiny")  # 6 runs
    run_campaign(load_spec(path), tmp_path / "local", executor="local", workers=1, progress=False)
    summary = run_campaign(load_spec(path), tmp_path / "dask", executor="dask", workers=1, progress=False)
    assert summary.flown == 6
    assert rows_without_wall(CampaignDir(tmp_path / "dask").table()) == \
        rows_without_wall(CampaignDir(tmp_path / "local").table())
