"""``sitl campaign run | report | replay``: the command line of campaigns (registered by ``gcs_scripts.cli``)."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs_scripts.experiments.campaign import EXECUTORS, THROUGH


def _run(args: argparse.Namespace) -> int:
    from gcs_scripts.experiments.campaign.executors import run_campaign
    from gcs_scripts.experiments.campaign.spec import load_spec

    if args.scheduler and args.executor != "dask":
        print("sitl campaign run: --scheduler needs --executor dask", file=sys.stderr)
        return 2
    if args.workers is not None and args.workers < 1:
        print(f"sitl campaign run: --workers {args.workers}: must be >= 1", file=sys.stderr)
        return 2
    spec = load_spec(args.spec, cases=args.cases)
    summary = run_campaign(spec, Path(args.out), executor=args.executor, workers=args.workers,
                           scheduler=args.scheduler, through=args.through, chunk=args.chunk or spec.chunk,
                           progress=not args.no_progress)
    counts = ", ".join(f"{v} {k}" for k, v in summary.counts.items())
    print(f"{spec.name}: {summary.flown} runs flown ({counts}) in {summary.wall_s:.1f} s wall, "
          f"{summary.runs_per_s:.2f} runs/s; {summary.skipped} already done of {summary.total}; "
          f"{Path(args.out) / 'results.parquet'}")
    return 0


def _report(args: argparse.Namespace) -> int:
    from gcs_scripts.experiments.campaign.report import write_report

    out = Path(args.out) if args.out else Path(args.dir)
    heatmap = tuple(args.heatmap.split(",")) if args.heatmap else None
    path = write_report(Path(args.dir), out, heatmap=heatmap, metric=args.metric)
    print(f"wrote {path}")
    return 0


def _replay(args: argparse.Namespace) -> int:
    from gcs_scripts.experiments.campaign.replay import replay

    result = replay(Path(args.dir), args.run_id, Path(args.out), through=args.through)
    for line in result.lines:
        print(line)
    return 0 if result.agrees else 1


def add_parser(sub: argparse._SubParsersAction) -> None:
    campaign = sub.add_parser("campaign", help="many flights from a YAML spec: run, report, replay")
    verbs = campaign.add_subparsers(dest="verb", required=True)
    run = verbs.add_parser("run", help="fly every run of SPEC.yaml that DIR does not hold yet")
    run.add_argument("spec", help="campaign spec YAML (campaigns/*.yaml)")
    run.add_argument("--out", required=True, help="campaign directory: results.parquet, parts/, campaign.json")
    run.add_argument("--executor", choices=EXECUTORS, default="local",
                     help="local: a process pool on this machine (default); dask: a dask.distributed cluster")
    run.add_argument("--scheduler", help="dask scheduler address, e.g. tcp://10.0.0.5:8786 (default: a "
                     "LocalCluster of --workers processes)")
    run.add_argument("--workers", type=int, help="worker processes (default: this machine's CPUs)")
    run.add_argument("--through", choices=THROUGH, default="inprocess",
                     help="inprocess (default) or sitl: every run through the real simlink + fc processes")
    run.add_argument("--chunk", type=int, help="runs per task (default: the spec's chunk, else automatic)")
    run.add_argument("--cases", help="cases YAML over gcs_scripts/experiments/cases.yaml (default: the spec's cases:)")
    run.add_argument("--no-progress", action="store_true", help="no progress bar")
    run.set_defaults(func=_run)
    report = verbs.add_parser("report", help="DIR's results -> report.md and PNG figures")
    report.add_argument("dir")
    report.add_argument("--out", help="where report.md and the figures go (default: DIR)")
    report.add_argument("--heatmap", help="two dimension keys, comma-separated (default: the first two)")
    report.add_argument("--metric", help="the metric of the heat maps and worst runs (default: the case's)")
    report.set_defaults(func=_report)
    replay = verbs.add_parser("replay", help="fly one run of DIR again with its trace, figures (and SITL logs)")
    replay.add_argument("dir")
    replay.add_argument("run_id")
    replay.add_argument("--out", required=True)
    replay.add_argument("--through", choices=THROUGH, default="inprocess")
    replay.set_defaults(func=_replay)
