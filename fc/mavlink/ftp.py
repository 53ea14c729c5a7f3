"""MAVLink FTP (the FTP microservice, https://mavlink.io/en/services/ftp.html) after PX4's
``src/modules/mavlink/mavlink_ftp.cpp``: one server per GCS link, read-only, over a served tree.

The tree (:class:`FtpTree`) is virtual at the top: in-memory files at fixed paths (the component metadata,
``/etc/extras/...`` as on PX4) and directories of the host mounted read-only under a name (the onboard logs at
``/log``, as PX4 SITL's root holds its ``log`` directory: its log files only, :class:`Mount`). A path is
root-relative whether or not it starts with ``/`` (PX4 prefixes its root to whatever the client sends); ``.`` and
``..`` are resolved lexically and a path that climbs above the root names nothing; inside a mount nothing that is
a symbolic link, that resolves outside the mount or that the mount does not show is listed or opened.

What the server answers (PX4's behaviour and error codes):

- every reply carries the request's ``seq_number + 1`` and ``req_opcode``; a request whose ``seq_number + 1``
  equals the last reply's is a resend (the reply was lost): the last reply goes out again, nothing is redone
  (kept, as PX4 keeps it, only when its data is at most 4 bytes; larger replies are reads, redone harmlessly);
- a ``size`` above 239 is NAK InvalidDataSize; an unknown opcode NAK UnknownCommand;
- ListDirectory: ``D<name>`` / ``F<name>\\t<size>`` entries from entry index ``offset`` (directories, then files,
  each by name; as many as fit); an offset at or past the last entry NAK EOF; no such directory NAK FileNotFound;
- OpenFileRO: one session per link (PX4); a second NAK NoSessionsAvailable; ACK with the file's size (fixed at
  the open, as PX4); no such file NAK FileNotFound; a directory NAK FailErrno EISDIR. The session's id is the one
  the opening request carries (PX4 answers 0 whatever was asked; QGC and MAVSDK ask 0 or take the answer's,
  MAVProxy routes replies by the id it asked, as ArduPilot keeps it);
- ReadFile (up to 239 bytes from ``offset``) and BurstReadFile: the open session's id, else NAK InvalidSession;
  an offset at or past the end NAK EOF. A burst streams ACKs of 239 bytes (sequence numbers counting on from the
  request's) from :meth:`FtpServer.pump`, paced on the wall clock, and ends with ``burst_complete`` after
  35 000 bytes (PX4's chunk; the client asks again from where it stopped) or with NAK EOF at the end of the file;
- CalcFileCRC32: ACK with the CRC (PX4's ``crc32part``: zlib's CRC-32 without its inversions) of the whole file;
- TerminateSession: the open session's id, else NAK InvalidSession; ResetSessions: ACK, every session closed;
- CreateFile, OpenFileWO, RemoveFile, Rename, TruncateFile, CreateDirectory, RemoveDirectory: NAK FileProtected
  (nothing here is meant to be written); WriteFile: NAK InvalidSession (no session is open for writing);
- a session idle for 10 s of wall time is closed (PX4), so a client that goes away leaks no file.

Where fc differs from PX4: PX4 also lists ``.`` / ``..`` as skip entries and answers an empty directory with an
ACK of no entries; fc lists neither and answers NAK EOF. PX4 accepts a BurstReadFile of session 0 with no file open
(and then fails on the read); fc NAKs it InvalidSession. PX4's session id is always 0; fc's is the one asked.
PX4 keeps a burst's last packet as the reply to resend, so a client whose next request number follows the burst
request's gets that packet back; fc keeps none (a repeated BurstReadFile just streams again).
"""

from __future__ import annotations

import errno
import fnmatch
import os
import stat
import struct
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any, NamedTuple

from fc.params import crc32_part
from mavlean import Encoder, get_layout

__all__ = [
    "MAX_DATA",
    "PAYLOAD_LEN",
    "FtpServer",
    "FtpTree",
    "Mount",
    "encode",
    "header",
    "request_payload",
]

PAYLOAD_LEN = 251  # FILE_TRANSFER_PROTOCOL.payload
HEADER = struct.Struct("<HBBBBBBI")  # seq_number, session, opcode, size, req_opcode, burst_complete, padding, offset
MAX_DATA = PAYLOAD_LEN - HEADER.size  # 239

