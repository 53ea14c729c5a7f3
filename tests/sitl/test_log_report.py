"""``sitl log`` (GCS-side recorder) and ``sitl report`` (logs -> metrics/report) as a user runs them."""

from __future__ import annotations

import json
import re
import signal
import socket
import sys
from pathlib import Path

import pytest

from gcs_scripts.cases import load_cases
from gcs_scripts.client import Vehicle
from gcs_scripts.launch import Child, Stack
from gcs_scripts.metrics import METRICS
from gcs_scripts.sitl_flight import fly_case_sitl
from simlink.world.config import WorldConfig, world_params
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def test_sitl_log_records_every_message_and_survives_ctrl_c(tmp_path: Path) -> None:
    port = _free_port()
    out = tmp_path / "gcs.mcap"
    recorder = Child("sitl log", [sys.executable, "-m", "gcs_scripts.cli", "log", "--url",
                                  f"udpin:127.0.0.1:{port}", "--out", str(out)])
    recorder.wait_line(re.compile("recording"), timeout_s=30)
    api = Vehicle("udpin:127.0.0.1:0")
    with Stack(speed="1", sim_port=0, gcs_bind=0, api_bind=0, gcs_remote=f"127.0.0.1:{port}",
               api_remote=f"127.0.0.1:{api.local_port}"):
        # fc sends the same streams to both links: three heartbeats on the API link mean the recorder has had
        # three on the GCS link too.
        for _ in range(3):
            api.wait_heartbeat(timeout_s=30)
    api.close()
    recorder.proc.send_signal(signal.SIGINT)
    assert recorder.proc.wait(timeout=30) == 0
    msgs = list(read_messages(out))
    kinds = {topic for topic, _, _ in msgs}
    assert {"/mavlink/HEARTBEAT", "/mavlink/ATTITUDE", "/mavlink/LOCAL_POSITION_NED"} <= kinds
    hb = next(rec for topic, _, rec in msgs if topic == "/mavlink/HEARTBEAT")
    assert hb["autopilot"] == 12 and hb["type"] == 2  # PX4, quadrotor


def test_sitl_report_rebuilds_the_metrics_from_logs(tmp_path: Path) -> None:
    book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 8.0}}})
    flights = {}
    for ctrl in ("pd", "pd_eso"):
        trace = fly_case_sitl(book, "z_gust", controller=ctrl, flight_dir=tmp_path / ctrl)
        flights[ctrl] = METRICS["z_gust"](trace)
    cases = tmp_path / "cases.yaml"
    cases.write_text("cases:\n  z_gust:\n    duration_s: 8.0\n")
    out = tmp_path / "report"
    child = Child("sitl report", [sys.executable, "-m", "gcs_scripts.cli", "report", str(tmp_path / "pd"),
                                  str(tmp_path / "pd_eso"), "--out", str(out), "--cases", str(cases)])
    assert child.proc.wait(timeout=120) == 0, child.text()
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["mode"] == "sitl"
    assert doc["world_params"] == world_params(WorldConfig())  # the world the flights flew, from run.json
    for ctrl, expected in flights.items():
        assert doc["cases"]["z_gust"][ctrl] == pytest.approx(expected)
    assert "| z_gust | peak_z_m |" in (out / "report.md").read_text()
    assert (out / "fig13_z_response.png").stat().st_size > 10_000
