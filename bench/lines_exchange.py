"""Lines of per-exchange logic (issue 19): the code every lockstep exchange runs through, per process, counted at
the tree issue 19 was filed against and at a revision of today's layout.

    python bench/lines_exchange.py [--rev HEAD] [--base 4e94e2d] [--markdown]

A line counts if it holds code: blank lines, comment-only lines and docstrings do not. A unit is a whole file or
named functions / methods (``Class.method``) of one. ``BEFORE`` lists what issue 19 named at its filing (fc's
Python path and its compiled twin with the ``_fx_*`` bridge, simlink's Python path and its compiled twin, the two
in-process closed loops, the shared wire code); ``NOW`` lists where each of those jobs lives in today's layout.
Each row is one job, so a file that moved or split is compared with what it replaced.
"""

from __future__ import annotations

import argparse
import ast
import io
import subprocess
import sys
import tokenize
from collections.abc import Iterable, Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BASE = "4e94e2d"  # main when issue 19 was filed (2026-12-17 12:53 UTC)

Unit = tuple[str, tuple[str, ...] | None]  # (path, names or None for the whole file)

BEFORE: dict[str, list[Unit]] = {
    "fc: the shell's plant loop, the bridge, the periodic work": [
        ("fc/app.py", ("FlightController.run", "FlightController._plant_loop", "FlightController._read_plant",
                       "FlightController._on_plant_received", "FlightController._fx_events",
                       "FlightController._core_read_at", "FlightController._fx_leave", "FlightController._fx_sync",
                       "FlightController._fx_intake", "FlightController._fx_sync_clock",
                       "FlightController._fx_sync_store", "FlightController._fx_key",
                       "FlightController._fx_eligible", "FlightController._fx_load",
                       "FlightController._fx_load_slots", "FlightController._on_plant_datagram",
                       "FlightController._on_state", "FlightController._release_held",
                       "FlightController._state_seen", "FlightController._restart",
                       "FlightController._after_tick", "FlightController._periodic",
                       "FlightController._log_tick")),
    ],
    "fc: the core's tick": [("fc/vehicle.py", ("Vehicle.on_state",))],
    "fc: the compiled exchange and its state layout": [("fc/exchange.py", None)],
    "fc: the compiled run loop and its libc calls": [("fc/fastloop.py", None), ("sitl_common/fastio.py", None)],
    "fc: the state datagram's decode": [("fc/mavlink/fastplant.py", None), ("fc/mavlink/plant.py", None)],
    "simlink: the shell's serve loop and exchange": [
        ("simlink/app.py", ("LinkServer.run", "LinkServer._wait_for_peer", "LinkServer._serve",
                            "LinkServer._on_datagram", "LinkServer._finish_hot", "LinkServer._run_loop",
                            "LinkServer._on_general", "LinkServer._exchange", "LinkServer._encode",
                            "LinkServer._encode_reference", "LinkServer._on_timeout", "LinkServer._switch_peer",
                            "LinkServer._send", "LinkServer._recv")),
    ],
    "simlink: the compiled step and its wire code": [("simlink/hotpath.py", None), ("simlink/fastlink.py", None)],
    "simlink: the compiled serve loop": [("simlink/serveloop.py", None)],
    "simlink: the lockstep": [("simlink/lockstep.py", None)],
    "shared: the plant link's wire layout": [("sitl_common/plantlink.py", None)],
    "in-process: the closed loop(s)": [
        ("gcs_scripts/inprocess.py", ("fly",)),
        ("gcs_scripts/campaign/batch.py", ("_fly_vehicle", "_disturbance_at", "_diverged")),
    ],
}

NOW: dict[str, list[Unit]] = {
    "fc: the shell's plant loop, the bridge, the periodic work": [
        ("fc/app.py", ("FlightController.run",)),
        ("fc/plantside.py", None),
        ("fc/periodic.py", ("Periodic.run",)),
    ],
    "fc: the core's tick": [("fc/vehicle.py", ("Vehicle.on_state",))],
    "fc: the compiled exchange and its state layout": [("fc/exchange.py", None), ("fc/state.py", None)],
    "fc: the compiled run loop and its libc calls": [],
    "fc: the state datagram's decode": [("fc/mavlink/plant.py", None)],
    "simlink: the shell's serve loop and exchange": [
        ("simlink/app.py", ("LinkServer.run", "LinkServer._wait_for_peer", "LinkServer._serve",
                            "LinkServer.on_datagram", "LinkServer.on_general", "LinkServer.exchange",
                            "LinkServer._after_exchange", "LinkServer._on_timeout", "LinkServer._switch_peer",
                            "LinkServer._send")),
        ("simlink/link/general.py", None),
        ("simlink/link/poller.py", None),
        ("simlink/link/peer_socket.py", None),
    ],
    "simlink: the compiled step and its wire code": [("simlink/link/hotpath.py", None),
                                                     ("simlink/link/fastlink.py", None)],
    "simlink: the compiled serve loop": [],
    "simlink: the lockstep": [("simlink/link/lockstep.py", None)],
    "shared: the plant link's wire layout": [("sitl_common/plantlink.py", None)],
    "in-process: the closed loop(s)": [
        ("gcs_scripts/experiments/inprocess.py", ("run_case",)),
        ("gcs_scripts/experiments/campaign/batch.py", ("_fly_vehicle", "off_reference")),
    ],
}


