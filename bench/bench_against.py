"""The full stack's real-time factor and its ratio to the naive ping-pong, this tree beside another revision's,
interleaved so that both see the same machine load.

    python bench/bench_against.py [--rev 4e94e2d] [--rounds 3] [--runs 1] [-- BENCH_STACK_ARGS...]

Checks ``--rev`` out into a temporary git worktree, then per round runs ``bench/bench_stack.py --runs RUNS`` of
this tree and of that revision's tree in turn (each with its own packages first on ``PYTHONPATH``, this
interpreter), reads each invocation's stack and ping-pong real-time factors, and prints them per round, then each
tree's medians, its stack / ping-pong ratio and the two trees' stack ratio: the before figure beside the after
one. Arguments after ``--`` go to both trees' bench_stack.py (the other revision must know them). The worktree is
removed at the end; its numba cache compiles in the first round (bench_stack warms the kernels before it times).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
STACK = re.compile(r"^real-time factor, median of \d+: ([0-9.]+)x", re.M)
PONG = re.compile(r"^naive pymavlink ping-pong, median of \d+: ([0-9.]+)x", re.M)


def factors(output: str) -> tuple[float, float]:
    """(stack, ping-pong) real-time factors from one bench_stack.py invocation's output."""
    stack, pong = STACK.search(output), PONG.search(output)
    if stack is None or pong is None:
        raise SystemExit(f"bench_against: no real-time factors in bench_stack's output:\n{output[-2000:]}")
    return float(stack.group(1)), float(pong.group(1))


def bench(tree: Path, argv: list[str]) -> tuple[float, float]:
    """One bench_stack.py invocation of ``tree`` (its packages first on the path)."""
    env = {**os.environ, "PYTHONPATH": str(tree)}
    out = subprocess.run([sys.executable, str(tree / "bench" / "bench_stack.py"), *argv], cwd=tree, env=env,
                         capture_output=True, text=True, timeout=1800)
    if out.returncode != 0:
        raise SystemExit(f"bench_against: bench_stack.py of {tree} failed:\n{out.stdout[-2000:]}{out.stderr[-2000:]}")
    return factors(out.stdout)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    extra = argv[argv.index("--") + 1:] if "--" in argv else []
    own = argv[:argv.index("--")] if "--" in argv else argv
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rev", default="4e94e2d", help="the revision to compare with (default: issue 19's filing)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds; each runs both trees once (default 3)")
    ap.add_argument("--runs", type=int, default=1, help="bench_stack.py --runs per invocation (default 1)")
    args = ap.parse_args(own)
    stack_argv = ["--runs", str(args.runs), *extra]
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                          check=True).stdout.strip()
    rows: dict[str, list[tuple[float, float]]] = {"this tree": [], args.rev: []}
    with tempfile.TemporaryDirectory(prefix="bench_against_") as tmp:
        other = Path(tmp) / "tree"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(other), args.rev],
                       check=True)
        try:
            for k in range(max(1, args.rounds)):
                for name, tree in (("this tree", ROOT), (args.rev, other)):
                    rows[name].append(bench(tree, stack_argv))
                    stack, pong = rows[name][-1]
                    load = " ".join(f"{x:.2f}" for x in os.getloadavg())
                    print(f"round {k + 1}, {name}: stack {stack:.1f}x, ping-pong {pong:.1f}x, "
                          f"ratio {stack / pong:.2f}; load average {load}", flush=True)
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(other)], check=False)
    medians = {}
    for name, got in rows.items():
        stack, pong = statistics.median(s for s, _ in got), statistics.median(p for _, p in got)
        medians[name] = stack
        label = f"{name} ({head}, with uncommitted changes if any)" if name == "this tree" else name
        print(f"{label}: stack {stack:.1f}x, ping-pong {pong:.1f}x (medians of {len(got)}), "
              f"ratio {stack / pong:.2f}")
    print(f"stack, this tree / {args.rev}: {medians['this tree'] / medians[args.rev]:.3f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