# Opcodes.
OP_NONE = 0
OP_TERMINATE_SESSION = 1
OP_RESET_SESSIONS = 2
OP_LIST_DIRECTORY = 3
OP_OPEN_FILE_RO = 4
OP_READ_FILE = 5
OP_CREATE_FILE = 6
OP_WRITE_FILE = 7
OP_REMOVE_FILE = 8
OP_CREATE_DIRECTORY = 9
OP_REMOVE_DIRECTORY = 10
OP_OPEN_FILE_WO = 11
OP_TRUNCATE_FILE = 12
OP_RENAME = 13
OP_CALC_FILE_CRC32 = 14
OP_BURST_READ_FILE = 15
OP_ACK = 128
OP_NAK = 129
#: Requests that would change the tree: refused, nothing here is meant to be written.
WRITE_OPS = frozenset({OP_CREATE_FILE, OP_REMOVE_FILE, OP_CREATE_DIRECTORY, OP_REMOVE_DIRECTORY, OP_OPEN_FILE_WO,
                       OP_TRUNCATE_FILE, OP_RENAME})

# NAK error codes (the first data byte).
ERR_NONE = 0
ERR_FAIL = 1
ERR_FAIL_ERRNO = 2
ERR_INVALID_DATA_SIZE = 3
ERR_INVALID_SESSION = 4
ERR_NO_SESSIONS_AVAILABLE = 5
ERR_EOF = 6
ERR_UNKNOWN_COMMAND = 7
ERR_FILE_EXISTS = 8
ERR_FILE_PROTECTED = 9
ERR_FILE_NOT_FOUND = 10

#: PX4 keeps the last reply for a resend only when its data is this small.
RESEND_MAX_DATA = 4
#: PX4's burst chunk: after this many bytes a burst packet says burst_complete and the burst stops.
BURST_CHUNK_BYTES = 35_000
#: Burst packets per pacing step, and the wall time between steps.
BURST_PACKETS = 16
BURST_PERIOD_S = 0.001
#: A session with no request for this long (wall) is closed (PX4: 10 s).
SESSION_IDLE_S = 10.0

_CRC_CHUNK = 1 << 16


_FTP = get_layout("FILE_TRANSFER_PROTOCOL")
MSG_ID = _FTP.msg_id


def encode(encoder: Encoder, payload: bytes, target_system: int, target_component: int) -> bytes:
    """FILE_TRANSFER_PROTOCOL carrying ``payload`` (network 0, as PX4), addressed to the requester."""
    return encoder.encode_payload(MSG_ID, _FTP.pack_fields(0, target_system, target_component, payload))


def header(payload: bytes) -> tuple[int, int, int, int, int, int, int, int]:
    """The 12-byte header of an FTP payload (a short payload reads as zero-padded)."""
    return HEADER.unpack_from(bytes(payload[:HEADER.size]).ljust(HEADER.size, b"\0"))


def request_payload(*, seq: int, opcode: int, session: int = 0, offset: int = 0, data: bytes = b"",
                    size: int | None = None) -> bytes:
    """A 251-byte request payload (clients and tests); ``size`` defaults to ``len(data)``."""
    n = len(data) if size is None else size
    return (HEADER.pack(seq & 0xFFFF, session, opcode, n, 0, 0, 0, offset & 0xFFFFFFFF) + data).ljust(
        PAYLOAD_LEN, b"\0")[:PAYLOAD_LEN]


def _reply(seq: int, session: int, opcode: int, req_opcode: int, offset: int, data: bytes,
           burst_complete: bool = False) -> bytes:
    return (HEADER.pack(seq & 0xFFFF, session, opcode, len(data), req_opcode, int(burst_complete), 0, offset)
            + data).ljust(PAYLOAD_LEN, b"\0")


class _NakError(Exception):
    """A request answered with NAK ``code`` (and ``err`` as the errno byte of FailErrno)."""

    def __init__(self, code: int, err: int = 0) -> None:
        super().__init__(code)
        self.code = code
        self.err = err


# ---- the served tree -----------------------------------------------------------------------------------------
class Mount(NamedTuple):
    """A host directory served read-only: the files whose names match ``pattern`` (fnmatch), and its
    subdirectories if ``subdirs``."""

    path: Path
    pattern: str = "*"
    subdirs: bool = True

    def shows(self, name: str, is_dir: bool) -> bool:
        return self.subdirs if is_dir else fnmatch.fnmatchcase(name, self.pattern)


@dataclass(frozen=True)
class _Entry:
    """What a path names: a virtual directory (``children``), a virtual file (``data``) or a host path (of
    ``mount``)."""

    children: tuple[tuple[str, bool, int], ...] | None = None  # (name, is_dir, size)
    data: bytes | None = None
    host: Path | None = None
    mount: Mount | None = None


