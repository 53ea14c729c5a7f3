"""A MAVLink FTP client over a pymavlink test station (``test_fc_process.Gcs`` or ``stack_helpers.Station``),
written from the spec's payload layout (https://mavlink.io/en/services/ftp.html), not from fc's server: list a
directory, download a file by burst reads (asking again after ``burst_complete``, filling gaps with ReadFile),
CalcFileCRC32, terminate and reset."""

from __future__ import annotations

import struct
from typing import Any, NamedTuple

HEADER = struct.Struct("<HBBBBBBI")
MAX_DATA = 239
TERMINATE, RESET, LIST, OPEN_RO, READ, CALC_CRC32, BURST = 1, 2, 3, 4, 5, 14, 15
ACK, NAK = 128, 129
ERR_EOF = 6
ERR_FILE_NOT_FOUND = 10


class Reply(NamedTuple):
    seq: int
    session: int
    opcode: int
    req_opcode: int
    burst_complete: int
    offset: int
    data: bytes


def parse(msg: Any) -> Reply:
    raw = bytes(msg.payload)
    seq, session, opcode, size, req, complete, _, offset = HEADER.unpack_from(raw)
    return Reply(seq, session, opcode, req, complete, offset, raw[12:12 + size])


class FtpClient:
    """Requests to system 1, component 1 from ``station`` (sequence numbers counting up from ``seq``)."""

    def __init__(self, station: Any, seq: int = 0, timeout_s: float = 30.0) -> None:
        self.station = station
        self.seq = seq
        self.timeout_s = timeout_s
        self.sent = 0  # requests sent
        self.naks = 0  # NAKs among the replies to them (not counting a burst's packets)

    def send(self, opcode: int, *, data: bytes = b"", offset: int = 0, session: int = 0,
             size: int | None = None, seq: int | None = None) -> int:
        """Send one request; its sequence number."""
        if seq is None:
            self.seq = (self.seq + 1) & 0xFFFF
            seq = self.seq
        n = len(data) if size is None else size
        payload = (HEADER.pack(seq, session, opcode, n, 0, 0, 0, offset) + data).ljust(251, b"\0")[:251]
        st = self.station
        st.send(st.mav.file_transfer_protocol_encode(0, 1, 1, list(payload)))
        self.sent += 1
        return seq

    def reply(self, seq: int) -> Reply:
        """The reply to request ``seq`` (sequence number seq + 1)."""
        want = (seq + 1) & 0xFFFF
        msg = self.station.expect_type("FILE_TRANSFER_PROTOCOL", lambda m: parse(m).seq == want,
                                       timeout=self.timeout_s)
        assert (msg.target_system, msg.target_component) == (self.station.mav.srcSystem,
                                                            self.station.mav.srcComponent)
        r = parse(msg)
        self.naks += r.opcode == NAK
        return r

    def request(self, opcode: int, **kw: Any) -> Reply:
        r = self.reply(self.send(opcode, **kw))
        assert r.req_opcode == opcode
        return r

    def list(self, path: str) -> list[str]:
        entries: list[str] = []
        while True:
            r = self.request(LIST, data=path.encode(), offset=len(entries))
            if r.opcode == NAK:
                assert r.data[:1] == bytes([ERR_EOF]), f"list {path}: NAK {list(r.data)}"
                return entries
            entries += [e.decode() for e in r.data.split(b"\0") if e]

    def download(self, path: str) -> bytes:
        """The file's bytes (its size at the open) by burst reads; the session is terminated after."""
        r = self.request(OPEN_RO, data=path.encode())
        assert r.opcode == ACK, f"open {path}: NAK {list(r.data)}"
        size = struct.unpack("<I", r.data[:4])[0]
        got = bytearray()
        while len(got) < size:
            seq = self.send(BURST, offset=len(got))
            want = (seq + 1) & 0xFFFF
            while True:
                msg = self.station.expect_type(
                    "FILE_TRANSFER_PROTOCOL",
                    lambda m, w=want: parse(m).req_opcode == BURST and parse(m).seq == w,
                    timeout=self.timeout_s)
                p = parse(msg)
                want = (want + 1) & 0xFFFF
                if p.opcode == NAK:
                    assert p.data[:1] == bytes([ERR_EOF]), f"burst: NAK {list(p.data)}"
                    break
                if p.offset != len(got):  # a lost packet: read the gap, then burst on from there
                    break
                got += p.data
                if p.burst_complete:
                    break
            self.seq = want  # the next request's number follows the burst's packets
            while len(got) < size and p.offset > len(got):
                gap = self.request(READ, offset=len(got))
                assert gap.opcode == ACK
                got += gap.data
        assert self.request(TERMINATE).opcode == ACK
        return bytes(got[:size])

    def crc32(self, path: str) -> int:
        r = self.request(CALC_CRC32, data=path.encode())
        assert r.opcode == ACK, f"crc {path}: NAK {list(r.data)}"
        return int(struct.unpack("<I", r.data)[0])
