"""``sitl``: the project's command line.

- ``sitl paper [--in-process] --out results/``: the paper's five cases, PD and PD+ESO: metrics, report, figures.
  Without ``--in-process`` every case is flown through the SITL stack (simlink + fc processes, MAVLink/UDP,
  lockstep at ``--speed``), with the in-process reference beside it.
- ``sitl up [--instances N] [--speed S] [--free-ports] [--foxglove [PORT]]``: start simlink + fc, print the ports,
  stop on Ctrl-C; ``--foxglove`` serves them live to Foxglove.
- ``sitl log --url udpin:0.0.0.0:14550 --out gcs.mcap``: record every MAVLink message received.
- ``sitl report DIR... --out results/``: logs of flights -> the same metrics, report and figures.
- ``sitl mission FILE --out DIR``: fly a QGC .plan or WPL 110 mission through the stack; path vs planned legs,
  tracking error per leg (``gcs_scripts.station.mission``).
- ``sitl campaign run SPEC.yaml --out DIR`` / ``report DIR`` / ``replay DIR RUN_ID``: many flights from a spec
  (``gcs_scripts/campaign``).
- ``sitl tune SPEC.yaml --out DIR``: gains that hold over a distribution of worlds (Optuna over campaigns):
  tuned.yaml, report.md (``gcs_scripts/experiments/tune``).
- ``sitl analyze [--config F] [--world W] [--controller C] [--case N]``: per channel, the paper's circle
  criterion and the loop linearised at hover with the world's lags and delays (poles, margins, noise gain).
"""

from __future__ import annotations

import argparse
import gc
import os
import sys
from pathlib import Path

from gcs_scripts import PAPER_CASES
from sitl_common.startup import mark

NO_PIN_HELP = ("leave CPU placement to the kernel (default: each vehicle's simlink + fc share one CPU, the log "
               "writers and the ground station use the others; docs/sitl.md)")


WORLD_HELP = ("the world: a name from simlink/worlds (ideal, mocap, rtk, realistic) or a world YAML "
              "(sensors, actuators, wind, mismatch, delays; docs/world.md)")


def _paper(args: argparse.Namespace) -> int:
    zygote = None
    if not args.in_process:  # started before the run's imports: it warms up meanwhile
        from gcs_scripts.station.zygote import Zygote, enabled

        zygote = Zygote().start() if enabled() else None
    try:
        from gcs_scripts.experiments.paper import run_paper
        from gcs_scripts.experiments.report import evaluate

        metrics = run_paper(Path(args.out), mode="in-process" if args.in_process else "sitl",
                            cases=tuple(args.case or PAPER_CASES), fc_config=args.fc_config,
                            sim_config=args.sim_config, cases_file=args.cases, speed=args.speed,
                            pin=not args.no_pin, world=args.world,
                            controllers=tuple(args.controller) if args.controller else None, jobs=args.jobs,
                            zygote=zygote)
    finally:
        if zygote is not None:
            zygote.close()
    rows = evaluate(metrics)
    met = sum(r["passed"] for r in rows)
    print(f"{met} of {len(rows)} checks passed; see {Path(args.out) / 'report.md'}")
    return 0


FOXGLOVE_PORT = 8765  # Foxglove's default WebSocket port (gcs_scripts.station.foxglove_live.DEFAULT_PORT)


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a whole number >= 1") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"{value} is not a whole number >= 1")
    return value


def _port(text: str) -> int:
    try:
        port = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a port number (0..65535)") from None
    if not 0 <= port <= 65535:
        raise argparse.ArgumentTypeError(f"{port} is not a port number (0..65535)")
    return port


def _up(args: argparse.Namespace) -> int:
    from gcs_scripts.station.launch import sitl_up

    if args.world is not None:
        from simlink.world.config import load_world

        load_world(args.world)  # refused here, naming key and range, before anything starts

    key = None
    if args.signing_key:
        from fc.mavlink.signing import SigningKeyError, key_from_file

        key = Path(args.signing_key)
        try:
            key_from_file(key)  # refused here, before anything starts, with fc's message (never the key)
        except SigningKeyError as exc:
            print(f"sitl up: {exc}", file=sys.stderr)
            return 2
    if args.fc_config is not None:
        from fc.config import load_config as load_fc_config

        load_fc_config(args.fc_config)  # refused here, naming key and range, before anything starts
    home = None
    if args.home is not None:
        from fc.geo import GeoError, parse_home

        try:
            home = parse_home(args.home)  # refused here, before anything starts
        except GeoError as exc:
            print(f"sitl up: --home: {exc}", file=sys.stderr)
            return 2
    return sitl_up(instances=args.instances, speed=args.speed, log_dir=Path(args.log_dir) if args.log_dir else None,
                   pin=not args.no_pin, signing_key=key, world=args.world, free_ports=args.free_ports,
                   foxglove_port=args.foxglove, home=home,
                   fc_config=Path(args.fc_config) if args.fc_config else None)


