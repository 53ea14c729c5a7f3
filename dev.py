#!/usr/bin/env python3
"""Set up and run, on a machine that has only Python (3.11+):

    python3 dev.py paper      # the main job: the paper's five cases through the SITL stack -> results/
                              #   (add --in-process for the single-process reference run)
    python3 dev.py test       # the test suite (what CI runs)
    python3 dev.py lint       # ruff
    python3 dev.py bench      # benchmarks
    python3 dev.py sitl ...   # any `sitl` subcommand, inside the project's environment

The first call creates .venv/ and installs the project with its test extras; later calls reuse it and
reinstall only when pyproject.toml changes.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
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


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    command, rest = argv[0], argv[1:]
    ensure_env()
    if command == "paper":
        return run("-m", "gcs_scripts.cli", "paper", "--out", "results/", *rest)
    if command == "test":
        return run("-m", "pytest", *rest)
    if command == "lint":
        return run("-m", "ruff", "check", ".", *rest)
    if command == "bench":
        return max(run(str(path), *rest) for path in sorted((ROOT / "bench").glob("bench_*.py")))
    if command == "sitl":
        return run("-m", "gcs_scripts.cli", *rest)
    print(f"unknown command {command!r}\n{__doc__}", file=sys.stderr)
    return 2


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
