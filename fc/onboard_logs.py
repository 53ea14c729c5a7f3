"""fc's onboard logs: the directory that holds fc's ``--log`` file and the ``*.mcap`` files in it.

One entry per log file (one per flight's log: ``sitl up --log-dir D`` puts ``fc.mcap`` and ``sim.mcap`` in
``D/vehicleN``, ``sitl mission`` and ``sitl paper`` one directory per flight). The file fc is writing now is
listed with its current size (what its log writer has flushed to the disk); its bytes up to that size do not
change, as an MCAP writer only appends. The listing is what the log-download protocol
(``fc.mavlink.log_download``) numbers and serves; a MAVLink FTP server may serve the same directory read-only.

Erasing (LOG_ERASE, PX4 erases every log) removes the entries of the directory except fc's own file and any file
another process may still be writing: an unfinished one (no MCAP summary and footer) that changed in the last
:data:`WRITING_QUIET_S` seconds (simlink's ``sim.mcap`` beside fc's in ``sitl up``'s layout).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from stat import S_ISREG

from sitl_common.mcaplog import is_complete

#: The file name pattern of a log file.
LOG_GLOB = "*.mcap"
#: An unfinished file that changed within this long (wall seconds) is taken to be still written.
WRITING_QUIET_S = 60.0
#: The most entries a listing holds (LOG_ENTRY's id and num_logs are uint16).
MAX_ENTRIES = 0xFFFF
_U32 = 0xFFFFFFFF


@dataclass(frozen=True)
class LogFile:
    """One onboard log: its path, its size in bytes at the listing, its modification time (UTC, whole seconds
    since 1970) and whether it is the file fc is writing."""

    path: Path
    size: int
    time_utc_s: int
    active: bool

    @property
    def size_u32(self) -> int:
        """The size as LOG_ENTRY carries it (uint32, clamped)."""
        return min(self.size, _U32)


def log_directory(log_path: Path | None) -> Path | None:
    """The onboard log directory: the one holding fc's ``--log`` file (None: fc logs nothing)."""
    return None if log_path is None else Path(log_path).resolve().parent


def list_logs(directory: Path | None, *, active: Path | None = None) -> list[LogFile]:
    """The log files of ``directory`` (none if it is None or missing), oldest first (modification time, then
    name: the file being written is the last), the newest :data:`MAX_ENTRIES`. ``active``: fc's own file, listed
    (size 0) even before its writer has created it."""
    if directory is None:
        return []
    root = Path(directory).resolve()
    active_path = None if active is None else Path(active).resolve()
    found: list[LogFile] = []
    try:
        paths = sorted(root.glob(LOG_GLOB))
    except OSError:
        return []
    for path in paths:
        try:
            st = path.lstat()
        except OSError:  # removed between the listing and the stat
            continue
        if not S_ISREG(st.st_mode):  # regular files only: no directory, nothing behind a link
            continue
        found.append(LogFile(path, int(st.st_size), int(st.st_mtime), path == active_path))
    if active_path is not None and active_path.parent == root and not any(f.active for f in found):
        found.append(LogFile(active_path, 0, 0, True))  # its writer has not created it yet
    found.sort(key=lambda f: (f.active, f.time_utc_s, f.path.name))
    return found[-MAX_ENTRIES:]


def erasable(entry: LogFile, *, now_s: float) -> bool:
    """Whether LOG_ERASE removes ``entry``: not fc's own file, and finished (``is_complete``) or unchanged for
    :data:`WRITING_QUIET_S`."""
    if entry.active:
        return False
    return is_complete(entry.path) or now_s - entry.time_utc_s >= WRITING_QUIET_S


def erase_logs(directory: Path | None, *, active: Path | None = None,
               clock: Callable[[], float] = time.time) -> tuple[list[Path], list[Path]]:
    """Remove the erasable log files of ``directory``; return (removed, kept)."""
    removed: list[Path] = []
    kept: list[Path] = []
    now_s = clock()
    for entry in list_logs(directory, active=active):
        if erasable(entry, now_s=now_s):
            try:
                entry.path.unlink()
            except OSError:
                kept.append(entry.path)
                continue
            removed.append(entry.path)
        else:
            kept.append(entry.path)
    return removed, kept
