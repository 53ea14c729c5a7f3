"""Real-time factor of the in-process runner (simulated seconds per wall second) at the default rates.

    python bench/bench_inprocess.py [--repeat N] [--case NAME]

Prints the factor for each case with PD+ESO, with and without trace recording, and where the time goes
(plant stepping, controller, trajectory) from a profile of one run. One vehicle, one core.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

from gcs_scripts.cases import PAPER_CASES, load_cases
from gcs_scripts.inprocess import run_case


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--case", choices=PAPER_CASES, default=None)
    args = parser.parse_args()
    book = load_cases()
    run_case(book, "step", controller="pd_eso", record=False)  # JIT warm-up (cached on disk after the first ever run)
    names = [args.case] if args.case else list(PAPER_CASES)
    print(f"{'case':<14} {'record':<7} {'sim s':>6} {'wall ms (median)':>17} {'real-time factor':>17}")
    for name in names:
        duration = book.cases[name].duration_s
        for record in (False, True):
            walls = []
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                run_case(book, name, controller="pd_eso", record=record)
                walls.append(time.perf_counter() - t0)
            wall = statistics.median(walls)
            print(f"{name:<14} {record!s:<7} {duration:>6.1f} {wall * 1e3:>17.1f} {duration / wall:>16.0f}x")
    profile = cProfile.Profile()
    profile.runcall(run_case, book, names[0], controller="pd_eso", record=False)
    print(f"\nwhere the time goes ({names[0]}, PD+ESO, no recording; profiled, so slower than above):")
    pstats.Stats(profile).sort_stats("tottime").print_stats(10)


if __name__ == "__main__":
    main()
