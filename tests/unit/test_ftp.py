"""fc.mavlink.ftp's server in process (PX4's mavlink_ftp.cpp behaviour and error codes) over a tree with the
component metadata files and a logs directory on disk, and fc.mavlink.component_metadata's files decoded."""

from __future__ import annotations

import errno
import json
import lzma
import os
import struct
import zlib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.generator.mavcrc import x25crc

from fc.mavlink import ftp
from fc.mavlink.component_metadata import (
    COMPONENT_METADATA_CRC_EXTRA,
    GENERAL_PATH,
    PARAMETERS_PATH,
    MetadataFiles,
)
from fc.params import ALL_PARAMS, crc32_part
from mavlean import Encoder

LOG_BYTES = bytes(range(256)) * 320  # 81 920 bytes: three bursts of PX4's 35 000-byte chunk


def _open_fds() -> int:
    return len(os.listdir("/proc/self/fd"))


@pytest.fixture
def server(tmp_path: Path) -> ftp.FtpServer:
    logs = tmp_path / "logs"
    (logs / "old").mkdir(parents=True)
    (logs / "fc.mcap").write_bytes(LOG_BYTES)
    (logs / "empty.bin").write_bytes(b"")
    (tmp_path / "secret.txt").write_text("outside the root")
    (logs / "link.txt").symlink_to(tmp_path / "secret.txt")
    os.mkfifo(logs / "pipe")
    tree = ftp.FtpTree(files=MetadataFiles().files(), mounts={"log": logs})
    return ftp.FtpServer(tree)


class Client:
    """Requests with a running sequence number, as a GCS sends them."""

    def __init__(self, server: ftp.FtpServer) -> None:
        self.server = server
        self.seq = 0

    def request(self, opcode: int, *, path: str = "", offset: int = 0, session: int = 0, size: int | None = None,
                data: bytes | None = None) -> list[bytes]:
        self.seq += 1
        payload = ftp.request_payload(seq=self.seq, opcode=opcode, session=session, offset=offset,
                                      data=path.encode() if data is None else data, size=size)
        return self.server.handle(payload, peer="peer")

    def one(self, opcode: int, **kw: object) -> tuple[int, int, int, bytes]:
        """(opcode of the reply, its req_opcode, offset, data) of the one reply; checks seq + 1."""
        (reply,) = self.request(opcode, **kw)  # type: ignore[arg-type]
        assert len(reply) == ftp.PAYLOAD_LEN
        seq, _, op, size, req, _, _, offset = ftp.header(reply)
        assert seq == self.seq + 1 and req == opcode
        return op, req, offset, reply[12:12 + size]

    def nak(self, opcode: int, **kw: object) -> bytes:
        op, _, _, data = self.one(opcode, **kw)
        assert op == ftp.OP_NAK
        return data

    def ack(self, opcode: int, **kw: object) -> bytes:
        op, _, _, data = self.one(opcode, **kw)
        assert op == ftp.OP_ACK, f"NAK {list(data)}"
        return data

    def listing(self, path: str) -> list[str]:
        entries: list[str] = []
        while True:
            op, _, _, data = self.one(ftp.OP_LIST_DIRECTORY, path=path, offset=len(entries))
            if op == ftp.OP_NAK:
                assert data == bytes([ftp.ERR_EOF])
                return entries
            entries += [e.decode() for e in data.split(b"\0") if e]

    def burst(self, offset: int) -> tuple[bytes, bool]:
        """One burst from ``offset``: (bytes, ended with NAK EOF)."""
        assert self.request(ftp.OP_BURST_READ_FILE, offset=offset) == []
        out = bytearray()
        now = 0.0
        expect_seq = self.seq + 1
        while True:
            packets, peer, _ = self.server.pump(now)
            now += ftp.BURST_PERIOD_S
            assert peer == "peer"
            for p in packets:
                seq, _, op, size, req, complete, _, off = ftp.header(p)
                assert (seq, req) == (expect_seq & 0xFFFF, ftp.OP_BURST_READ_FILE)
                expect_seq += 1
                if op == ftp.OP_NAK:
                    assert p[12:12 + size] == bytes([ftp.ERR_EOF])
                    return bytes(out), True
                assert off == offset + len(out)
                out += p[12:12 + size]
                if complete:
                    return bytes(out), False