def source_at(rev: str, path: str) -> str:
    """``path``'s text at git revision ``rev`` of this repository."""
    out = subprocess.run(["git", "-C", str(ROOT), "show", f"{rev}:{path}"], capture_output=True, text=True)
    if out.returncode != 0:
        raise SystemExit(f"lines_exchange: {path} is not in {rev}: {out.stderr.strip()}")
    return out.stdout


def code_lines(text: str) -> set[int]:
    """The 1-based numbers of the lines of ``text`` that hold code (not blank, comment or docstring)."""
    tree = ast.parse(text)
    doc: set[int] = set()
    for node in ast.walk(tree):
        if isinstance(node, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)) and node.body:
            first = node.body[0]
            if isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant) \
                    and isinstance(first.value.value, str):
                doc.update(range(first.lineno, (first.end_lineno or first.lineno) + 1))
    skip = {tokenize.COMMENT, tokenize.NL, tokenize.NEWLINE, tokenize.INDENT, tokenize.DEDENT,
            tokenize.ENDMARKER, tokenize.ENCODING}
    lines: set[int] = set()
    for tok in tokenize.generate_tokens(io.StringIO(text).readline):
        if tok.type not in skip:
            lines.update(range(tok.start[0], tok.end[0] + 1))
    return lines - doc


def spans(text: str, names: Iterable[str]) -> set[int]:
    """The line numbers of the named functions / ``Class.method`` definitions of ``text`` (decorators included)."""
    found: dict[str, set[int]] = {}

    def visit(body: Sequence[ast.stmt], prefix: str) -> None:
        for node in body:
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
                name = prefix + node.name
                start = min([node.lineno] + [d.lineno for d in node.decorator_list])
                found[name] = set(range(start, (node.end_lineno or node.lineno) + 1))
                if isinstance(node, ast.ClassDef):
                    visit(node.body, name + ".")

    visit(ast.parse(text).body, "")
    out: set[int] = set()
    for name in names:
        if name not in found:
            raise SystemExit(f"lines_exchange: no {name} in the source")
        out |= found[name]
    return out


def count(rev: str, units: Sequence[Unit]) -> int:
    """Code lines of ``units`` at ``rev``."""
    total = 0
    for path, names in units:
        text = source_at(rev, path)
        lines = code_lines(text)
        total += len(lines if names is None else lines & spans(text, names))
    return total


def table(base: str, rev: str) -> list[tuple[str, int, int]]:
    """(job, lines at ``base``, lines at ``rev``) for each job of ``BEFORE`` / ``NOW``."""
    assert BEFORE.keys() == NOW.keys()
    return [(job, count(base, BEFORE[job]), count(rev, NOW[job])) for job in BEFORE]


def main(argv: Sequence[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="HEAD", help="the tree to count in today's layout (default HEAD)")
    ap.add_argument("--base", default=BASE, help=f"the tree issue 19 was filed against (default {BASE})")
    ap.add_argument("--markdown", action="store_true", help="print a markdown table")
    args = ap.parse_args(argv)
    rows = table(args.base, args.rev)
    before, after = sum(r[1] for r in rows), sum(r[2] for r in rows)
    if args.markdown:
        print(f"| job | {args.base} | {args.rev} | change |\n|---|---|---|---|")
        for job, b, a in rows:
            print(f"| {job} | {b} | {a} | {a - b:+d} |")
        print(f"| **all** | **{before}** | **{after}** | **{(after - before) / before:+.1%}** |")
    else:
        for job, b, a in rows:
            print(f"{job:<60} {b:>5} -> {a:>5}")
        print(f"{'all':<60} {before:>5} -> {after:>5} ({(after - before) / before:+.1%})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
