"""``sitl``: the project's command line. Subcommands:

- ``sitl paper --in-process --out results/``: the paper's five cases, PD and PD+ESO, metrics/report/figures.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from gcs_scripts.cases import PAPER_CASES
from sitl_common.config import ConfigError


def _paper(args: argparse.Namespace) -> int:
    from gcs_scripts.paper import run_paper
    from gcs_scripts.report import evaluate

    if not args.in_process:
        print("sitl paper: only --in-process is available in this version", file=sys.stderr)
        return 2
    metrics = run_paper(Path(args.out), cases=tuple(args.case or PAPER_CASES), fc_config=args.fc_config,
                        sim_config=args.sim_config, cases_file=args.cases)
    rows = evaluate(metrics)
    met = sum(r["passed"] for r in rows)
    print(f"{met} of {len(rows)} targets met; see {Path(args.out) / 'report.md'}")
    return 0


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="sitl", description="Quadrotor PD+ESO SITL stack")
    sub = parser.add_subparsers(dest="command", required=True)
    paper = sub.add_parser("paper", help="fly the paper's five cases (PD and PD+ESO) and report")
    paper.add_argument("--in-process", action="store_true", help="couple controller and plant in one process")
    paper.add_argument("--out", default="results", help="output directory (default: results/)")
    paper.add_argument("--case", action="append", choices=PAPER_CASES,
                       help="fly only this case (repeatable)")
    paper.add_argument("--fc-config", help="flight-controller YAML over fc/defaults.yaml")
    paper.add_argument("--sim-config", help="plant YAML over simlink/defaults.yaml")
    paper.add_argument("--cases", help="cases YAML over gcs_scripts/cases.yaml")
    paper.set_defaults(func=_paper)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as exc:
        print(f"sitl: configuration error:\n{exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
