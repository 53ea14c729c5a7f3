"""MAVSDK's Ftp and ComponentMetadata plugins against fc as against PX4: the onboard logs directory listed, an earlier
flight's log downloaded by burst reads and the general metadata file by plain reads (bytes equal to the files,
``are_files_identical`` by CalcFileCRC32), a removal refused FILE_PROTECTED; the parameter metadata MAVSDK fetches
itself (COMPONENT_METADATA, the general file, the parameter file over FTP, xz-decoded by MAVSDK) names every
parameter of fc.params with its unit and range."""

from __future__ import annotations

import json
import threading
from pathlib import Path
from typing import Any

import numpy as np
import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.component_metadata import ComponentMetadata, MetadataType  # noqa: E402
from mavsdk.plugins.ftp import FilesystemEntry, Ftp, FtpError, FtpResult  # noqa: E402
from test_mavsdk import TIMEOUT_S, _session  # noqa: E402

from fc.mavlink.component_metadata import GENERAL_PATH, MetadataFiles  # noqa: E402
from fc.params import ALL_PARAMS  # noqa: E402
from gcs_scripts.station.zygote import Zygote  # noqa: E402

pytestmark = pytest.mark.sitl

EARLIER = "flight_0.mcap"


def _download(ftp: Ftp, remote: str, local_dir: Path, *, burst: bool) -> Path:
    done = threading.Event()
    results: list[Any] = []

    def on_progress(result: FtpResult, _progress: Any, _ud: Any) -> None:
        if result != FtpResult.NEXT:
            results.append(result)
            done.set()

    ftp.download_async(remote, str(local_dir), burst, on_progress)
    assert done.wait(TIMEOUT_S), f"download of {remote} did not finish"
    assert results == [FtpResult.SUCCESS], results
    return local_dir / Path(remote).name


def test_ftp_lists_downloads_and_serves_parameter_metadata(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    earlier = np.random.default_rng(7).integers(0, 256, 60_000, dtype=np.uint8).tobytes()
    (tmp_path / EARLIER).write_bytes(earlier)
    with _session(tmp_path, zygote=sitl_zygote) as s:
        ftp = Ftp(s.system)
        listing = ftp.list_directory("/log")
        files = {e.name: e.size_bytes for e in listing.entries if e.entry_type == FilesystemEntry.EntryType.FILE}
        assert files[EARLIER] == len(earlier) and "fc.mcap" in files
        root = {(e.name, e.entry_type) for e in ftp.list_directory("/").entries}
        assert root == {("etc", FilesystemEntry.EntryType.DIRECTORY), ("log", FilesystemEntry.EntryType.DIRECTORY)}

        out = tmp_path / "downloaded"
        out.mkdir()
        assert _download(ftp, f"/log/{EARLIER}", out, burst=True).read_bytes() == earlier
        general = _download(ftp, "/" + GENERAL_PATH, out, burst=False)
        assert general.read_bytes() == MetadataFiles().general
        assert ftp.are_files_identical(str(out / EARLIER), f"/log/{EARLIER}")
        with pytest.raises(FtpError) as refused:
            ftp.remove_file(f"/log/{EARLIER}")
        assert refused.value.result == FtpResult.FILE_PROTECTED
        assert (tmp_path / EARLIER).read_bytes() == earlier

        meta = ComponentMetadata(s.system)
        meta.request_autopilot_component()
        doc = json.loads(_metadata(meta))
        by_name = {p["name"]: p for p in doc["parameters"]}
        assert sorted(by_name) == sorted(d.name for d in ALL_PARAMS)
        for d in ALL_PARAMS:
            p = by_name[d.name]
            assert (p["units"], p["default"]) == (d.unit, d.default)
            assert p.get("min", float("-inf")) == d.min and p.get("max", float("inf")) == d.max


def _metadata(meta: ComponentMetadata) -> str:
    """The parameter metadata JSON once MAVSDK has fetched it (NOT_AVAILABLE until then)."""
    got = threading.Event()
    text: list[str] = []

    def on_update(update: Any, _ud: Any) -> None:
        if update.type == MetadataType.PARAMETER and update.json_metadata:
            text.append(update.json_metadata)
            got.set()

    meta.subscribe_metadata_available(on_update)
    if not got.wait(TIMEOUT_S):
        return str(meta.get_metadata(1, MetadataType.PARAMETER).json_metadata)
    return text[0]