def _log(args: argparse.Namespace) -> int:
    from gcs_scripts.station.record import record_until_signalled

    return record_until_signalled(args.url, Path(args.out), duration_s=args.duration)


def _report(args: argparse.Namespace) -> int:
    from gcs_scripts.experiments.paper import report_from_logs

    dirs = [Path(d) for d in args.logs]
    report_from_logs(dirs, Path(args.out), cases_file=args.cases, sim_config=args.sim_config)
    print(f"wrote {Path(args.out) / 'metrics.json'} and {Path(args.out) / 'report.md'}")
    return 0


def _mission(args: argparse.Namespace) -> int:
    from gcs_scripts.station.mission import main as mission_main

    params = {}
    for text in args.param or []:
        name, sep, value = text.partition("=")
        try:
            params[name.strip()] = float(value)
        except ValueError:
            sep = ""
        if not sep or not name.strip():
            print(f"sitl mission: --param {text!r}: expected NAME=NUMBER", file=sys.stderr)
            return 2
    return mission_main(args.file, args.out, speed=args.speed, params=params)


def _analyze(args: argparse.Namespace) -> int:
    import json

    from gcs_scripts.experiments.analyze import format_table, load_world, run_analyze, to_json

    try:
        runs = run_analyze(config_file=args.config, world=args.world, controller=args.controller,
                           cases=tuple(args.case or ()), cases_file=args.cases, e_max=args.e_max)
        world = load_world(args.world)
    except (KeyError, ValueError) as exc:
        print(f"sitl analyze: {exc.args[0] if exc.args else exc}", file=sys.stderr)
        return 2
    document = {}
    unstable = 0
    for case, ctrl, results in runs:
        print(format_table(results, title=f"## {case} / {ctrl} in world {world.name!r}"))
        print()
        unstable += sum(not r.stable for r in results)
        document.setdefault(case, {})[ctrl] = to_json(results, world)
    if args.json:
        Path(args.json).write_text(json.dumps(document, indent=2) + "\n", encoding="utf-8")
    print(f"{unstable} unstable channel loop(s)")
    return 0


