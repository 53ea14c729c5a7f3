"""The log writer's parent side without its child, for tests that compare what two loops hand to their logs."""

from __future__ import annotations

import io
from pathlib import Path
from typing import Any

from sitl_common.logwriter import AsyncMcapLog


class PipeLog(AsyncMcapLog):
    """``AsyncMcapLog``'s own packing and flushing, its pipe a BytesIO (no writer child is started)."""

    def __init__(self, path: str | Path = "pipe.mcap", *, cpus: set[int] | None = None,
                 meta: dict[str, Any] | None = None) -> None:
        self.path = Path(path)
        self._buf = bytearray()
        self._structs = {}
        self._next = 0
        self._live_flush_s = 0.0
        self._next_flush_s = 0.0
        self.closed = False
        self.messages = 0
        self._pipe = io.BytesIO()  # type: ignore[assignment]

    def close(self, timeout_s: float = 30.0) -> None:
        self.flush()
        self.closed = True

    def flushed(self) -> bytes:
        """What the pipe has carried so far."""
        return self._pipe.getvalue()  # type: ignore[attr-defined]

    def bytes(self) -> bytes:
        """What the pipe has carried and what waits in the buffer: every record handed to the log, in order."""
        return self.flushed() + bytes(self._buf)