class FtpTree:
    """The served root: ``files`` (root-relative path -> its bytes, or a callable giving them on first use) and
    ``mounts`` (a top-level name -> a host directory served read-only: a :class:`Mount`, or a path for the whole
    directory)."""

    def __init__(self, *, files: Mapping[str, bytes | Callable[[], bytes]],
                 mounts: Mapping[str, Mount | Path] | None = None) -> None:
        self._files = {self.normalise(k): v for k, v in files.items()}
        self._mounts: dict[str, Mount] = {}
        for name, m in (mounts or {}).items():
            mount = m if isinstance(m, Mount) else Mount(Path(m))
            self._mounts[name] = mount._replace(path=Path(os.path.realpath(mount.path)))
        dirs: dict[str, set[str]] = {"": set(self._mounts)}
        for path in self._files:
            parts = path.split("/")
            for i in range(len(parts)):
                dirs.setdefault("/".join(parts[:i]), set()).add(parts[i])
        self._dirs = dirs

    @staticmethod
    def normalise(path: str) -> str | None:
        """Root-relative, ``.`` and ``..`` resolved; None if it climbs above the root."""
        parts: list[str] = []
        for part in path.split("/"):
            if part in ("", "."):
                continue
            if part == "..":
                if not parts:
                    return None
                parts.pop()
            else:
                parts.append(part)
        return "/".join(parts)

    def file_bytes(self, path: str) -> bytes:
        value = self._files[path]
        if callable(value):
            value = value()
            self._files[path] = value
        return value

    def lookup(self, raw: str) -> _Entry | None:
        path = self.normalise(raw)
        if path is None:
            return None
        if path in self._files:
            return _Entry(data=self.file_bytes(path))
        if path in self._dirs:
            children = []
            for name in sorted(self._dirs[path]):
                child = f"{path}/{name}" if path else name
                if child in self._files:
                    children.append((name, False, len(self.file_bytes(child))))
                else:
                    children.append((name, True, 0))
            return _Entry(children=tuple(children))
        top, _, rest = path.partition("/")
        mount = self._mounts.get(top)
        if mount is None:
            return None
        root = mount.path
        parts = rest.split("/") if rest else []
        # Nothing that is a link, that resolves outside the mount or that the mount does not show is served.
        probe = root
        for i, part in enumerate(parts):
            probe = probe / part
            if probe.is_symlink():
                return None
            last = i == len(parts) - 1
            if not (last and not probe.is_dir()) and not mount.subdirs:
                return None
            if last and not mount.shows(part, probe.is_dir()):
                return None
        real = Path(os.path.realpath(probe))
        if real != root and root not in real.parents:
            return None
        return _Entry(host=real, mount=mount)


def _host_listing(directory: Path, mount: Mount) -> tuple[tuple[str, bool, int], ...]:
    dirs: list[tuple[str, bool, int]] = []
    files: list[tuple[str, bool, int]] = []
    with os.scandir(directory) as it:
        for de in it:
            if de.is_symlink():
                continue
            try:
                st = de.stat(follow_symlinks=False)
            except OSError:
                continue
            if stat.S_ISDIR(st.st_mode):
                if mount.shows(de.name, True):
                    dirs.append((de.name, True, 0))
            elif stat.S_ISREG(st.st_mode) and mount.shows(de.name, False):
                files.append((de.name, False, st.st_size))
    return tuple(sorted(dirs) + sorted(files))


# ---- one link's server -------------------------------------------------------------------------------------
def _open_regular(path: Path) -> tuple[int, int]:
    """(descriptor, size) of a regular file, opened read-only without following a link or blocking on a FIFO."""
    fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_CLOEXEC | os.O_NONBLOCK)
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _NakError(ERR_FAIL_ERRNO, errno.EISDIR) if stat.S_ISDIR(st.st_mode) else _NakError(ERR_FILE_NOT_FOUND)
    except BaseException:
        os.close(fd)
        raise
    return fd, st.st_size


class _Session:
    """The open file of session ``sid``: in-memory bytes or a host file descriptor, its size fixed at the open."""

    def __init__(self, entry: _Entry, sid: int) -> None:
        self.sid = sid
        self.data = entry.data
        self.fd = -1
        if entry.host is not None:
            self.fd, self.size = _open_regular(entry.host)
        else:
            assert self.data is not None
            self.size = len(self.data)

    def read(self, offset: int) -> bytes:
        if self.data is not None:
            return self.data[offset:offset + MAX_DATA]
        return os.pread(self.fd, min(MAX_DATA, self.size - offset), offset)

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1