def test_listing_of_the_root_the_metadata_and_the_logs(server: ftp.FtpServer) -> None:
    c = Client(server)
    files = MetadataFiles()
    assert c.listing("/") == ["Detc", "Dlog"]
    assert c.listing("") == ["Detc", "Dlog"]
    assert c.listing("etc") == ["Dextras"]
    assert c.listing("/etc/extras") == [f"Fcomponent_general.json.xz\t{len(files.general)}",
                                        f"Fparameters.json.xz\t{len(files.parameters)}"]
    # Directories then files by name; the link out of the root and the FIFO are not listed.
    assert c.listing("/log") == ["Dold", "Fempty.bin\t0", f"Ffc.mcap\t{len(LOG_BYTES)}"]
    assert c.listing("/log/old") == []  # an empty directory: NAK EOF at once
    assert c.nak(ftp.OP_LIST_DIRECTORY, path="/log", offset=3) == bytes([ftp.ERR_EOF])
    for missing in ("/nope", "/log/nope", "/log/fc.mcap", "/..", "/log/../..", "/log/link.txt"):
        assert c.nak(ftp.OP_LIST_DIRECTORY, path=missing) == bytes([ftp.ERR_FILE_NOT_FOUND]), missing


def test_listing_splits_at_the_payload_size(tmp_path: Path) -> None:
    names = [f"flight_{i:03d}_with_a_long_name.mcap" for i in range(30)]
    for name in names:
        (tmp_path / name).write_bytes(b"x" * 7)
    c = Client(ftp.FtpServer(ftp.FtpTree(files={}, mounts={"log": tmp_path})))
    (reply,) = c.request(ftp.OP_LIST_DIRECTORY, path="log")
    assert ftp.header(reply)[3] <= ftp.MAX_DATA
    assert c.listing("log") == [f"F{n}\t7" for n in names]


def test_a_mount_shows_only_its_pattern(tmp_path: Path) -> None:
    (tmp_path / "sub").mkdir()
    (tmp_path / "sub" / "deep.mcap").write_bytes(b"d")
    (tmp_path / "flight.mcap").write_bytes(b"f" * 5)
    (tmp_path / "key.txt").write_text("a signing key, say")
    c = Client(ftp.FtpServer(ftp.FtpTree(files={}, mounts={"log": ftp.Mount(tmp_path, "*.mcap", subdirs=False)})))
    assert c.listing("/log") == ["Fflight.mcap\t5"]
    assert c.ack(ftp.OP_CALC_FILE_CRC32, path="/log/flight.mcap") == struct.pack("<I", crc32_part(b"f" * 5))
    for hidden in ("/log/key.txt", "/log/sub/deep.mcap", "/log/sub"):
        assert c.nak(ftp.OP_OPEN_FILE_RO, path=hidden) == bytes([ftp.ERR_FILE_NOT_FOUND]), hidden
        assert c.nak(ftp.OP_LIST_DIRECTORY, path=hidden) == bytes([ftp.ERR_FILE_NOT_FOUND]), hidden


