"""Waiting for the plant link's socket: a datagram, a timeout or a signal, whichever comes first.

A signal wakes the wait at once through a wake-up socket pair (``signal.set_wakeup_fd(wakeup_fd)``). Every wait is
a ``select`` (microsecond resolution: a pacing delay or an adaptive resend deadline of a fraction of a
millisecond is kept, where ``poll`` / ``epoll`` would round it up to whole milliseconds). Faster than real time
the caller may ask for a bounded busy-poll first (``spin_s``), yielding the core to anything runnable: a reply
usually comes within tens of microseconds, well below the wake-up latency of a blocking wait.
"""

from __future__ import annotations

import os
import select
import socket
import time


class Poller:
    """Waits on the link's sockets (one, and the peer's own once ``watch`` added it) and a wake-up socket pair."""

    __slots__ = ("_fds", "_wake_fd", "_wake_r", "_wake_w")

    def __init__(self, sock: socket.socket) -> None:
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._wake_fd = self._wake_r.fileno()
        self._fds = [sock.fileno(), self._wake_fd]

    def watch(self, sock: socket.socket) -> None:
        """Wait on ``sock`` too."""
        self._fds.insert(0, sock.fileno())

    @property
    def wakeup_fd(self) -> int:
        """A non-blocking fd for ``signal.set_wakeup_fd``: a signal wakes the wait at once."""
        return self._wake_w.fileno()

    def close(self) -> None:
        """Release the wake-up socket pair (after the signal wake-up fd has been restored)."""
        self._wake_r.close()
        self._wake_w.close()

    def wait(self, now: float, wait_s: float, spin_s: float) -> bool:
        """Wait from wall time ``now`` up to ``wait_s`` (> 0) seconds, busy-polling the first ``spin_s`` of them.
        True: a socket is readable; False: the time is up, or a signal came (the wake-up socket drained: the
        caller checks why)."""
        fds, select_ = self._fds, select.select
        ready = None
        if spin_s > 0.0:
            end = now + min(spin_s, wait_s)
            monotonic = time.monotonic
            ready = select_(fds, (), (), 0.0)[0]
            while not ready and monotonic() < end:
                os.sched_yield()
                ready = select_(fds, (), (), 0.0)[0]
            if not ready:
                wait_s = now + wait_s - monotonic()
                if wait_s <= 0.0:
                    return False
        if not ready:
            ready = select_(fds, (), (), wait_s)[0]
            if not ready:
                return False
        if self._wake_fd not in ready:
            return True
        self.drain()
        return False

    def drain(self) -> None:
        """Empty the wake-up socket."""
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass
