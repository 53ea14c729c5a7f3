"""``sitl up`` as a user runs it: starts both processes, prints the ports, stops on Ctrl-C, fails if one dies."""

from __future__ import annotations

import os
import re
import signal
import sys
from pathlib import Path

import pytest

from gcs_scripts.launch import Child

pytestmark = pytest.mark.sitl


@pytest.mark.parametrize("kill", ["ctrl_c", "child_dies"])
def test_sitl_up(tmp_path: Path, kill: str) -> None:
    child = Child("sitl up", [sys.executable, "-m", "gcs_scripts.cli", "up", "--speed", "max",
                               "--log-dir", str(tmp_path)])
    proc = child.proc
    try:
        child.wait_line(re.compile("running"), timeout_s=60)
        text = child.text()
        assert "simlink udp 127.0.0.1:4560" in text and "18570" in text and "14580" in text, text
        pids = [int(p) for p in re.findall(r"pid (\d+)", text)]
        assert len(pids) == 2
        if kill == "ctrl_c":
            proc.send_signal(signal.SIGINT)
            assert proc.wait(timeout=30) == 0
            for pid in pids:  # both children are gone
                with pytest.raises(ProcessLookupError):
                    os.kill(pid, 0)
            assert (tmp_path / "vehicle0" / "sim.mcap").stat().st_size > 0
        else:
            os.kill(pids[1], signal.SIGKILL)  # fc dies
            assert proc.wait(timeout=30) != 0
            with pytest.raises(ProcessLookupError):
                os.kill(pids[0], 0)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
