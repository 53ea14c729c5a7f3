"""MAVLink FTP of the real ``python -m fc`` process (the fake plant of test_fc_process) over UDP, with the spec-built
client of ``ftp_client``: the served root, the onboard logs (and nothing else of their directory) downloaded by
burst reads equal to the files, the metadata file's CRC, and random requests (opcodes, sizes, offsets, sessions,
paths, sequence numbers) that fc keeps answering one by one, holding no file open after ResetSessions. Every wait
is on a message with a timeout."""

from __future__ import annotations

import os
import re
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from ftp_client import ACK, BURST, ERR_FILE_NOT_FOUND, NAK, OPEN_RO, RESET, FtpClient
from test_fc_process import Stack, start_fc, stop_fc

from fc.mavlink.component_metadata import GENERAL_PATH, MetadataFiles
from fc.params import crc32_part

pytestmark = pytest.mark.sitl

REQUESTS = 400


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    (tmp_path / "flight_1.mcap").write_bytes(bytes(range(256)) * 400)  # an earlier flight's log: 102 400 bytes
    (tmp_path / "notes.txt").write_text("not a log")  # beside the logs, not served
    s = start_fc(tmp_path)
    try:
        yield s
    finally:
        stop_fc(s)


def _open_files(pid: int, under: Path) -> list[str]:
    """The regular files under ``under`` that process ``pid`` holds open."""
    out = []
    for fd in os.listdir(f"/proc/{pid}/fd"):
        try:
            target = os.readlink(f"/proc/{pid}/fd/{fd}")
        except OSError:
            continue
        if target.startswith(str(under)):
            out.append(target)
    return out


def _exit_line(stack: Stack, timeout_s: float = 10.0) -> str:
    """fc's exit line, once the stderr reader has it (the process has exited)."""
    deadline = time.monotonic() + timeout_s
    while True:
        line = next((ln for ln in stack.stderr if ln.startswith("fc: stopped;")), None)
        if line is not None:
            return line
        assert time.monotonic() < deadline, f"no exit line: {''.join(stack.stderr)}"
        time.sleep(0.01)  # the reader thread appends it


def test_logs_listed_and_downloaded_equal_the_files(stack: Stack, tmp_path: Path) -> None:
    c = FtpClient(stack.gcs)
    assert c.list("/") == ["Detc", "Dlog"]
    assert "Fflight_1.mcap\t102400" in c.list("/log")
    assert not any("notes.txt" in e for e in c.list("/log"))
    assert c.request(OPEN_RO, data=b"/log/notes.txt").data == bytes([ERR_FILE_NOT_FOUND])
    deadline = time.monotonic() + 30.0
    while not any(e.startswith("Ffc.mcap\t") for e in c.list("/log")):  # fc's log writer has created it
        assert time.monotonic() < deadline, "fc.mcap never listed"
    assert c.download("/log/flight_1.mcap") == (tmp_path / "flight_1.mcap").read_bytes()
    assert c.crc32("/log/flight_1.mcap") == crc32_part((tmp_path / "flight_1.mcap").read_bytes())
    general = c.download("/" + GENERAL_PATH)
    assert general == MetadataFiles().general and c.crc32(GENERAL_PATH) == crc32_part(general)
    mcap = c.download("log/fc.mcap")  # the log being written: its bytes up to its size at the open
    assert _open_files(stack.proc.pid, tmp_path) == []
    stop_fc(stack)
    assert (tmp_path / "fc.mcap").read_bytes()[:len(mcap)] == mcap


def test_random_requests_are_answered_and_leave_no_file_open(stack: Stack, tmp_path: Path) -> None:
    rng = np.random.default_rng(20261224)
    c = FtpClient(stack.gcs)
    paths = [b"/", b"/log", b"log/flight_1.mcap", b"/log/fc.mcap", b"/etc/extras/parameters.json.xz",
             b"/../../etc/passwd", b"log/../../x", b"@PARAM/param.pck", b"/log/nope", b"\xff\xfe/log", b"/" * 239,
             b"a" * 300]
    opcodes = [*range(0, 17), 99, 128, 129, 255]
    seq = 0
    naks = acks = 0
    for i in range(REQUESTS):
        opcode = int(rng.choice(opcodes))
        path = paths[int(rng.integers(len(paths)))]
        data = path if rng.random() < 0.8 else rng.integers(0, 256, int(rng.integers(0, 240)), np.uint8).tobytes()
        size = int(rng.integers(0, 256)) if rng.random() < 0.2 else None
        offset = int(rng.choice([0, 1, 238, 239, 102399, 102400, 2**31, 2**32 - 1]))
        session = int(rng.choice([0, 0, 0, 1, 255]))
        roll = rng.random()
        if roll < 0.1 and i:
            pass  # a repeat of the last sequence number
        elif roll < 0.2:
            seq = 0xFFFF if i == 1 else int(rng.integers(0, 0x10000))  # anywhere, the wrap to 0 among them
        else:
            seq = (seq + 1000) & 0xFFFF  # well clear of a burst's packet numbers
        sent = c.send(opcode, data=data[:239], offset=offset, session=session, size=size, seq=seq)
        r = c.reply(sent)  # every request gets its answer (a burst: its first packet)
        assert r.opcode in (ACK, NAK)
        naks += r.opcode == NAK
        acks += r.opcode == ACK
        if opcode == BURST and r.opcode == ACK:
            seq = (seq + 1000) & 0xFFFF
    assert naks > 100 and acks > 20
    c.seq = (seq + 1000) & 0xFFFF
    assert c.request(RESET).opcode == ACK
    assert _open_files(stack.proc.pid, tmp_path) == []
    # Still serving: a listing and a download after all that.
    assert "Fflight_1.mcap\t102400" in c.list("log")
    assert c.download("log/flight_1.mcap") == (tmp_path / "flight_1.mcap").read_bytes()
    stack.gcs.send(stack.gcs.mav.param_request_read_encode(1, 1, b"MDL_MASS", -1))
    assert stack.gcs.expect_type("PARAM_VALUE", lambda m: m.param_id == "MDL_MASS").param_value == \
        pytest.approx(1.06)
    assert stack.proc.poll() is None
    stop_fc(stack)
    assert stack.proc.returncode == 0
    exit_line = _exit_line(stack)
    counters = {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", exit_line)}
    # Every request counted; the NAKs fc sent are the client's less the ones that were resends of a NAK.
    assert counters["ftp_requests"] == c.sent and counters["internal_errors"] == 0
    assert c.naks - counters["ftp_resends"] <= counters["ftp_naks"] <= c.naks
    assert not any("Traceback" in line or "internal error" in line.lower() for line in stack.stderr)
