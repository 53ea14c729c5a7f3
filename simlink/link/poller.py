"""Waiting for the plant link's socket: a datagram, a timeout or a signal, whichever comes first.

A signal wakes the wait at once through a wake-up socket pair (``signal.set_wakeup_fd(wakeup_fd)``). A short wait
(a pacing delay, an adaptive resend deadline under 2 ms) is a ``select`` (sub-millisecond resolution), a longer
one a ``poll`` (cheaper; rounds its timeout up to whole milliseconds). Faster than real time the caller may ask
for a bounded busy-poll first (``spin_s``), yielding the core to anything runnable: a reply usually comes within
tens of microseconds, well below the wake-up latency of a blocking wait.
"""

from __future__ import annotations

import os
import select
import socket
import time

#: Waits shorter than this take select (poll would round them up to whole milliseconds).
FINE_S = 0.002


class Poller:
    """Waits on the link's sockets (one, and the peer's own once ``watch`` added it) and a wake-up socket pair."""

    __slots__ = ("_fds", "_poll", "_wake_fd", "_wake_r", "_wake_w")

    def __init__(self, sock: socket.socket) -> None:
        self._wake_r, self._wake_w = socket.socketpair()
        self._wake_r.setblocking(False)
        self._wake_w.setblocking(False)
        self._wake_fd = self._wake_r.fileno()
        self._fds = [sock.fileno(), self._wake_fd]
        self._poll = select.poll()
        for fd in self._fds:
            self._poll.register(fd, select.POLLIN)

    def watch(self, sock: socket.socket) -> None:
        """Wait on ``sock`` too."""
        self._fds.insert(0, sock.fileno())
        self._poll.register(sock.fileno(), select.POLLIN)

    @property
    def wakeup_fd(self) -> int:
        """A non-blocking fd for ``signal.set_wakeup_fd``: a signal wakes the wait at once."""
        return self._wake_w.fileno()

    def close(self) -> None:
        """Release the wake-up socket pair (after the signal wake-up fd has been restored)."""
        self._wake_r.close()
        self._wake_w.close()

    def wait(self, now: float, wait_s: float, spin_s: float, fine: bool) -> bool:
        """Wait from wall time ``now`` up to ``wait_s`` seconds (busy-polling the first ``spin_s`` of them; ``fine``:
        to the microsecond whatever the length, a pacing wait). True: a socket is readable; False: the time
        is up, or a signal came (the wake-up socket drained: the caller checks why)."""
        events = None
        if spin_s > 0.0:
            end = now + min(spin_s, wait_s)
            poll = self._poll.poll
            monotonic = time.monotonic
            events = poll(0)
            while not events and monotonic() < end:
                os.sched_yield()
                events = poll(0)
            if not events:
                wait_s = now + wait_s - monotonic()
                if wait_s <= 0.0:
                    return False
        if not events:
            if fine or wait_s < FINE_S:
                ready = select.select(self._fds, [], [], wait_s)[0]
                if not ready:
                    return False
                if self._wake_fd not in ready:
                    return True
                self.drain()
                return False
            events = self._poll.poll(wait_s * 1e3)
            if not events:
                return False
        if (len(events) == 1 and events[0][0] != self._wake_fd) or all(fd != self._wake_fd for fd, _ in events):
            return True
        self.drain()  # the wake-up socket is ready
        return False

    def drain(self) -> None:
        """Empty the wake-up socket."""
        try:
            while self._wake_r.recv(4096):
                pass
        except OSError:
            pass