@dataclass
class _Burst:
    sid: int
    seq: int
    offset: int
    sent: int
    peer: Any


class FtpServer:
    """The FTP server of one link over ``tree``. :meth:`handle` answers a request payload with the reply payloads
    to send its sender; :meth:`pump` returns the burst packets now due (and closes an idle session)."""

    def __init__(self, tree: FtpTree) -> None:
        self.tree = tree
        self.session: _Session | None = None
        self._last_reply: bytes | None = None
        self._burst: _Burst | None = None
        self._next_burst = 0.0
        self._seen_requests = -1
        self._idle_deadline = 0.0
        self.requests = 0
        self.naks = 0
        self.resends = 0

    @property
    def active(self) -> bool:
        """A burst is streaming or a session is open (:meth:`pump` has work)."""
        return self._burst is not None or self.session is not None

    def close(self) -> None:
        """Close every session and stop a burst (ResetSessions, idle, shutdown)."""
        if self.session is not None:
            self.session.close()
            self.session = None
        self._burst = None

    # ---- requests ----------------------------------------------------------------------------------------
    def handle(self, payload: bytes, peer: Any = None) -> list[bytes]:
        """The replies to one request payload (a started burst's packets come from :meth:`pump`, to ``peer``)."""
        self.requests += 1
        seq, session, opcode, size, _, _, _, offset = header(payload)
        data = bytes(payload[HEADER.size:HEADER.size + min(size, MAX_DATA)])
        last = self._last_reply
        if size <= MAX_DATA and last is not None and (seq + 1) & 0xFFFF == header(last)[0]:
            self.resends += 1
            return [last]
        try:
            if size > MAX_DATA:
                raise _NakError(ERR_INVALID_DATA_SIZE)
            out_session, out_data = self._work(opcode, session, offset, data, seq, peer)
        except _NakError as refused:
            self.naks += 1
            err = bytes([refused.code]) + (bytes([refused.err & 0xFF]) if refused.code == ERR_FAIL_ERRNO else b"")
            reply = _reply(seq + 1, session, OP_NAK, opcode, offset, err)
        else:
            if opcode == OP_BURST_READ_FILE:  # the packets follow from pump()
                self._last_reply = None
                return []
            reply = _reply(seq + 1, out_session, OP_ACK, opcode, offset, out_data)
        self._last_reply = reply if reply[4] <= RESEND_MAX_DATA else None
        return [reply]

    def _work(self, opcode: int, session: int, offset: int, data: bytes, seq: int,
              peer: Any) -> tuple[int, bytes]:
        """(session, data) of the ACK, or raises :class:`_NakError`."""
        if opcode == OP_NONE:
            return session, b""
        if opcode == OP_TERMINATE_SESSION:
            if self.session is None or session != self.session.sid:
                raise _NakError(ERR_INVALID_SESSION)
            self.close()
            return session, b""
        if opcode == OP_RESET_SESSIONS:
            self.close()
            return session, b""
        if opcode == OP_LIST_DIRECTORY:
            return session, self._list(_path(data), offset)
        if opcode == OP_OPEN_FILE_RO:
            if self.session is not None:
                raise _NakError(ERR_NO_SESSIONS_AVAILABLE)
            entry = self._file(_path(data))
            try:
                self.session = _Session(entry, session)
            except OSError as exc:
                raise _NakError(*_os_error(exc)) from None
            return session, struct.pack("<I", self.session.size & 0xFFFFFFFF)
        if opcode in (OP_READ_FILE, OP_BURST_READ_FILE):
            s = self.session
            if s is None or session != s.sid:
                raise _NakError(ERR_INVALID_SESSION)
            if offset >= s.size:
                raise _NakError(ERR_EOF)
            if opcode == OP_BURST_READ_FILE:
                self._burst = _Burst(session, seq + 1, offset, 0, peer)
                self._next_burst = 0.0
                return session, b""
            try:
                return session, s.read(offset)
            except OSError as exc:
                raise _NakError(*_os_error(exc)) from None
        if opcode == OP_CALC_FILE_CRC32:
            return session, struct.pack("<I", self._crc(self._file(_path(data))))
        if opcode in WRITE_OPS:
            raise _NakError(ERR_FILE_PROTECTED)
        if opcode == OP_WRITE_FILE:
            raise _NakError(ERR_INVALID_SESSION)
        raise _NakError(ERR_UNKNOWN_COMMAND)

    def _file(self, path: str | None) -> _Entry:
        entry = None if path is None else self.tree.lookup(path)
        if entry is None or (entry.host is not None and not entry.host.exists()):
            raise _NakError(ERR_FILE_NOT_FOUND)
        if entry.children is not None:
            raise _NakError(ERR_FAIL_ERRNO, errno.EISDIR)
        return entry

    def _list(self, path: str | None, offset: int) -> bytes:
        entry = None if path is None else self.tree.lookup(path)
        if entry is None:
            raise _NakError(ERR_FILE_NOT_FOUND)
        if entry.children is not None:
            children = entry.children
        elif entry.host is not None and entry.mount is not None and entry.host.is_dir():
            try:
                children = _host_listing(entry.host, entry.mount)
            except OSError:
                raise _NakError(ERR_FILE_NOT_FOUND) from None
        else:
            raise _NakError(ERR_FILE_NOT_FOUND)
        if offset >= len(children):
            raise _NakError(ERR_EOF)
        out = bytearray()
        for name, is_dir, size in children[offset:]:
            text = (b"D" + name.encode("utf-8", "surrogateescape") if is_dir
                    else b"F" + name.encode("utf-8", "surrogateescape") + b"\t%d" % size)
            if len(out) + len(text) + 1 > MAX_DATA:
                break
            out += text + b"\0"
        return bytes(out)

    @staticmethod
    def _crc(entry: _Entry) -> int:
        if entry.data is not None:
            return crc32_part(entry.data)
        crc = 0
        assert entry.host is not None
        try:
            fd, _ = _open_regular(entry.host)
        except OSError as exc:
            raise _NakError(*_os_error(exc)) from None
        try:
            while chunk := os.read(fd, _CRC_CHUNK):
                crc = crc32_part(chunk, crc)
        except OSError as exc:
            raise _NakError(*_os_error(exc)) from None
        finally:
            os.close(fd)
        return crc

    # ---- pacing ------------------------------------------------------------------------------------------
    def pump(self, now: float) -> tuple[list[bytes], Any, float]:
        """(burst packets due now, the peer they go to, seconds until the next call is useful)."""
        if self.requests != self._seen_requests:  # activity: the idle clock restarts
            self._seen_requests = self.requests
            self._idle_deadline = now + SESSION_IDLE_S
        if self.session is not None and self._burst is None and now >= self._idle_deadline:
            self.close()
        burst = self._burst
        if burst is None:
            wait = self._idle_deadline - now if self.session is not None else float("inf")
            return [], None, wait
        if now < self._next_burst:
            return [], burst.peer, self._next_burst - now
        s = self.session
        sid = burst.sid
        out: list[bytes] = []
        for _ in range(BURST_PACKETS):
            if s is None or burst.offset >= s.size:
                out.append(_reply(burst.seq, sid, OP_NAK, OP_BURST_READ_FILE, burst.offset, bytes([ERR_EOF])))
                self._burst = None
                break
            try:
                chunk = s.read(burst.offset)
            except OSError as exc:
                code, err = _os_error(exc)
                out.append(_reply(burst.seq, sid, OP_NAK, OP_BURST_READ_FILE, burst.offset, bytes([code, err])))
                self._burst = None
                break
            burst.sent += len(chunk)
            complete = burst.sent > BURST_CHUNK_BYTES or not chunk
            out.append(_reply(burst.seq, sid, OP_ACK, OP_BURST_READ_FILE, burst.offset, chunk, complete))
            burst.seq = (burst.seq + 1) & 0xFFFF
            burst.offset += len(chunk)
            if complete:
                self._burst = None
                break
        self._last_reply = None  # a burst packet answers no request a client would repeat
        self._next_burst = now + BURST_PERIOD_S
        return out, burst.peer, BURST_PERIOD_S if self._burst is not None else SESSION_IDLE_S


def _path(data: bytes) -> str | None:
    """The request's path: its data up to the first NUL, UTF-8 (None if it is not)."""
    try:
        return data.split(b"\0", 1)[0].decode("utf-8")
    except UnicodeDecodeError:
        return None


def _os_error(exc: OSError) -> tuple[int, int]:
    if exc.errno in (errno.ENOENT, errno.ELOOP, errno.ENOTDIR):
        return ERR_FILE_NOT_FOUND, 0
    return ERR_FAIL_ERRNO, (exc.errno or 0) & 0xFF
