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


def test_sitl_up_many_vehicles_have_their_own_ids_and_ports(tmp_path: Path) -> None:
    from gcs_scripts.client import Vehicle

    listeners = [Vehicle(f"udpin:127.0.0.1:{14540 + i}") for i in range(2)]
    child = Child("sitl up", [sys.executable, "-m", "gcs_scripts.cli", "up", "--instances", "2", "--speed", "max"])
    try:
        child.wait_line(re.compile("running"), timeout_s=90)
        text = child.text()
        assert "vehicle 1: system id 2; simlink udp 127.0.0.1:4561" in text and "18571" in text, text
        for i, listener in enumerate(listeners):
            hb = listener.wait_heartbeat(timeout_s=30)
            assert hb.get_srcSystem() == 1 + i
        child.proc.send_signal(signal.SIGINT)
        assert child.proc.wait(timeout=30) == 0
    finally:
        if child.proc.poll() is None:
            child.proc.kill()
            child.proc.wait()
        for listener in listeners:
            listener.close()
