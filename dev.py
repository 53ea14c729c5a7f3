#!/usr/bin/env python3
"""Set up and run, on a machine that has only Python (3.11+):

    python3 dev.py paper      # the main job: the paper's five cases through the SITL stack -> results/
                              #   (add --in-process for the single-process reference run)
    python3 dev.py test       # the test suite (what CI runs): pytest-xdist, one worker per CPU, after the
                              #   kernels' warm-up; extra arguments go to pytest
    python3 dev.py lint       # ruff
    python3 dev.py bench [NAME ...]   # benchmarks (all, or bench/bench_NAME.py); each one's output replaces its
                              #   section of docs/performance.md, stamped with the date, machine and command
    python3 dev.py sitl ...   # any `sitl` subcommand, inside the project's environment

The first call creates .venv/ and installs the project with its test extras; later calls reuse it and
reinstall only when pyproject.toml changes.
"""

from __future__ import annotations

import hashlib
import os
import re
import subprocess
import sys
import time
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
PY = BIN / ("python.exe" if os.name == "nt" else "python")
# MAVProxy without its GUI dependencies (opencv, vtk: ~850 MB); the console runs on pymavlink + pyserial.
MAVPROXY = "mavproxy>=1.8.70"


def ensure_env() -> None:
    stamp = VENV / ".installed"
    digest = hashlib.sha256((ROOT / "pyproject.toml").read_bytes()).hexdigest()
    if stamp.exists() and stamp.read_text() == digest and PY.exists():
        return
    if not PY.exists():
        print(f"creating {VENV}", file=sys.stderr)
        venv.EnvBuilder(with_pip=True).create(VENV)
    subprocess.run([str(PY), "-m", "pip", "install", "--quiet", "--upgrade", "pip"], check=True)
    subprocess.run([str(PY), "-m", "pip", "install", "--quiet", "-e", f"{ROOT}[test]"], check=True)
    subprocess.run([str(PY), "-m", "pip", "install", "--quiet", "--no-deps", MAVPROXY], check=True)
    stamp.write_text(digest)


def run(*args: str) -> int:
    return subprocess.run([str(PY), *args], cwd=ROOT, check=False).returncode


PERFORMANCE = ROOT / "docs" / "performance.md"


def bench(names: list[str]) -> int:
    """Run each bench (all of bench/bench_*.py, or bench_NAME.py for each NAME), print its output and replace its
    section of docs/performance.md with it, stamped with when, where and how it was measured."""
    import datetime
    import platform

    paths = ([ROOT / "bench" / f"bench_{name}.py" for name in names] if names
             else sorted((ROOT / "bench").glob("bench_*.py")))
    missing = [str(p.relative_to(ROOT)) for p in paths if not p.exists()]
    if missing:
        print(f"no such bench: {', '.join(missing)}", file=sys.stderr)
        return 2
    worst = 0
    for path in paths:
        rel = path.relative_to(ROOT).as_posix()
        proc = subprocess.run([str(PY), rel], cwd=ROOT, check=False, capture_output=True, text=True)
        sys.stdout.write(proc.stdout)
        sys.stderr.write(proc.stderr)
        worst = max(worst, proc.returncode)
        if proc.returncode != 0:
            continue
        when = datetime.datetime.now(datetime.UTC).strftime("%Y-%m-%d %H:%M UTC")
        load = ", ".join(f"{x:.1f}" for x in os.getloadavg()) if hasattr(os, "getloadavg") else "n/a"
        machine = f"{platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, load {load}"
        body = f"Measured {when} on {machine}: `python {rel}`\n\n```\n{proc.stdout.rstrip()}\n```\n"
        text = PERFORMANCE.read_text() if PERFORMANCE.exists() else "# Performance\n"
        PERFORMANCE.write_text(replace_section(text, rel, body))
    return worst


def replace_section(text: str, title: str, body: str) -> str:
    """``text`` (markdown) with the section headed ``## title`` holding ``body`` instead of what it held, up to the
    next ``## `` heading; appended at the end if there is no such section."""
    section = f"## {title}\n\n{body.strip()}\n"
    pattern = re.compile(rf"^## {re.escape(title)}\n.*?(?=^## |\Z)", re.S | re.M)
    if pattern.search(text):
        text = pattern.sub(lambda _m: section + "\n", text, count=1)
    else:
        text = text.rstrip() + "\n\n" + section
    return text.rstrip() + "\n"


