"""What the GPS receiver costs the plant process's exchange path.

    python bench/bench_gps.py [--exchanges 20000] [--runs 5]

Drives the plant process's exchange (``simlink.app.LinkServer.exchange``: one world exchange, the state
datagram's encoding and, when due, the GPS divider's HIL_GPS fix; no sockets, no logs) for ``--exchanges``
exchanges of a hovering vehicle, in the ideal world (the baseline, measured in the same invocation) and in the
ideal world with a 10 Hz receiver (``world.gps.enabled``), alternating, ``--runs`` times each. Prints the median
wall time per exchange of both and their ratio (with GPS / without); and, since one fix in 50 exchanges is
within the run-to-run noise of the whole path, one fix timed alone (``GpsLink.frame``: the sample, pymap3d's
ENU -> geodetic, the HIL_GPS encoding) and its share of an exchange at 10 Hz (the fix / 50 over the baseline).
"""

from __future__ import annotations

import argparse
import socket
import statistics
import time

from simlink.app import LinkServer
from simlink.config import load_config, load_scenario


def per_exchange_us(*, gps: bool, n: int) -> tuple[float, int, float]:
    """Wall us per exchange over ``n`` exchanges, the fixes taken, and (with GPS) us per fix timed alone."""
    config = load_config()
    world = {"gps": {"enabled": True, "horizontal_sigma_m": 0.5}} if gps else {}
    scenario = load_scenario(overrides={"world": world, "initial_position_m": [0.0, 0.0, 2.0]})
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    try:
        server = LinkServer(config=config, scenario=scenario, sock=sock, quiet=True)
        hover = config.vehicle.gravity_mps2 / config.vehicle.input_bounds[0]
        controls = (hover, 0.0, 0.0, 0.0)
        period = server.period_us
        for k in range(200):  # warm-up (compiled kernels loaded, first fixes)
            server.exchange(k * period, controls, True)
        t0 = time.perf_counter()
        for k in range(200, 200 + n):
            server.exchange(k * period, controls, True)
        wall = time.perf_counter() - t0
        fixes = server.gps.model.fixes if server.gps is not None else 0
        fix_us = 0.0
        if server.gps is not None:
            state = server.sim.state
            t1 = time.perf_counter()
            for k in range(2000):
                server.gps.frame(k * 100_000, k * 100_000, state)
            fix_us = (time.perf_counter() - t1) / 2000 * 1e6
    finally:
        sock.close()
    return wall / n * 1e6, fixes, fix_us


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--exchanges", type=int, default=20000)
    parser.add_argument("--runs", type=int, default=5)
    args = parser.parse_args()
    base, with_gps, fix = [], [], []
    fixes = 0
    for _ in range(args.runs):
        base.append(per_exchange_us(gps=False, n=args.exchanges)[0])
        us, fixes, fix_us = per_exchange_us(gps=True, n=args.exchanges)
        with_gps.append(us)
        fix.append(fix_us)
    b, g, f = statistics.median(base), statistics.median(with_gps), statistics.median(fix)
    print(f"exchange path without GPS: {b:.2f} us per exchange (median of {args.runs})")
    print(f"exchange path with a 10 Hz GPS: {g:.2f} us per exchange ({fixes} fixes in {args.exchanges + 200} "
          "exchanges)")
    print(f"ratio with / without GPS: {g / b:.3f}")
    print(f"one fix alone: {f:.1f} us; at 10 Hz (one per 50 exchanges) {f / 50:.2f} us per exchange: "
          f"ratio {(b + f / 50) / b:.3f} of the baseline")


if __name__ == "__main__":
    main()
