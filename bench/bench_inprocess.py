"""Real-time factor of the in-process runner (simulated seconds per wall second) at the default rates.

    python bench/bench_inprocess.py [--repeat N] [--case NAME] [--world NAME ...] [--cpu]

Prints the factor for each case (PD alone, softer attitude gains: see CONTROLLER), with and without trace
recording, in the ideal world (the baseline, measured in the same run) and in each ``--world`` (default:
``realistic``, every model on: sensor noise and delay, motor lag, Dryden wind, rotor drag, mismatch, compute
delay), each also as the rotor-level vehicle (``NAME+rotors``: ``world.rotors`` on, fc allocating), with the
ratio to the baseline and the rotors' cost against the same world's virtual inputs; then where the time goes from
a profile of one run (the flight itself is one compiled call, ``gcs_scripts.experiments.campaign.batch``: what
the profile shows beside it is the run's preparation, configurations, world, schedule, setpoints, noise and wind
blocks). One vehicle, one core. Each time is the best of ``--repeat`` runs, the worlds interleaved per case, so a
busy machine slows the baseline and the world alike.
"""

from __future__ import annotations

import argparse
import cProfile
import pstats
import statistics
import time

from gcs_scripts.experiments.cases import PAPER_CASES, load_cases
from gcs_scripts.experiments.inprocess import run_case
from simlink.world.config import load_world, world_names

# The realistic world's motors are too slow for the paper's attitude gains (wn = 100 rad/s) and its noise too
# much for the paper's observer: PD alone with softer attitude gains keeps every case flying, so the bench times
# flights and not divergences (a diverging state costs more per tick, e.g. unwrapping a runaway yaw). The same
# controller flies every world, the ideal baseline included.
CONTROLLER = "pd"
SOFT_ATTITUDE = {"attitude": {"kp": [900.0, 900.0, 5.0], "kd": [42.0, 42.0, 5.0]}}
ROTORS = {"allocation": {"rotor_count": 4}}  # fc allocates to the rotor-level vehicle (CA_ROTOR_COUNT)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--repeat", type=int, default=5)
    parser.add_argument("--case", choices=(*PAPER_CASES, "rotor_loe"), default=None)  # rotor_loe: a quiet hover
    parser.add_argument("--world", action="append", choices=world_names(), default=None)
    parser.add_argument("--cpu", action="store_true", help="time this process's CPU time, not the wall clock "
                        "(a shared machine's load then changes little)")
    args = parser.parse_args()
    clock = time.process_time if args.cpu else time.perf_counter
    book = load_cases()
    named = ["ideal", *(args.world or ["realistic"])]
    worlds = [w + suffix for w in named for suffix in ("", "+rotors")]
    configs = {w: load_world(w) for w in named}
    configs |= {w + "+rotors": load_world(w, overrides={"rotors": {"enabled": True}}) for w in named}
    fc = {w: SOFT_ATTITUDE if not w.endswith("+rotors") else {**SOFT_ATTITUDE, **ROTORS} for w in worlds}
    for w in worlds:  # JIT warm-up (cached on disk after the first ever run)
        run_case(book, "step", controller=CONTROLLER, record=False, world=configs[w], fc_overrides=fc[w])
    names = [args.case] if args.case else list(PAPER_CASES)
    print(f"{'world':<17} {'case':<14} {'record':<7} {'sim s':>6} {'wall ms (best)':>17} {'real-time factor':>17}"
          f" {'vs ideal':>9}")
    totals: dict[tuple[str, bool], list[float]] = {}
    for name in names:
        duration = book.cases[name].duration_s
        for record in (False, True):
            base = None
            for w in worlds:
                walls = []
                for _ in range(args.repeat):
                    t0 = clock()
                    run_case(book, name, controller=CONTROLLER, record=record, world=configs[w],
                             fc_overrides=fc[w])
                    walls.append(clock() - t0)
                wall = min(walls)  # the least disturbed run: on a shared machine the median carries the others' load
                factor = duration / wall
                base = factor if w == "ideal" else base
                totals.setdefault((w, record), []).append(factor)
                print(f"{w:<17} {name:<14} {record!s:<7} {duration:>6.1f} {wall * 1e3:>17.1f} {factor:>16.0f}x"
                      f" {factor / base:>8.2f}x")
    print()
    for (w, record), factors in totals.items():
        print(f"median over cases: {w:<17} record={record!s:<5} {statistics.median(factors):5.0f}x real time")
    for w in named:
        for record in (False, True):
            ratio = statistics.median(r / v for r, v in zip(totals[(w + "+rotors", record)], totals[(w, record)],
                                                            strict=True))
            print(f"rotors vs virtual inputs: {w:<10} record={record!s:<5} throughput x{ratio:.3f} "
                  f"(cost {100.0 * (1.0 / ratio - 1.0):+.1f} %)")
    profile = cProfile.Profile()
    profile.runcall(run_case, book, names[0], controller=CONTROLLER, record=False, world=configs[worlds[-1]],
                    fc_overrides=fc[worlds[-1]])
    print(f"\nwhere the time goes ({names[0]}, {CONTROLLER}, {worlds[-1]}, no recording; profiled, so slower than "
          "above):")
    pstats.Stats(profile).sort_stats("tottime").print_stats(10)


if __name__ == "__main__":
    main()
