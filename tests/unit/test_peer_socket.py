"""simlink.link.peer_socket: once connected, the peer's datagrams queue on the peer's socket and everyone else's
on the bound one (with their senders); a switch moves the socket to the new peer and hands back, with their
senders, what it still held; the poller wakes for either socket."""

from __future__ import annotations

import socket
import time

import numpy as np
import pytest

from simlink.link.hotpath import LINK
from simlink.link.peer_socket import PeerSocket
from simlink.link.poller import Poller


def _udp() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    return s


@pytest.fixture
def link():
    bound = _udp()
    bound.setblocking(False)
    fc, other = _udp(), _udp()
    record = np.zeros(1, dtype=LINK)[0]
    peer = PeerSocket(bound, record=record)
    yield bound, fc, other, peer, record
    peer.close()
    for s in (bound, fc, other):
        s.close()


def _settle(sock: socket.socket, poller: Poller | None = None) -> None:
    """Wait (bounded) until ``sock`` has a datagram queued: loopback delivery is immediate, this only guards it."""
    p = poller or Poller(sock)
    try:
        assert p.wait(time.monotonic(), 2.0, 0.0)
    finally:
        if poller is None:
            p.close()


def test_the_peers_datagrams_queue_on_its_socket_and_a_strangers_on_the_bound_one(link) -> None:
    bound, fc, other, peer, record = link
    here = bound.getsockname()
    peer.connect(fc.getsockname())
    assert peer.backlog == [] and peer.sock.getpeername() == fc.getsockname()
    fc.sendto(b"reply 1", here)
    other.sendto(b"stranger", here)
    fc.sendto(b"reply 2", here)
    buf = bytearray(64)
    _settle(peer.sock)
    got = [bytes(buf[:peer.sock.recv_into(buf)]) for _ in range(2)]
    assert got == [b"reply 1", b"reply 2"]
    rx = memoryview(bytearray(64))
    n, sender = peer.read_bound(rx)
    assert (bytes(rx[:n]), sender) == (b"stranger", other.getsockname())
    assert peer.read_bound(rx) is None and record["recv_errors"] == 0
    bound.sendto(b"state", fc.getsockname())  # states leave from the bound address, the one fc sends to
    assert fc.recvfrom(64) == (b"state", here)


def test_a_switch_moves_the_socket_and_hands_back_what_it_held_with_its_senders(link) -> None:
    bound, fc, other, peer, _ = link
    here = bound.getsockname()
    peer.connect(fc.getsockname())
    fc.sendto(b"old peer", here)
    _settle(peer.sock)
    peer.connect(other.getsockname())  # the restart case: fc came back from another port
    assert peer.backlog == [(b"old peer", fc.getsockname())]
    other.sendto(b"new peer", here)
    fc.sendto(b"old again", here)
    _settle(peer.sock)
    assert peer.sock.recv(64) == b"new peer"
    rx = memoryview(bytearray(64))
    _settle(bound)
    n, sender = peer.read_bound(rx)
    assert (bytes(rx[:n]), sender) == (b"old again", fc.getsockname())


def test_a_port_unreachable_is_reported_on_the_peers_socket_not_the_bound_one(link) -> None:
    bound, fc, _, peer, record = link
    gone = fc.getsockname()
    peer.connect(gone)
    fc.close()
    bound.sendto(b"state", gone)  # the ICMP comes back for the peer's address
    _settle(peer.sock)
    with pytest.raises(ConnectionRefusedError):  # what _serve takes as a lost reply, uncounted
        peer.sock.recv(64)
    with pytest.raises(BlockingIOError):
        peer.sock.recv(64)
    assert peer.read_bound(memoryview(bytearray(64))) is None and record["recv_errors"] == 0


def test_the_poller_wakes_for_either_socket_and_both_at_once(link) -> None:
    bound, fc, other, peer, _ = link
    here = bound.getsockname()
    peer.connect(fc.getsockname())
    poller = Poller(bound)
    poller.watch(peer.sock)
    try:
        for _ in range(2):
            assert not poller.wait(time.monotonic(), 0.001, 0.0)
            other.sendto(b"a", here)
            fc.sendto(b"b", here)
            assert poller.wait(time.monotonic(), 2.0, 0.0)  # two sockets ready: still a datagram
            assert peer.sock.recv(8) == b"b" and bound.recv(8) == b"a"
    finally:
        poller.close()


def test_drain_hands_every_queued_strangers_datagram_with_its_sender_and_threads_the_flag(link) -> None:
    bound, fc, other, peer, _record = link
    here = bound.getsockname()
    peer.connect(fc.getsockname())
    for k in range(3):
        other.sendto(f"stranger {k}".encode(), here)
    fc.sendto(b"reply", here)  # on the peer's socket: not the drain's
    _settle(bound)
    deadline = time.monotonic() + 2.0  # loopback delivers at once; this only bounds the wait for all three
    seen: list[tuple[bytes, object, bool]] = []
    rx = memoryview(bytearray(64))

    def handle(nbytes: int, sender: object, pending: bool) -> bool:
        seen.append((bytes(rx[:nbytes]), sender, pending))
        return not pending

    pending = True
    while len(seen) < 3 and time.monotonic() < deadline:
        pending = peer.drain(rx, handle, pending)
    assert [s[0] for s in seen] == [b"stranger 0", b"stranger 1", b"stranger 2"]
    assert all(s[1] == other.getsockname() for s in seen)
    assert [s[2] for s in seen] == [True, False, True] and pending is False
    assert peer.drain(rx, handle, pending) is False and len(seen) == 3  # nothing left: the flag comes back as given
    buf = bytearray(64)
    assert bytes(buf[:peer.sock.recv_into(buf)]) == b"reply"
