"""MAVProxy's ``log`` module on fc as on PX4: ``log list`` prints the onboard logs (an earlier flight's finished
log beside this flight's ``sim.mcap`` and ``fc.mcap``), ``log download`` fetches one whose bytes equal the file."""

from __future__ import annotations

from pathlib import Path

import pytest
from reference.logs import finished_log
from test_mavproxy import landed_vehicle

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

T_OLD = 1_700_000_000
RECORDS = 2000


def test_mavproxy_log_list_and_download(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    logdir = tmp_path / "sitl"
    logdir.mkdir()
    old = finished_log(logdir / "flight_old.mcap", RECORDS, T_OLD)
    with landed_vehicle(tmp_path, modules="log", zygote=sitl_zygote) as (_stack, listener, proxy):
        listener.expect_type("HEARTBEAT")
        for name in ("sim.mcap", "fc.mcap"):  # the log writer children have created them
            listener.expect_type("HEARTBEAT", lambda _m, n=name: (logdir / n).exists())
        proxy.command("log list")
        m = proxy.expect(r"Log 0\s+numLogs (\d+) lastLog (\d+) size (\d+)")
        assert (int(m.group(1)), int(m.group(2)), int(m.group(3))) == (3, 2, len(old))
        proxy.expect(r"Log 2\s+numLogs 3 lastLog 2 size \d+")
        proxy.command("log download 0 old.bin")
        m = proxy.expect(r"Finished downloading old\.bin \((\d+) bytes")
        assert int(m.group(1)) == len(old)
        assert (tmp_path / "old.bin").read_bytes() == old