# pytest's closing line: "==== 3 failed, 640 passed, 2 skipped in 290.12s (0:04:50) ====" (no "=" with -q)
_SUMMARY = re.compile(r"^=* ?((?:\d+ \w+(?:, )?)+) in ([\d.]+)s\b.*$", re.MULTILINE)
_ORDER = ("failed", "passed", "skipped", "deselected", "xfailed", "xpassed", "warnings", "warning", "errors",
          "error")


def run_pytest(args: list[str]) -> tuple[int, str]:
    """pytest with ``args``, its output passed through as it comes; returns its exit code and its output."""
    proc = subprocess.Popen([str(PY), "-m", "pytest", *args], cwd=ROOT, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT)
    assert proc.stdout is not None
    out = bytearray()
    while chunk := os.read(proc.stdout.fileno(), 65536):
        out += chunk
        sys.stdout.buffer.write(chunk)
        sys.stdout.buffer.flush()
    return proc.wait(), out.decode(errors="replace")


# Every compiled kernel, loaded (or on a cold cache compiled) once before the tests, in two processes side by
# side: fc's, and simlink's with the batch engine's. Without it each xdist worker and every process its first
# tests start compile the same kernels at once.
WARM_UP = (
    "from fc.app import warm_up; warm_up()",
    "from simlink.app import warm_up; from simlink.config import load_config; warm_up(load_config(None)); "
    "from gcs_scripts.experiments.campaign import batch; batch.warm_up(); batch.warm_up(parallel=True)",
)


def warm_up() -> int:
    """Load (or compile) every kernel once (:data:`WARM_UP`); nothing to do with ``NUMBA_DISABLE_JIT=1``."""
    if os.environ.get("NUMBA_DISABLE_JIT") == "1":
        return 0
    procs = [subprocess.Popen([str(PY), "-c", code], cwd=ROOT, stderr=subprocess.PIPE) for code in WARM_UP]
    code = 0
    for proc in procs:
        _, err = proc.communicate()
        if proc.returncode != 0:
            sys.stderr.write(err.decode(errors="replace"))
            code = proc.returncode
    return code


def test(rest: list[str]) -> int:
    """The suite after the kernels' warm-up: every test on one xdist worker per CPU (``tests/conftest.py`` gives
    each worker a CPU of its own and a ``serial`` test every CPU). Ends with one closing line in pytest's format
    whose time is the whole run's, warm-up and pytest's start included (what CI reads)."""
    n = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1)
    own_n = any(a in ("-n", "--numprocesses") or a.startswith(("-n", "--numprocesses=")) for a in rest)
    args = ["--dist", "loadgroup"] + ([] if own_n else ["-n", str(n)]) + rest
    start = time.monotonic()
    print("--- dev.py test: the compiled kernels, once", flush=True)
    if warm_up() != 0:
        print("dev.py test: a kernel failed to load or compile (above)", file=sys.stderr)
        return 1
    print(f"--- dev.py test: pytest {' '.join(args)}", flush=True)
    code, out = run_pytest(args)
    counts: dict[str, int] = {}
    found = _SUMMARY.findall(out)
    if found:
        for part in found[-1][0].split(", "):
            k, word = part.split(" ", 1)
            counts[word] = counts.get(word, 0) + int(k)
    words = sorted(counts, key=lambda w: _ORDER.index(w) if w in _ORDER else len(_ORDER))
    summary = ", ".join(f"{counts[w]} {w}" for w in words if w != "deselected") or "no tests ran"
    total_s = time.monotonic() - start
    minutes, seconds = divmod(round(total_s), 60)
    hours, minutes = divmod(minutes, 60)
    print(f"{'=' * 20} {summary} in {total_s:.2f}s ({hours}:{minutes:02d}:{seconds:02d}) {'=' * 20}", flush=True)
    return code


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    command, rest = argv[0], argv[1:]
    # What this runs caches its bytecode (the project's __pycache__, beside numba's kernels): with
    # PYTHONDONTWRITEBYTECODE every fc and simlink a test starts compiles its modules from source again, and each
    # pytest process rewrites every test module's asserts again (5-6 s a collection here).
    os.environ.pop("PYTHONDONTWRITEBYTECODE", None)
    ensure_env()
    if command == "paper":
        return run("-m", "gcs_scripts.cli", "paper", "--out", "results/", *rest)
    if command == "test":
        return test(rest)
    if command == "lint":
        return run("-m", "ruff", "check", ".", *rest)
    if command == "bench":
        return bench(rest)
    if command == "sitl":
        return run("-m", "gcs_scripts.cli", *rest)
    print(f"unknown command {command!r}\n{__doc__}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
