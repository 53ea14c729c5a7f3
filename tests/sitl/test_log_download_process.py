"""Log download from the fc process over real UDP (``fc.mavlink.log_download``), with pymavlink as the ground
station: the listing, whole and partial downloads byte for byte (the downloaded file read back with the
project's reader), the refusals, LOG_ERASE, and random log requests with fc still answering.

fc runs alone with a fake plant (``test_fc_process.start_fc``: ``--log tmp/fc.mcap``); a finished log of an
earlier flight is put beside its file first.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from reference.logs import TOPIC, finished_log
from test_fc_process import Gcs, Stack, start_fc, stop_fc

from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

TO_END = 0xFFFFFFFF
T_OLD = 1_700_000_000
OLD_RECORDS = 4000


def _start(root: Path) -> tuple[Stack, bytes]:
    """fc on ``root/fc.mcap`` beside a finished log of an earlier flight (returned), its own file created."""
    old = finished_log(root / "flight_old.mcap", OLD_RECORDS, T_OLD)
    s = start_fc(root)
    for _ in range(20):  # some exchanges: fc's own log has records
        s.plant.step()
    deadline = time.monotonic() + 10.0
    while not s.log.exists():  # the log writer child creates it
        assert time.monotonic() < deadline, "fc's log writer created no file"
        time.sleep(0.01)
    return s, old


@pytest.fixture(scope="module")
def served(tmp_path_factory: pytest.TempPathFactory) -> Iterator[tuple[Stack, bytes]]:
    """One fc for the tests that only read its logs (each lists afresh from its own station); on the way out
    it must stop cleanly, having reported no internal error."""
    s, old = _start(tmp_path_factory.mktemp("served"))
    try:
        yield s, old
        assert s.terminate() == 0
        assert not any("internal error" in line for line in s.stderr), s.stderr
    finally:
        stop_fc(s)


@pytest.fixture
def station(served: tuple[Stack, bytes]) -> Iterator[Gcs]:
    """A ground station of its own on the served fc's GCS link."""
    gcs = Gcs()
    gcs.fc_addr = served[0].gcs.fc_addr
    try:
        yield gcs
    finally:
        gcs.sock.close()


def _list(gcs: Gcs, start: int = 0, end: int = 0xFFFF) -> list[Any]:
    gcs.send(gcs.mav.log_request_list_encode(1, 1, start, end))
    first = gcs.expect_type("LOG_ENTRY")
    entries = [first]
    while entries[-1].id < entries[-1].last_log_num:
        entries.append(gcs.expect_type("LOG_ENTRY"))
    return entries


def _download(gcs: Gcs, log_id: int, ofs: int = 0, count: int = TO_END) -> tuple[bytes, list[Any]]:
    """LOG_REQUEST_DATA; the LOG_DATA answering it up to its last (a short one, or ``count`` bytes)."""
    gcs.send(gcs.mav.log_request_data_encode(1, 1, log_id, ofs, count))
    msgs: list[Any] = []
    got = 0
    while True:
        m = gcs.expect_type("LOG_DATA", lambda m: m.id == log_id)
        assert m.ofs == ofs + got, "a gap: fc sends in order and loopback loses nothing here"
        msgs.append(m)
        got += m.count
        if m.count < 90 or got >= count:
            return b"".join(bytes(m.data[:m.count]) for m in msgs), msgs


def test_list_and_download_whole_and_in_pieces_equal_the_files(served: tuple[Stack, bytes], station: Gcs,
                                                              tmp_path: Path) -> None:
    s, old = served
    gcs = station
    entries = _list(gcs)
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 2, 1), (1, 2, 1)]
    assert (entries[0].size, entries[0].time_utc) == (len(old), T_OLD)
    assert entries[1].size == s.log.stat().st_size and abs(entries[1].time_utc - time.time()) < 120

    t0 = time.monotonic()
    whole, msgs = _download(gcs, 0)
    wall_s = time.monotonic() - t0
    assert whole == old and len(msgs) == len(old) // 90 + 1
    print(f"log download: {len(old)} bytes in {wall_s:.3f} s wall ({len(old) / wall_s / 1000:.0f} kB/s)")
    out = tmp_path / "downloaded.mcap"
    out.write_bytes(whole)
    assert [r["i"] for _, _, r in read_messages(out, [TOPIC])] == list(range(OLD_RECORDS))

    head, msgs = _download(gcs, 0, 0, 1000)
    assert head == old[:1000] and [m.count for m in msgs] == [90] * 11 + [10]
    tail, _ = _download(gcs, 0, 1000)
    assert head + tail == old

    active, _ = _download(gcs, 1)  # fc's own file: up to the size listed (its writer only appends)
    assert len(active) == entries[1].size and s.log.read_bytes()[:len(active)] == active
    gcs.send(gcs.mav.log_request_end_encode(1, 1))


