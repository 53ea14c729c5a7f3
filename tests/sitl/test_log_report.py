"""``sitl log`` (GCS-side recorder) and ``sitl report`` (logs -> metrics/report) as a user runs them."""

from __future__ import annotations

import json
import re
import signal
import socket
import sys
import threading
from collections import Counter
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import development
from stack_helpers import bound_udp_port

from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.inprocess import run_case
from gcs_scripts.experiments.metrics import METRICS
from gcs_scripts.experiments.report import agreement_tolerance
from gcs_scripts.experiments.sitl_flight import fly_case_sitl
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Child, Stack
from gcs_scripts.station.zygote import Zygote
from simlink.world.config import WorldConfig, world_params
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl


class _Tap:
    """fc's GCS link goes to this socket: it counts every message fc sent (by type) and passes each datagram on
    to the recorder."""

    def __init__(self, forward_port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.forward = ("127.0.0.1", forward_port)
        self.counts: Counter[str] = Counter()
        self.stop = threading.Event()
        # development: common and the standard-modes messages fc sends (CURRENT_MODE), which the recorder's
        # mavutil dialect decodes too.
        self._mav = development.MAVLink(None)
        self._mav.robust_parsing = True
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            if addr[1] == self.forward[1]:  # the recorder's own GCS heartbeats: not fc's, not passed on
                continue
            for m in self._mav.parse_buffer(data) or []:
                self.counts[m.get_type()] += 1
            self.sock.sendto(data, self.forward)

    def close(self) -> None:
        self.stop.set()
        self.thread.join(timeout=10)
        self.sock.close()


def test_sitl_log_records_every_message_and_survives_ctrl_c(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    out = tmp_path / "gcs.mcap"
    recorder = Child("sitl log", [sys.executable, "-m", "gcs_scripts.cli", "log", "--url", "udpin:127.0.0.1:0",
                                  "--out", str(out)])
    recorder.wait_line(re.compile("recording"), timeout_s=30)
    port = bound_udp_port(recorder.proc.pid)  # the kernel's free port, bound by the recorder itself
    tap = _Tap(port)
    api = Vehicle("udpin:127.0.0.1:0")
    try:
        with Stack(speed="1", sim_port=0, gcs_bind=0, api_bind=0, gcs_remote=f"127.0.0.1:{tap.port}",
                   api_remote=f"127.0.0.1:{api.local_port}", zygote=sitl_zygote):
            # The GCS link's streams run once fc has the plant's state (on a loaded host that can take seconds):
            # until three HEARTBEATs and 50 ATTITUDEs have passed the tap (checked at each API message).
            api.wait_for(lambda _m: tap.counts["HEARTBEAT"] >= 3 and tap.counts["ATTITUDE"] > 50, timeout_s=60.0,
                         what="3 HEARTBEAT and 50 ATTITUDE through the tap")
    finally:
        api.close()
        tap.close()  # fc has stopped: everything it sent has passed the tap
    recorder.proc.send_signal(signal.SIGINT)
    assert recorder.proc.wait(timeout=30) == 0
    recorded = Counter(topic.removeprefix("/mavlink/") for topic, _, _ in read_messages(out))
    assert tap.counts["HEARTBEAT"] >= 3 and tap.counts["ATTITUDE"] > 50
    assert recorded == tap.counts  # every message fc sent on the link, each exactly once
    assert f"{sum(tap.counts.values())} messages written" in recorder.text()
    hb = next(rec for topic, _, rec in read_messages(out) if topic == "/mavlink/HEARTBEAT")
    assert hb["autopilot"] == 12 and hb["type"] == 2  # PX4, quadrotor


def test_sitl_report_rebuilds_the_metrics_from_logs(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 8.0}}})
    flights = {}
    for ctrl in ("pd", "pd_eso"):
        trace = fly_case_sitl(book, "z_gust", controller=ctrl, flight_dir=tmp_path / ctrl, zygote=sitl_zygote)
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
    # Held to the in-process run of the same case (the same modules, no sockets, no logs), within the report's
    # SITL-vs-in-process agreement tolerance: a log -> trace step that lost or shifted samples would show here.
    for ctrl in ("pd", "pd_eso"):
        got = doc["cases"]["z_gust"][ctrl]
        ref = METRICS["z_gust"](run_case(book, "z_gust", controller=ctrl))
        assert set(got) == set(ref)
        for key, value in ref.items():
            assert abs(got[key] - value) <= agreement_tolerance(key, value), (ctrl, key, got[key], value)
        assert got == pytest.approx(flights[ctrl], rel=1e-9)  # and the same as from the flight's own trace
    assert "| z_gust | peak_z_m |" in (out / "report.md").read_text()
    assert (out / "fig13_z_response.png").stat().st_size > 10_000
