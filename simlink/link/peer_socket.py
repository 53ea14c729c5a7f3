"""The peer's own socket: fc's datagrams received without building their sender's address.

``recvfrom_into`` formats the sender's address into a new tuple for every datagram (~3,500 instructions, a tenth
of simlink's exchange), only for the loop to compare it with the peer's. Once the peer is known, a second UDP
socket is bound to the plant link's address and connected to the peer: Linux delivers a datagram to the socket
whose bound and connected addresses match it best, so the peer's datagrams queue on this one (read with
``recv_into``: the sender is the peer by construction) and everyone else's on the bound socket as before (read
with ``recvfrom_into``, counted and answered as ever). Both sockets share the address with ``SO_REUSEADDR``,
which Linux requires of each. The serve loop sends each state on the connected socket too (``send``: no address
to parse, the same source address); a port-unreachable ICMP that came back is reported to it, on a read as
``ConnectionRefusedError``, which means nothing (the peer's reply did not come, as with a loss) and is not
counted, or on a send, which then sent nothing: the loop sends that state from the bound socket (``sendto``),
which goes out regardless.

Where the second bind is refused (an OS without Linux's sharing rule), ``sock`` stays an unconnected socket pair
end that never receives: every datagram is then read from the bound socket with its address, as without this.
"""

from __future__ import annotations

import socket
from collections.abc import Callable
from typing import Any


class PeerSocket:
    """The socket :attr:`sock` on which the peer's datagrams queue (``connect``) beside the bound one."""

    __slots__ = ("_bound", "_idle", "_record", "_tried", "backlog", "sock")

    def __init__(self, bound: socket.socket, *, record: Any) -> None:
        """``record``: the link's record (``simlink.link.hotpath.LINK``), whose ``recv_errors`` counts the bound
        socket's failed reads."""
        self._bound = bound
        self._record = record
        self._tried = False
        #: Datagrams (datagram, sender) ``connect`` found queued on :attr:`sock`, for the caller to take.
        self.backlog: list[tuple[bytes, Any]] = []
        # Until connect (or where the OS refuses the shared bind): a socket nothing writes to.
        self.sock, self._idle = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
        self.sock.setblocking(False)

    def connect(self, addr: Any) -> None:
        """Queue the datagrams from ``addr`` on :attr:`sock` from now on (the first call makes the connected
        socket; where the OS refuses it nothing changes, then or later). What was still queued on it (the
        previous peer's, or the new one's sent before the switch) goes to :attr:`backlog` with its senders."""
        left = self.backlog
        if self._idle is None:  # connected: move it to the new peer, then take what it queued meanwhile
            self.sock.connect(addr)
            while True:
                try:
                    left.append(self.sock.recvfrom(65536))
                except ConnectionRefusedError:
                    continue  # a reported ICMP: nothing was queued by it
                except OSError:
                    return
        if self._tried:
            return
        self._tried = True
        peer = socket.socket(self._bound.family, socket.SOCK_DGRAM)
        try:
            self._bound.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            peer.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            peer.bind(self._bound.getsockname())
            peer.connect(addr)
        except OSError:
            peer.close()
            return
        peer.setblocking(False)
        self.sock.close()
        self._idle.close()
        self.sock, self._idle = peer, None

    @property
    def connected(self) -> bool:
        """:attr:`sock` is connected to the peer (the OS took the shared bind): it can send to the peer."""
        return self._idle is None

    def read_bound(self, rx: memoryview) -> tuple[int, Any] | None:
        """A datagram of the bound socket (anyone's; the peer's before :attr:`sock` was connected) into ``rx``:
        (length, sender), or None if none is queued."""
        try:
            return self._bound.recvfrom_into(rx)
        except (BlockingIOError, InterruptedError):
            return None
        except OSError:
            self._record["recv_errors"] += 1
            return None

    def close(self) -> None:
        """Release the socket(s)."""
        self.sock.close()
        if self._idle is not None:
            self._idle.close()

    def drain(self, rx: memoryview, handle: Callable[[int, Any, bool], bool], pending_send: bool) -> bool:
        """Every datagram queued on the bound socket into ``rx``, each to ``handle(nbytes, sender, pending_send)``
        (the other senders', as if in the peer's queue); returns the last ``pending_send``."""
        while (got := self.read_bound(rx)) is not None:
            pending_send = handle(*got, pending_send)
        return pending_send