def test_open_read_crc_and_terminate(server: ftp.FtpServer) -> None:
    c = Client(server)
    before = _open_fds()
    assert c.ack(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap") == struct.pack("<I", len(LOG_BYTES))
    assert _open_fds() == before + 1
    got = bytearray()
    while len(got) < len(LOG_BYTES):
        chunk = c.ack(ftp.OP_READ_FILE, offset=len(got), size=ftp.MAX_DATA)
        assert len(chunk) == min(ftp.MAX_DATA, len(LOG_BYTES) - len(got))
        got += chunk
    assert bytes(got) == LOG_BYTES
    assert c.nak(ftp.OP_READ_FILE, offset=len(LOG_BYTES)) == bytes([ftp.ERR_EOF])
    assert c.nak(ftp.OP_READ_FILE, offset=0, session=1) == bytes([ftp.ERR_INVALID_SESSION])
    assert c.nak(ftp.OP_OPEN_FILE_RO, path="etc/extras/parameters.json.xz") == \
        bytes([ftp.ERR_NO_SESSIONS_AVAILABLE])
    crc = c.ack(ftp.OP_CALC_FILE_CRC32, path="log/fc.mcap")
    assert struct.unpack("<I", crc)[0] == crc32_part(LOG_BYTES)
    assert c.ack(ftp.OP_TERMINATE_SESSION) == b""
    assert _open_fds() == before
    assert c.nak(ftp.OP_TERMINATE_SESSION) == bytes([ftp.ERR_INVALID_SESSION])
    assert c.nak(ftp.OP_READ_FILE, offset=0) == bytes([ftp.ERR_INVALID_SESSION])
    # The virtual files read like real ones.
    files = MetadataFiles()
    assert c.ack(ftp.OP_OPEN_FILE_RO, path="/" + GENERAL_PATH) == struct.pack("<I", len(files.general))
    assert c.ack(ftp.OP_READ_FILE, offset=0) == files.general[:ftp.MAX_DATA]
    assert c.ack(ftp.OP_RESET_SESSIONS) == b""
    assert server.session is None


def test_burst_read_in_px4_chunks_equals_the_file(server: ftp.FtpServer) -> None:
    c = Client(server)
    c.ack(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap")
    got = b""
    bursts = 0
    while True:
        part, eof = c.burst(len(got))
        got += part
        bursts += 1
        if eof:
            break
        assert ftp.BURST_CHUNK_BYTES < len(part) <= ftp.BURST_CHUNK_BYTES + ftp.MAX_DATA
    assert got == LOG_BYTES and bursts == 3
    assert c.nak(ftp.OP_BURST_READ_FILE, offset=len(LOG_BYTES)) == bytes([ftp.ERR_EOF])
    c.ack(ftp.OP_TERMINATE_SESSION)
    assert c.nak(ftp.OP_BURST_READ_FILE, offset=0) == bytes([ftp.ERR_INVALID_SESSION])
    assert not server.active


@pytest.mark.parametrize("opcode", sorted(ftp.WRITE_OPS))
def test_writes_are_refused_file_protected(server: ftp.FtpServer, opcode: int) -> None:
    c = Client(server)
    assert c.nak(opcode, path="/log/fc.mcap") == bytes([ftp.ERR_FILE_PROTECTED])
    assert (Path(server.tree.lookup("log").host) / "fc.mcap").read_bytes() == LOG_BYTES  # type: ignore[union-attr]


def test_bad_requests_get_px4s_error_codes(server: ftp.FtpServer) -> None:
    c = Client(server)
    assert c.nak(ftp.OP_WRITE_FILE, data=b"abc") == bytes([ftp.ERR_INVALID_SESSION])
    assert c.nak(99) == bytes([ftp.ERR_UNKNOWN_COMMAND])
    assert c.nak(ftp.OP_ACK) == bytes([ftp.ERR_UNKNOWN_COMMAND])
    assert c.nak(ftp.OP_LIST_DIRECTORY, path="/", size=240) == bytes([ftp.ERR_INVALID_DATA_SIZE])
    assert c.nak(ftp.OP_OPEN_FILE_RO, path="@PARAM/param.pck") == bytes([ftp.ERR_FILE_NOT_FOUND])
    # Paths cannot leave the root: ".." above it, a link out of a mount, a mount's parent.
    for path in ("/../secret.txt", "log/../../secret.txt", "/log/link.txt", "/log/../../../etc/passwd"):
        assert c.nak(ftp.OP_OPEN_FILE_RO, path=path) == bytes([ftp.ERR_FILE_NOT_FOUND]), path
        assert c.nak(ftp.OP_CALC_FILE_CRC32, path=path) == bytes([ftp.ERR_FILE_NOT_FOUND]), path
    assert c.nak(ftp.OP_OPEN_FILE_RO, path="/log/old") == bytes([ftp.ERR_FAIL_ERRNO, errno.EISDIR])
    assert c.nak(ftp.OP_OPEN_FILE_RO, path="/etc") == bytes([ftp.ERR_FAIL_ERRNO, errno.EISDIR])
    assert c.nak(ftp.OP_OPEN_FILE_RO, path="/log/pipe") == bytes([ftp.ERR_FILE_NOT_FOUND])  # never blocks
    assert c.nak(ftp.OP_OPEN_FILE_RO, data=b"\xff\xfe") == bytes([ftp.ERR_FILE_NOT_FOUND])
    assert c.ack(ftp.OP_OPEN_FILE_RO, path="/log/old/../empty.bin") == struct.pack("<I", 0)
    assert c.nak(ftp.OP_READ_FILE, offset=0) == bytes([ftp.ERR_EOF])
    assert server.session is not None
    c.ack(ftp.OP_RESET_SESSIONS)
    assert server.session is None


def test_the_session_id_is_the_one_the_open_asked(server: ftp.FtpServer) -> None:
    c = Client(server)
    (reply,) = c.request(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap", session=223)  # MAVProxy picks its ids
    assert ftp.header(reply)[1:3] == (223, ftp.OP_ACK)
    assert c.nak(ftp.OP_READ_FILE, offset=0, session=0) == bytes([ftp.ERR_INVALID_SESSION])
    (reply,) = c.request(ftp.OP_READ_FILE, offset=0, session=223)
    assert ftp.header(reply)[1:3] == (223, ftp.OP_ACK) and reply[12:12 + ftp.MAX_DATA] == LOG_BYTES[:ftp.MAX_DATA]
    assert c.request(ftp.OP_BURST_READ_FILE, offset=len(LOG_BYTES) - 10, session=223) == []
    packets, _, _ = server.pump(0.0)
    assert [ftp.header(p)[1:3] for p in packets] == [(223, ftp.OP_ACK), (223, ftp.OP_NAK)]
    assert c.nak(ftp.OP_TERMINATE_SESSION, session=0) == bytes([ftp.ERR_INVALID_SESSION])
    assert c.ack(ftp.OP_TERMINATE_SESSION, session=223) == b"" and server.session is None


def test_a_repeated_sequence_number_gets_the_last_reply_again(server: ftp.FtpServer) -> None:
    c = Client(server)
    first = c.request(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap")
    c.seq -= 1  # the client did not get the ACK and sends the same request again
    assert c.request(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap") == first  # not NoSessionsAvailable
    assert server.resends == 1
    # A large reply (a read) is not kept: its repeat is read again, with the same bytes.
    read = c.request(ftp.OP_READ_FILE, offset=0)
    c.seq -= 1
    assert c.request(ftp.OP_READ_FILE, offset=0) == read and server.resends == 1


def test_an_idle_session_is_closed(server: ftp.FtpServer) -> None:
    c = Client(server)
    before = _open_fds()
    c.ack(ftp.OP_OPEN_FILE_RO, path="/log/fc.mcap")
    assert server.pump(100.0)[2] == pytest.approx(ftp.SESSION_IDLE_S)
    assert server.session is not None and server.pump(100.0 + ftp.SESSION_IDLE_S - 0.1)[0] == []
    assert server.session is not None
    server.pump(100.0 + ftp.SESSION_IDLE_S)
    assert server.session is None and _open_fds() == before and not server.active


def test_metadata_files_hold_every_parameter_with_unit_and_range() -> None:
    files = MetadataFiles()
    with lzma.open(__import__("io").BytesIO(files.general)) as f:
        general = json.load(f)
    assert general == {"version": 1, "metadataTypes": [
        {"type": 1, "uri": "mftp://" + PARAMETERS_PATH, "fileCrc": zlib.crc32(files.parameters)}]}
    # xz as QGC's decoder (xz-embedded) reads it: the stream's check CRC32 (flags 0x00 0x01), one block whose one
    # filter is LZMA2 (block flags 0x00: one filter, no size fields; filter 0x21, 1 property byte: dictionary
    # 0x10 = 1 MiB).
    for xz in (files.general, files.parameters):
        assert xz[:8] == b"\xfd7zXZ\x00\x00\x01" and xz[13:17] == b"\x00\x21\x01\x10"
    doc = json.loads(lzma.decompress(files.parameters))
    assert doc["version"] == 1
    by_name = {p["name"]: p for p in doc["parameters"]}
    assert list(by_name) == [d.name for d in ALL_PARAMS]
    allowed = {"name", "type", "shortDesc", "longDesc", "units", "default", "decimalPlaces", "min", "max",
               "increment", "rebootRequired", "group", "category", "volatile", "values", "bitmask"}
    for d in ALL_PARAMS:
        p = by_name[d.name]
        assert set(p) <= allowed
        assert p["type"] == ("Int32" if d.is_int else "Float")
        assert (p["units"], p["default"]) == (d.unit, d.default)
        assert p.get("min", float("-inf")) == d.min and p.get("max", float("inf")) == d.max
        assert p["shortDesc"] and d.description.startswith(p["shortDesc"]) and p["group"]
        assert p["decimalPlaces"] == 0 if d.is_int else 3 <= p["decimalPlaces"] <= 7
        if d.values is not None:
            assert p["values"] == [{"value": k, "description": v} for k, v in d.values.items()]
    assert by_name["MDL_MASS"] | {"longDesc": ""} == {
        "name": "MDL_MASS", "type": "Float", "shortDesc": "controller model: vehicle mass", "longDesc": "",
        "units": "kg", "default": 1.06, "decimalPlaces": 3, "group": "Controller Model", "min": 0.0,
        "max": 1000.0}
    assert "(0, 1000] kg" in by_name["MDL_MASS"]["longDesc"]


def test_component_metadata_message() -> None:
    # CRC extra from common.xml's definition, computed as pymavlink's generator does.
    crc = x25crc()
    crc.accumulate_str("COMPONENT_METADATA ")
    for ctype, name, n in (("uint32_t", "time_boot_ms", 0), ("uint32_t", "file_crc", 0), ("char", "uri", 100)):
        crc.accumulate_str(f"{ctype} ")
        crc.accumulate_str(f"{name} ")
        if n:
            crc.accumulate([n])
    assert (crc.crc & 0xFF) ^ (crc.crc >> 8) == COMPONENT_METADATA_CRC_EXTRA
    files = MetadataFiles()
    frame = files.component_metadata(Encoder(1, 1), 123456)
    assert frame[0] == 0xFD and int.from_bytes(frame[7:10], "little") == 397
    n = frame[1]
    payload = frame[10:10 + n].ljust(108, b"\0")
    t, file_crc, uri = struct.unpack("<II100s", payload)
    assert (t, file_crc, uri.rstrip(b"\0")) == (123456, zlib.crc32(files.general), b"mftp://" + GENERAL_PATH.encode())
    check = x25crc(frame[1:10 + n])
    check.accumulate([COMPONENT_METADATA_CRC_EXTRA])
    assert struct.unpack_from("<H", frame, 10 + n)[0] == check.crc


def test_ftp_frame_is_addressed_to_the_requester() -> None:
    payload = ftp.request_payload(seq=7, opcode=ftp.OP_ACK, data=b"xyz")
    frame = ftp.encode(Encoder(1, 1), payload, 255, 190)
    msg = mavlink.MAVLink(None, 255, 190).decode(bytearray(frame))
    assert (msg.target_network, msg.target_system, msg.target_component) == (0, 255, 190)
    assert bytes(msg.payload) == payload