def main(argv: list[str] | None = None) -> int:
    mark("cli:main")
    # The processes this starts (fc, simlink, their log writers) and the modules it imports from here on cache
    # their bytecode, as under dev.py: with PYTHONDONTWRITEBYTECODE each of them compiles every module from source
    # at every start (0.1-0.3 s of CPU a process on this project's 2-core machine).
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    sys.dont_write_bytecode = False
    parser = argparse.ArgumentParser(prog="sitl", description="Quadrotor PD+ESO SITL stack")
    sub = parser.add_subparsers(dest="command", required=True)
    paper = sub.add_parser("paper", help="fly the paper's five cases (PD and PD+ESO) and report")
    paper.add_argument("--in-process", action="store_true", help="couple controller and plant in one process")
    paper.add_argument("--out", default="results", help="output directory (default: results/)")
    paper.add_argument("--case", action="append", choices=PAPER_CASES, help="fly only this case (repeatable)")
    paper.add_argument("--speed", default="max", help="SITL speed factor: max (default), 0, or a number")
    paper.add_argument("--fc-config", help="flight-controller YAML over fc/defaults.yaml")
    paper.add_argument("--sim-config", help="plant YAML over simlink/defaults.yaml")
    paper.add_argument("--cases", help="cases YAML over gcs_scripts/experiments/cases.yaml")
    paper.add_argument("--world", default="ideal", help=WORLD_HELP + " (default: ideal, the paper's world; "
                       "any other flies PD lag-tuned, PD+ESO and PD+ESO robust: each the same configuration in "
                       "every world)")
    paper.add_argument("--no-pin", action="store_true", help=NO_PIN_HELP)
    paper.add_argument("--controller", action="append", metavar="NAME|FILE",
                       help="fly this controller (repeatable): a name of the case book or an fc YAML such as sitl "
                            "tune's tuned.yaml (default: PD and PD+ESO in the ideal world; PD lag-tuned, PD+ESO and "
                            "PD+ESO robust in any other)")
    paper.add_argument("--jobs", type=_positive_int, default=None,
                       help="SITL flights at once (default: one per CPU; each flight's pair on its own CPU)")
    paper.set_defaults(func=_paper)
    up = sub.add_parser("up", help="start simlink + fc (ground plane, landed at the origin)")
    up.add_argument("--instances", type=int, default=1)
    up.add_argument("--speed", default="1", help="1 = real time (default), max = as fast as possible")
    up.add_argument("--log-dir", help="write sim.mcap and fc.mcap per vehicle here")
    up.add_argument("--world", default=None, help=WORLD_HELP + " (default: ideal)")
    up.add_argument("--fc-config", metavar="FILE", help="every fc's configuration (sitl-fc --config), e.g. a "
                    "controller as flown (a campaign's controllers/*.yaml) or sitl tune's tuned.yaml")
    up.add_argument("--no-pin", action="store_true", help=NO_PIN_HELP)
    up.add_argument("--signing-key", metavar="FILE",
                    help="MAVLink 2 signing with the key in FILE (64 hexadecimal characters), passed to every fc")
    up.add_argument("--free-ports", action="store_true",
                    help="bind free ports instead of PX4's (printed) and send only to peers that talk first "
                         "(beside a running stack, or in tests)")
    up.add_argument("--home", metavar="LAT,LON,ALT", default=None,
                    help="every vehicle's geodetic home (deg, deg, m AMSL): fc's frame origin and simlink's GPS "
                         "and Foxglove LocationFix (default PX4 SITL's 47.397742,8.545594,488; a negative "
                         "latitude needs --home=LAT,LON,ALT)")
    up.add_argument("--foxglove", type=_port, nargs="?", const=FOXGLOVE_PORT, default=None, metavar="PORT",
                    help="serve every vehicle live on a Foxglove WebSocket, ws://127.0.0.1:PORT "
                         f"(default {FOXGLOVE_PORT}; 0 = a free port, printed)")
    up.set_defaults(func=_up)
    log = sub.add_parser("log", help="record every MAVLink message received to MCAP")
    log.add_argument("--url", default="udpin:0.0.0.0:14550")
    log.add_argument("--out", default="gcs.mcap")
    log.add_argument("--duration", type=float, default=None, help="stop after this many wall seconds")
    log.set_defaults(func=_log)
    report = sub.add_parser("report", help="flight log directories -> metrics.json, report.md, figures")
    report.add_argument("logs", nargs="+", help="directories with sim.mcap, fc.mcap and run.json")
    report.add_argument("--out", default="results")
    report.add_argument("--cases")
    report.add_argument("--sim-config")
    report.set_defaults(func=_report)
    mission = sub.add_parser("mission", help="fly a mission file (QGC .plan or WPL 110) and report")
    mission.add_argument("file", help="the mission: a QGroundControl .plan or a QGC WPL 110 waypoint file")
    mission.add_argument("--out", default="results/mission", help="report and logs (default: results/mission)")
    mission.add_argument("--speed", default="max", help="SITL speed factor: max (default) or a number")
    mission.add_argument("--param", action="append", metavar="NAME=VALUE",
                         help="set a vehicle parameter before the upload (e.g. RTL_RETURN_ALT=5; repeatable)")
    mission.set_defaults(func=_mission)
    analyze = sub.add_parser("analyze", help="circle criterion, poles, margins and noise gain per channel")
    analyze.add_argument("--config", help="flight-controller YAML over fc/defaults.yaml")
    analyze.add_argument("--world", default="ideal", help=WORLD_HELP + " (default: ideal)")
    analyze.add_argument("--controller", help="a named controller of the case book (default: all)")
    analyze.add_argument("--case", action="append", help="a case whose gains to use (repeatable; default: one "
                         "case per gain set)")
    analyze.add_argument("--cases", help="cases YAML over gcs_scripts/experiments/cases.yaml")
    analyze.add_argument("--e-max", type=float, default=1.0, help="error range (m, rad) the circle criterion's "
                         "sector covers (default 1)")
    analyze.add_argument("--json", help="also write the results as JSON here")
    analyze.set_defaults(func=_analyze)
    from gcs_scripts.experiments.campaign.cli import add_parser as add_campaign

    add_campaign(sub)
    from gcs_scripts.experiments.tune.cli import add_parser as add_tune

    add_tune(sub)
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except Exception as exc:
        # sitl_common.config.ConfigError, without importing the configuration machinery (pydantic) for the
        # commands that load no configuration: an error of a module never imported cannot have been raised.
        config = sys.modules.get("sitl_common.config")
        if config is None or not isinstance(exc, config.ConfigError):
            raise
        print(f"sitl: configuration error:\n{exc}", file=sys.stderr)
        return 2
    finally:
        # What is left lives until the exit: out of the cyclic GC's reach, the interpreter's final collections do
        # not walk numba's and matplotlib's objects (0.3-1.5 s of exit on a loaded 2-core machine).
        gc.freeze()
        mark("cli:done")


if __name__ == "__main__":
    sys.exit(main())
