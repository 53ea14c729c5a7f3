"""An impairing UDP relay for the plant link: fc -> relay -> simlink and back, dropping, duplicating and reordering
datagrams in each direction with a seeded generator (numpy). Used by tests and by ``bench/bench_stack.py``.

fc is started with ``--sim 127.0.0.1:<relay.port>``; the relay forwards what it gets there to simlink from a
second socket (so simlink sees one peer) and what simlink answers back to the last fc address it heard.
Reordering holds a datagram back and sends it after the next one of the same direction.
"""

from __future__ import annotations

import select
import socket
import threading
from dataclasses import dataclass, field

import numpy as np


@dataclass
class Impairment:
    """Probabilities per datagram, each direction."""

    drop: float = 0.05
    duplicate: float = 0.02
    reorder: float = 0.02


@dataclass
class _Direction:
    rng: np.random.Generator
    held: tuple[bytes, tuple[str, int]] | None = None
    counts: dict[str, int] = field(default_factory=lambda: {"in": 0, "dropped": 0, "duplicated": 0, "reordered": 0})


class ImpairingRelay:
    """Runs in a daemon thread until :meth:`close`."""

    def __init__(self, sim_addr: tuple[str, int], *, seed: int, impairment: Impairment | None = None) -> None:
        self.imp = impairment or Impairment()
        self.sim_addr = sim_addr
        self.fc_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.fc_side.bind(("127.0.0.1", 0))
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", 0))
        self.port = self.fc_side.getsockname()[1]
        seeds = np.random.SeedSequence(seed).spawn(2)
        self.up = _Direction(np.random.default_rng(seeds[0]))  # fc -> simlink
        self.down = _Direction(np.random.default_rng(seeds[1]))  # simlink -> fc
        self.fc_addr: tuple[str, int] | None = None
        self._stop_r, self._stop_w = socket.socketpair()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _forward(self, d: _Direction, out: socket.socket, data: bytes, dest: tuple[str, int]) -> None:
        d.counts["in"] += 1
        r = d.rng.random(3)
        if r[0] < self.imp.drop:
            d.counts["dropped"] += 1
            return
        copies = 2 if r[1] < self.imp.duplicate else 1
        d.counts["duplicated"] += copies - 1
        if d.held is None and r[2] < self.imp.reorder:
            d.counts["reordered"] += 1
            d.held = (data, dest)  # goes out after the next datagram of this direction
            return
        for _ in range(copies):
            out.sendto(data, dest)
        if d.held is not None:
            held, d.held = d.held, None
            out.sendto(*held)

    def _run(self) -> None:
        socks = [self.fc_side, self.sim_side, self._stop_r]
        while True:
            ready = select.select(socks, [], [], 1.0)[0]
            if self._stop_r in ready:
                return
            for sock in ready:
                try:
                    data, addr = sock.recvfrom(65536)
                except OSError:
                    continue
                try:
                    if sock is self.fc_side:
                        self.fc_addr = addr
                        self._forward(self.up, self.sim_side, data, self.sim_addr)
                    elif self.fc_addr is not None:
                        self._forward(self.down, self.fc_side, data, self.fc_addr)
                except OSError:
                    pass

    def close(self) -> None:
        self._stop_w.send(b"x")
        self._thread.join(5)
        for s in (self.fc_side, self.sim_side, self._stop_r, self._stop_w):
            s.close()


def main() -> None:
    """``python tests/sitl/relay.py SIM_PORT SEED [DROP DUP REORDER]``: run a relay in its own process (the bench
    does, so the relay does not share the GCS's interpreter); prints its port, stops on SIGTERM or end of input."""
    import sys

    sim_port, seed = int(sys.argv[1]), int(sys.argv[2])
    probs = [float(x) for x in sys.argv[3:6]] or [0.05, 0.02, 0.02]
    relay = ImpairingRelay(("127.0.0.1", sim_port), seed=seed, impairment=Impairment(*probs))
    print(relay.port, flush=True)
    sys.stdin.read()  # until the parent closes our input
    relay.close()
    print(" ".join(f"{name}_{k}={v}" for name, d in (("up", relay.up), ("down", relay.down))
                   for k, v in d.counts.items()), flush=True)


if __name__ == "__main__":
    main()
