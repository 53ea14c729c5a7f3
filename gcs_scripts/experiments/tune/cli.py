"""``sitl tune SPEC --out DIR``: the command line of tuning (registered by ``gcs_scripts.cli``)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from gcs_scripts.experiments.campaign import EXECUTORS


def _tune(args: argparse.Namespace) -> int:
    from gcs_scripts.experiments.campaign.executors import LocalPool, default_workers
    from gcs_scripts.experiments.tune.report import write_outputs
    from gcs_scripts.experiments.tune.spec import load_tune_spec
    from gcs_scripts.experiments.tune.study import run_study

    if args.scheduler and args.executor != "dask":
        print("sitl tune: --scheduler needs --executor dask", file=sys.stderr)
        return 2
    for name in ("trials", "workers"):
        value = getattr(args, name)
        if value is not None and value < 1:
            print(f"sitl tune: --{name} {value}: must be >= 1", file=sys.stderr)
            return 2
    spec = load_tune_spec(args.spec)
    out = Path(args.out)
    t0 = time.perf_counter()
    with LocalPool(args.workers or default_workers()) as pool:  # local: one pool for the trials and the hold-out
        study = run_study(spec, out, executor=args.executor, workers=args.workers, scheduler=args.scheduler,
                          trials=args.trials, progress=not args.quiet, pool=pool)
        tuned_s = time.perf_counter() - t0
        result = write_outputs(spec, study, out, executor=args.executor, workers=args.workers,
                               scheduler=args.scheduler, wall_s=tuned_s, pool=pool)
    if result["best"] is None:
        print(f"{spec.data.name}: no feasible trial in {len(study.trials)}; see {out / 'report.md'}")
        return 1
    failed = [text for text, ok in result["checks"] if not ok]
    print(f"{spec.data.name}: {len(study.trials)} trials in {tuned_s:.1f} s wall; best trial {result['best']} "
          f"(objective {result['value']:.4g}) -> {out / 'tuned.yaml'}; hold-out checks: "
          f"{len(result['checks']) - len(failed)} of {len(result['checks'])} met; see {out / 'report.md'}")
    return 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    tune = sub.add_parser("tune", help="tune a controller's gains over a distribution of worlds (Optuna)")
    tune.add_argument("spec", help="tune spec YAML (campaigns/tune_*.yaml; docs/campaigns.md)")
    tune.add_argument("--out", required=True, help="tune directory: study.journal (resumable), flights/, "
                      "tuned.yaml, report.md")
    tune.add_argument("--executor", choices=EXECUTORS, default="local",
                      help="local: a process pool on this machine (default); dask: a dask.distributed cluster")
    tune.add_argument("--scheduler", help="dask scheduler address (default: a LocalCluster of --workers processes)")
    tune.add_argument("--workers", type=int, help="worker processes (default: this machine's CPUs)")
    tune.add_argument("--trials", type=int, help="trials to finish in all (default: the spec's optimizer.trials)")
    tune.add_argument("--quiet", action="store_true", help="no line per trial")
    tune.set_defaults(func=_tune)
