"""MAVSDK's LogFiles plugin on fc as on PX4: ``get_entries`` lists the onboard logs (an earlier flight's finished
log, simlink's and fc's logs of this flight, in ``sitl up``'s layout), ``download_log_file_async`` downloads
one whose bytes equal the file, and ``erase_all_log_files`` removes the finished log, keeping the two being
written."""

from __future__ import annotations

import threading
from pathlib import Path
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.log_files import LogFiles, LogFilesResult  # noqa: E402
from reference.logs import TOPIC, finished_log  # noqa: E402
from test_mavsdk import TIMEOUT_S, _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402
from sitl_common.mcaplog import read_messages  # noqa: E402

pytestmark = pytest.mark.sitl

T_OLD = 1_700_000_000  # 2023-11-14T22:13:20Z
RECORDS = 3000


def _download(logs: LogFiles, entry: Any, path: Path) -> list[float]:
    """Download ``entry`` to ``path``; the progress values reported (the last one with SUCCESS)."""
    done = threading.Event()
    progress: list[float] = []
    results: list[LogFilesResult] = []

    def on_progress(result: LogFilesResult, data: Any, _ud: Any) -> None:
        results.append(result)
        progress.append(float(data.progress))
        if result != LogFilesResult.NEXT:
            done.set()

    logs.download_log_file_async(entry, str(path), on_progress)
    assert done.wait(TIMEOUT_S), f"MAVSDK's download did not finish: {results[-3:]}, {progress[-3:]}"
    assert results[-1] == LogFilesResult.SUCCESS, results[-3:]
    return progress


def test_mavsdk_lists_downloads_and_erases_logs(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    logdir = tmp_path / "logs"
    logdir.mkdir()
    old = finished_log(logdir / "flight_old.mcap", RECORDS, T_OLD)
    with _session(logdir, zygote=sitl_zygote) as session:
        logs = LogFiles(session.system)
        for name in ("sim.mcap", "fc.mcap"):  # created by the log writer children at their start
            session.watch.wait(lambda n=name: (logdir / n).exists(), name, timeout_s=TIMEOUT_S)
        entries = logs.get_entries()
        assert [e.id for e in entries] == [0, 1, 2]
        assert (entries[0].size_bytes, entries[0].date) == (len(old), "2023-11-14T22:13:20Z")
        assert entries[2].size_bytes <= (logdir / "fc.mcap").stat().st_size  # fc's own, growing

        out = tmp_path / "downloaded.mcap"
        progress = _download(logs, entries[0], out)
        assert out.read_bytes() == old and progress[-1] == pytest.approx(1.0)
        assert [r["i"] for _, _, r in read_messages(out, [TOPIC])] == list(range(RECORDS))

        assert logs.erase_all_log_files() == LogFilesResult.SUCCESS
        session.watch.wait(lambda: any(t.startswith("Logs erased") for t in session.watch.texts), "the erase")
        assert [t for t in session.watch.texts if t.startswith("Logs erased")] == [
            "Logs erased: 1 removed, 2 kept (being written)"]
        assert sorted(p.name for p in logdir.glob("*.mcap")) == ["fc.mcap", "sim.mcap"]
        assert len(logs.get_entries()) == 2
