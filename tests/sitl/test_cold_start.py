"""A cold numba cache (a fresh clone, or an empty ``NUMBA_CACHE_DIR``) is announced before the kernels compile,
instead of a silent first start of ~40 s; the launcher passes the notice on to its own stderr.

The cold processes are real (``python -m simlink`` / ``python -m fc`` with ``NUMBA_CACHE_DIR`` pointed at an
empty directory) and stopped once the notice is out: what is tested is that the user is told, not the compile.
"""

from __future__ import annotations

import os
import re
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from gcs_scripts.station import launch
from gcs_scripts.station.launch import Child
from sitl_common import startup

pytestmark = pytest.mark.sitl

NOTICE = "compiling the flight kernels"
WAIT_S = 120.0  # the imports of a cold process on a loaded machine; never reached when things work

ARGS = {
    "simlink": ["--bind", "127.0.0.1:0"],
    "fc": ["--sim", "127.0.0.1:9", "--gcs-bind", "0", "--api-bind", "0", "--gcs-remote", "127.0.0.1:9",
           "--api-remote", "127.0.0.1:9"],
}


def first_stderr_lines(proc: subprocess.Popen[str], until: str, timeout_s: float) -> list[str]:
    """stderr lines up to the first containing ``until`` (or the process's end, or the timeout)."""
    lines: list[str] = []
    found = threading.Event()

    def pump() -> None:
        assert proc.stderr is not None
        for line in proc.stderr:
            lines.append(line)
            if until in line:
                found.set()
                return
        found.set()

    threading.Thread(target=pump, daemon=True).start()
    found.wait(timeout_s)
    return lines


@pytest.mark.parametrize("module", ["simlink", "fc"])
def test_cold_numba_cache_is_announced_before_compiling(module: str, tmp_path: Path) -> None:
    cache = tmp_path / "numba-cache"
    cache.mkdir()
    env = {**os.environ, "NUMBA_CACHE_DIR": str(cache)}
    proc = subprocess.Popen([sys.executable, "-m", module, *ARGS[module]], stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        lines = first_stderr_lines(proc, NOTICE, WAIT_S)
    finally:
        proc.kill()
        proc.wait(timeout=30)
    announced = [line for line in lines if NOTICE in line]
    assert announced, "".join(lines)
    assert announced[0].startswith(f"{module}: "), announced[0]


def test_warm_cache_is_not_announced() -> None:
    from simlink.world import kernel as wk

    wk.warm_up()  # loads the kernel, or compiles it and writes the cache (a fresh clone)
    assert not startup.cache_missing(wk)


def test_launcher_passes_the_notice_on(capfd: pytest.CaptureFixture[str]) -> None:
    line = f"fc: {NOTICE} (numba), once"
    child = Child("fc", [sys.executable, "-c", f"import sys; print({line!r}, file=sys.stderr, flush=True)"])
    child.wait_line(re.compile(NOTICE), timeout_s=WAIT_S)  # the reader relays a line before it queues it
    child.stop()
    assert line in capfd.readouterr().err.splitlines()


def test_fc_is_ready_at_its_start_line_not_at_the_notice() -> None:
    """On a cold cache fc prints the notice first: the launcher waits on for fc's start line (its ports)."""
    notice = f"fc: {NOTICE} (numba), once"
    banner = "fc: plant udp://127.0.0.1:4560 gcs udp://127.0.0.1:18570->127.0.0.1:14550 api udp://x"
    code = f"import sys; print({notice!r}, file=sys.stderr, flush=True); print({banner!r}, flush=True)"
    child = Child("fc", [sys.executable, "-c", code])
    try:
        assert child.wait_line(launch.FC_READY, timeout_s=WAIT_S).string == banner
    finally:
        child.stop()
