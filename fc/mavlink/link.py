"""UDP transport: address parsing and a bound, non-blocking socket with its destinations. IPv4, loopback or LAN."""

from __future__ import annotations

import socket

Address = tuple[str, int]

#: The largest datagram read; longer ones are truncated by the kernel and then fail to parse (counted).
RECV_BYTES = 8192
#: Peers a GCS link remembers besides its default remote (first come, first kept).
MAX_PEERS = 16


def resolve(host: str, port: int) -> Address:
    """``(host, port)`` with ``host`` resolved to a dotted IPv4 address (so it compares equal to recvfrom's)."""
    return (socket.gethostbyname(host), port)


def parse_hostport(text: str, *, default_host: str = "127.0.0.1") -> Address:
    """``HOST:PORT`` or ``PORT`` -> (host, port); raises ``ValueError``."""
    host, sep, port_text = text.rpartition(":")
    if not sep:
        host, port_text = default_host, text
    try:
        port = int(port_text)
    except ValueError:
        raise ValueError(f"{text!r}: port must be an integer") from None
    if not 0 <= port <= 65535:
        raise ValueError(f"{text!r}: port must be in 0..65535")
    return (host or default_host, port)


def udp_url(addr: Address) -> str:
    return f"udp://{addr[0]}:{addr[1]}"


def open_udp(bind: Address) -> socket.socket:
    """A non-blocking IPv4 UDP socket bound to ``bind`` (port 0: ephemeral); raises ``OSError``."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind(bind)
        sock.setblocking(False)
    except OSError:
        sock.close()
        raise
    return sock


class UdpLink:
    """A bound socket and where to send: the default remote (if its port is not 0) and every peer that has sent
    a valid frame. ``send`` never raises (errors are counted). ``silent``: the link has failed (an injected
    MAVLink-signal failure, ``fc.failure_injection``): nothing is sent, and its reader drops what arrives."""

    __slots__ = ("dests", "local", "name", "peers", "remote", "send_errors", "silent", "sock")

    def __init__(self, name: str, bind: Address, remote: Address | None) -> None:
        self.name = name
        self.sock = open_udp(bind)
        self.local: Address = self.sock.getsockname()
        self.remote = remote if remote is not None and remote[1] != 0 else None
        self.peers: set[Address] = set()
        self.dests: tuple[Address, ...] = (self.remote,) if self.remote else ()
        self.send_errors = 0
        self.silent = False

    def add_peer(self, addr: Address) -> None:
        if addr in self.peers or addr == self.remote or len(self.peers) >= MAX_PEERS:
            return
        self.peers.add(addr)
        self.dests = (*self.dests, addr)

    def send(self, data: bytes) -> None:
        if self.silent:
            return
        sendto = self.sock.sendto
        for dest in self.dests:
            try:
                sendto(data, dest)
            except OSError:
                self.send_errors += 1

    def sendto(self, data: bytes, dest: Address) -> None:
        if self.silent:
            return
        try:
            self.sock.sendto(data, dest)
        except OSError:
            self.send_errors += 1

    def describe(self) -> str:
        local = udp_url(self.local)
        return f"{local}->{self.remote[0]}:{self.remote[1]}" if self.remote else f"{local}->(peers only)"

    def close(self) -> None:
        self.sock.close()
