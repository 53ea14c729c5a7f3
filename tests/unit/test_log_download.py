"""The log microservice (``fc.mavlink.log_download``) over ``fc.onboard_logs``, with a fake link that keeps every
datagram: the frames decoded by pymavlink, their fields against the files' bytes, sizes and times."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from reference.logs import TOPIC, finished_log

from fc import onboard_logs
from fc.mavlink.log_download import (
    BURST,
    CHUNK_BYTES,
    MSG_ID_LOG_ERASE,
    MSG_ID_LOG_REQUEST_DATA,
    MSG_ID_LOG_REQUEST_END,
    MSG_ID_LOG_REQUEST_LIST,
    TO_END,
    LogDownload,
    LogRequest,
)
from fc.mavlink.telemetry import Outbox
from sitl_common.mcaplog import read_messages

ADDR = ("127.0.0.1", 14550)
T_OLD = 1_700_000_000  # modification times of the prepared logs (UTC s)


class _Udp:
    def __init__(self) -> None:
        self.sent: list[tuple[bytes, tuple[str, int]]] = []

    def sendto(self, data: bytes, addr: tuple[str, int]) -> None:
        self.sent.append((data, addr))


class FakeLink:
    def __init__(self, name: str = "gcs") -> None:
        self.name = name
        self.outbox = Outbox(1)
        self.udp = _Udp()
        self._mav = mavlink.MAVLink(None, 255, 190)
        self._mav.robust_parsing = True

    def messages(self) -> list[Any]:
        out = []
        for data, addr in self.udp.sent:
            assert addr == ADDR
            out.extend(self._mav.parse_buffer(data) or [])
        self.udp.sent.clear()
        return out


class Server:
    """A LogDownload, its link and the texts it said."""

    def __init__(self, directory: Path | None, active: Path | None = None) -> None:
        self.refusals: list[str] = []
        self.notes: list[str] = []
        self.link = FakeLink()
        self.logs = LogDownload(directory=directory, active=active, refuse=self.refusals.append,
                                notify=lambda _sev, text: self.notes.append(text))
        self.now = 0.0

    def request(self, msg_id: int, **fields: Any) -> None:
        self.logs.handle(self.link, LogRequest(msg_id, type("Msg", (), fields)(), 255, 190, ADDR))

    def drain(self) -> list[Any]:
        """Pump until idle (each pump one datagram of at most BURST frames); the messages sent."""
        for _ in range(100_000):
            if not self.logs.streaming:
                break
            self.logs.pump(self.now)
            self.now += 1.0
        return self.link.messages()


@pytest.fixture
def logdir(tmp_path: Path) -> Path:
    finished_log(tmp_path / "b_flight.mcap", 300, T_OLD + 100)
    finished_log(tmp_path / "a_flight.mcap", 50, T_OLD)
    (tmp_path / "notes.txt").write_text("not a log")
    (tmp_path / "elsewhere.mcap").symlink_to(tmp_path / "notes.txt")  # a link: not served, not erased
    (tmp_path / "fc.mcap").write_bytes(b"\x89MCAP0\r\n" + bytes(range(256)) * 3)  # being written
    return tmp_path


def _download(server: Server, log_id: int, ofs: int = 0, count: int = TO_END) -> tuple[bytes, list[Any]]:
    server.request(MSG_ID_LOG_REQUEST_DATA, id=log_id, ofs=ofs, count=count)
    msgs = server.drain()
    assert all(m.get_type() == "LOG_DATA" and m.id == log_id for m in msgs)
    pos = ofs
    out = b""
    for m in msgs:
        assert m.ofs == pos
        out += bytes(m.data[:m.count])
        assert not any(m.data[m.count:])  # the rest zeros
        pos += m.count
    return out, msgs


def test_listing_numbers_the_logs_oldest_first_with_sizes_and_times(logdir: Path) -> None:
    server = Server(logdir, active=logdir / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    entries = server.drain()
    names = ["a_flight.mcap", "b_flight.mcap", "fc.mcap"]
    assert [(e.id, e.num_logs, e.last_log_num) for e in entries] == [(0, 3, 2), (1, 3, 2), (2, 3, 2)]
    assert [e.size for e in entries] == [(logdir / n).stat().st_size for n in names]
    assert [e.time_utc for e in entries[:2]] == [T_OLD, T_OLD + 100]
    # A re-request of a range (start > 0) keeps the ids; the end is clamped to the last entry.
    server.request(MSG_ID_LOG_REQUEST_LIST, start=1, end=50)
    assert [(e.id, e.last_log_num) for e in server.drain()] == [(1, 2), (2, 2)]


@pytest.mark.parametrize("directory", [None, "empty"])
def test_no_logs_answer_one_entry_with_num_logs_0(tmp_path: Path, directory: str | None) -> None:
    server = Server(None if directory is None else tmp_path)
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    entries = server.drain()
    assert [(e.id, e.num_logs, e.last_log_num, e.size, e.time_utc) for e in entries] == [(0, 0, 0, 0, 0)]
    server.request(MSG_ID_LOG_REQUEST_DATA, id=0, ofs=0, count=TO_END)
    assert server.drain() == [] and server.refusals == ["LOG_REQUEST_DATA: no log id 0 (0 logs)"]


def test_download_to_the_end_equals_the_file_and_reads_back(logdir: Path, tmp_path: Path) -> None:
    server = Server(logdir, active=logdir / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    size = server.drain()[1].size
    data, msgs = _download(server, 1)
    assert data == (logdir / "b_flight.mcap").read_bytes() and len(data) == size
    assert [m.count for m in msgs[:-1]] == [CHUNK_BYTES] * (len(msgs) - 1) and msgs[-1].count == size % 90
    out = tmp_path / "downloaded.mcap"
    out.write_bytes(data)
    assert [r["i"] for _, _, r in read_messages(out, [TOPIC])] == list(range(300))


def test_download_in_pieces_and_past_the_end(logdir: Path) -> None:
    server = Server(logdir, active=logdir / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    size = server.drain()[0].size
    whole = (logdir / "a_flight.mcap").read_bytes()
    first, msgs = _download(server, 0, 0, 1000)
    assert first == whole[:1000] and [m.count for m in msgs] == [90] * 11 + [10]
    middle, msgs = _download(server, 0, 1000, 900)  # exactly ten full chunks: no short one after them
    assert middle == whole[1000:1900] and len(msgs) == 10
    rest, _ = _download(server, 0, 1900)
    assert first + middle + rest == whole
    # At and past the end: one LOG_DATA with count 0 at the offset asked for.
    for ofs in (size, size + 12345):
        data, msgs = _download(server, 0, ofs)
        assert data == b"" and [(m.ofs, m.count) for m in msgs] == [(ofs, 0)]
    # count 0: the same.
    _, msgs = _download(server, 0, 10, 0)
    assert [(m.ofs, m.count) for m in msgs] == [(10, 0)]


def test_the_file_being_written_is_served_up_to_its_listed_size(logdir: Path) -> None:
    active = logdir / "fc.mcap"
    server = Server(logdir, active=active)
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    listed = server.drain()[2].size
    with open(active, "ab") as f:
        f.write(b"more after the listing")
    data, _ = _download(server, 2)
    assert data == active.read_bytes()[:listed] and len(data) == listed


def test_bad_requests_are_refused_and_the_session_goes_on(logdir: Path) -> None:
    server = Server(logdir, active=logdir / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_DATA, id=7, ofs=0, count=TO_END)  # lists first: 3 logs
    assert server.drain() == [] and server.refusals == ["LOG_REQUEST_DATA: no log id 7 (3 logs)"]
    server.request(MSG_ID_LOG_REQUEST_LIST, start=2, end=1)
    assert server.drain() == [] and server.refusals[-1] == "LOG_REQUEST_LIST: start 2 is past end 1"
    server.request(MSG_ID_LOG_REQUEST_END)  # ends the session (the file closed), nothing sent
    server.request(MSG_ID_LOG_REQUEST_END)
    assert server.drain() == []
    data, _ = _download(server, 0, 0, 100)
    assert data == (logdir / "a_flight.mcap").read_bytes()[:100]


def test_a_new_request_replaces_the_one_being_answered_and_streaming_is_paced(logdir: Path) -> None:
    server = Server(logdir, active=logdir / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_DATA, id=1, ofs=0, count=TO_END)
    assert server.logs.pump(5.0) == pytest.approx(0.002)  # one datagram, then the period
    assert server.logs.pump(5.001) == pytest.approx(0.001)  # not due: nothing sent
    assert len(server.link.udp.sent) == 1
    msgs = server.link.messages()
    assert [m.ofs for m in msgs] == [i * 90 for i in range(BURST)]
    server.request(MSG_ID_LOG_REQUEST_DATA, id=1, ofs=45, count=100)  # a gap re-requested
    msgs = server.drain()
    assert [(m.ofs, m.count) for m in msgs] == [(45, 90), (135, 10)]
    assert not server.logs.streaming and server.logs.pump(99.0) == float("inf")


def test_erase_keeps_the_active_file_and_files_still_written(logdir: Path) -> None:
    active = logdir / "fc.mcap"
    unfinished_old = logdir / "c_killed.mcap"  # cut short long ago: erased
    unfinished_old.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    os.utime(unfinished_old, (T_OLD, T_OLD))
    written = logdir / "sim.mcap"  # another process writing it now: kept
    written.write_bytes(b"\x89MCAP0\r\n" + b"\0" * 100)
    server = Server(logdir, active=active)
    server.request(MSG_ID_LOG_REQUEST_DATA, id=0, ofs=0, count=TO_END)
    server.logs.pump(0.0)
    server.request(MSG_ID_LOG_ERASE, target_system=1, target_component=1)
    assert not server.logs.streaming  # the download in progress ended
    assert server.notes == ["Logs erased: 3 removed, 2 kept (being written)"]
    assert sorted(p.name for p in logdir.iterdir()) == ["elsewhere.mcap", "fc.mcap", "notes.txt", "sim.mcap"]
    server.link.messages()
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    assert [e.size for e in server.drain()] == [written.stat().st_size, active.stat().st_size]


def test_erasable_rule() -> None:
    entry = onboard_logs.LogFile(Path("/nonexistent/x.mcap"), 10, 1000, active=False)
    assert not onboard_logs.erasable(entry, now_s=1000 + onboard_logs.WRITING_QUIET_S - 1)
    assert onboard_logs.erasable(entry, now_s=1000 + onboard_logs.WRITING_QUIET_S)
    assert not onboard_logs.erasable(onboard_logs.LogFile(entry.path, 10, 0, active=True), now_s=1e9)


def test_random_requests_never_raise_and_stay_within_the_files(logdir: Path) -> None:
    rng = np.random.default_rng(2112)
    server = Server(logdir, active=logdir / "fc.mcap")
    paths = [*sorted(logdir.glob("*_flight.mcap")), logdir / "fc.mcap"]
    sizes = {i: p.stat().st_size for i, p in enumerate(paths)}
    kinds = [MSG_ID_LOG_REQUEST_LIST, MSG_ID_LOG_REQUEST_DATA, MSG_ID_LOG_REQUEST_END]
    for _ in range(300):
        kind = kinds[int(rng.integers(len(kinds)))]
        if kind == MSG_ID_LOG_REQUEST_LIST:
            server.request(kind, start=int(rng.integers(0, 1 << 16)), end=int(rng.integers(0, 1 << 16)))
        elif kind == MSG_ID_LOG_REQUEST_DATA:
            count = int(rng.choice([0, 1, 89, 90, 91, int(rng.integers(0, 1 << 32)), TO_END]))
            server.request(kind, id=int(rng.integers(0, 5)), ofs=int(rng.integers(0, 1 << 32)) >> int(
                rng.integers(0, 32)), count=count)
        else:
            server.request(kind)
        for m in server.drain():
            if m.get_type() == "LOG_DATA":
                assert 0 <= m.count <= 90 and (m.count == 0 or m.ofs + m.count <= sizes[m.id])
            else:
                assert m.get_type() == "LOG_ENTRY" and m.num_logs == 3 and m.id <= m.last_log_num <= 2


def test_fc_own_log_is_listed_before_its_writer_creates_it(tmp_path: Path) -> None:
    finished_log(tmp_path / "old.mcap", 5, T_OLD)
    server = Server(tmp_path, active=tmp_path / "fc.mcap")
    server.request(MSG_ID_LOG_REQUEST_LIST, start=0, end=0xFFFF)
    assert [(e.id, e.num_logs, e.size) for e in server.drain()][1:] == [(1, 2, 0)]