def test_bad_id_offset_and_range_are_answered_as_refusals_or_empty(served: tuple[Stack, bytes],
                                                                   station: Gcs) -> None:
    _, old = served
    gcs = station
    _list(gcs)
    gcs.send(gcs.mav.log_request_data_encode(1, 1, 9, 0, TO_END))
    gcs.statustext("LOG_REQUEST_DATA: no log id 9 (2 logs)")
    _, msgs = _download(gcs, 0, len(old) + 5000)  # past the end: one empty LOG_DATA
    assert [(m.ofs, m.count) for m in msgs] == [(len(old) + 5000, 0)]
    assert [e.id for e in _list(gcs, 1, 400)] == [1]  # the end clamped to the last log
    gcs.send(gcs.mav.log_request_list_encode(1, 1, 1, 0))
    gcs.statustext("LOG_REQUEST_LIST: start 1 is past end 0")
    gcs.send(gcs.mav.log_request_end_encode(1, 1))
    gcs.send(gcs.mav.log_request_end_encode(1, 1))  # nothing to end: ignored
    assert _download(gcs, 0, 90, 90)[0] == old[90:180]  # lists afresh, serves


def test_erase_removes_the_old_logs_not_the_one_being_written(tmp_path: Path) -> None:
    s, _ = _start(tmp_path)
    try:
        gcs = s.gcs
        assert len(_list(gcs)) == 2
        gcs.send(gcs.mav.log_erase_encode(1, 1))
        gcs.statustext("Logs erased: 1 removed, 1 kept")
        assert sorted(p.name for p in tmp_path.glob("*.mcap")) == ["fc.mcap"]
        entries = _list(gcs)
        assert [(e.id, e.num_logs) for e in entries] == [(0, 1)]
        assert s.terminate() == 0
        assert any(True for _ in read_messages(s.log, ["/fc/tick"]))  # fc's own log intact
    finally:
        stop_fc(s)


def test_random_log_requests_leave_fc_answering(served: tuple[Stack, bytes], station: Gcs) -> None:
    s, old = served
    rng = np.random.default_rng(21)
    mav = mavlink.MAVLink(None, 66, 190)
    junk: list[bytes] = []
    for _ in range(150):
        kind = int(rng.integers(4))
        if kind == 0:
            msg = mav.log_request_list_encode(1, 1, int(rng.integers(1 << 16)), int(rng.integers(1 << 16)))
        elif kind == 1:
            msg = mav.log_request_data_encode(1, 1, int(rng.integers(1 << 16)) % 4, int(rng.integers(1 << 32)),
                                              int(rng.choice([0, 90, 4096, TO_END, int(rng.integers(1 << 32))])))
        elif kind == 2:
            msg = mav.log_request_end_encode(1, int(rng.integers(256)))
        else:
            msg = mav.log_request_data_encode(int(rng.integers(256)), 1, 0, 0, TO_END)  # mostly not for us
        frame = msg.pack(mav)
        junk.append(frame)
        junk.append(frame[: int(rng.integers(1, len(frame)))])  # truncated
        junk.append(frame[:-1] + bytes([frame[-1] ^ 0x5A]))  # bad CRC
    attacker = Gcs()  # on both links, from a socket of its own
    try:
        for i, data in enumerate(junk):
            attacker.fc_addr = s.gcs.fc_addr if i % 2 else s.api.fc_addr
            attacker.send_raw(data)
    finally:
        attacker.sock.close()
    entries = _list(station)  # the station's request replaces whatever the junk left streaming
    assert (entries[0].id, entries[0].num_logs, entries[0].size) == (0, 2, len(old))
    assert _download(station, 0)[0] == old
    assert s.proc.poll() is None
