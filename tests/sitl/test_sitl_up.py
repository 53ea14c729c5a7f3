"""``sitl up`` as a user runs it: starts both processes, prints the ports, stops on Ctrl-C, fails if one dies."""

from __future__ import annotations

import os
import re
import signal
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest

from gcs_scripts.launch import Child

pytestmark = pytest.mark.sitl


@contextmanager
def _sitl_up(*args: str, timeout_s: float = 60.0) -> Iterator[Child]:
    """``sitl up ARGS`` running (its "running" line seen); killed on the way out if the test left it alive."""
    child = Child("sitl up", [sys.executable, "-m", "gcs_scripts.cli", "up", *args])
    try:
        child.wait_line(re.compile("running"), timeout_s=timeout_s)
        yield child
    finally:
        if child.proc.poll() is None:
            child.proc.kill()
            child.proc.wait()


def _ctrl_c(child: Child) -> int:
    child.proc.send_signal(signal.SIGINT)
    return child.proc.wait(timeout=30)


@pytest.mark.parametrize("kill", ["ctrl_c", "child_dies"])
def test_sitl_up(tmp_path: Path, kill: str) -> None:
    with _sitl_up("--speed", "max", "--log-dir", str(tmp_path)) as child:
        proc = child.proc
        text = child.text()
        assert "simlink udp 127.0.0.1:4560" in text and "18570" in text and "14580" in text, text
        pids = [int(p) for p in re.findall(r"pid (\d+)", text)]
        assert len(pids) == 2
        if kill == "ctrl_c":
            assert _ctrl_c(child) == 0
            for pid in pids:  # both children are gone
                with pytest.raises(ProcessLookupError):
                    os.kill(pid, 0)
            assert (tmp_path / "vehicle0" / "sim.mcap").stat().st_size > 0
        else:
            os.kill(pids[1], signal.SIGKILL)  # fc dies
            assert proc.wait(timeout=30) != 0
            with pytest.raises(ProcessLookupError):
                os.kill(pids[0], 0)


def test_sitl_up_many_vehicles_have_their_own_ids_and_ports(tmp_path: Path) -> None:
    from gcs_scripts.client import Vehicle

    listeners = [Vehicle(f"udpin:127.0.0.1:{14540 + i}") for i in range(2)]
    try:
        with _sitl_up("--instances", "2", "--speed", "max", timeout_s=90) as child:
            text = child.text()
            assert "vehicle 1: system id 2; simlink udp 127.0.0.1:4561" in text and "18571" in text, text
            for i, listener in enumerate(listeners):
                hb = listener.wait_heartbeat(timeout_s=30)
                assert hb.get_srcSystem() == 1 + i
            assert _ctrl_c(child) == 0
    finally:
        for listener in listeners:
            listener.close()


def _children(pid: int) -> list[int]:
    return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.skipif(not sys.platform.startswith("linux") or len(os.sched_getaffinity(0)) < 2,
                    reason="CPU placement needs Linux and two CPUs")
@pytest.mark.parametrize("pin", [True, False])
def test_sitl_up_puts_simlink_and_fc_on_one_cpu_and_their_log_writers_elsewhere(tmp_path: Path, pin: bool) -> None:
    everything = set(os.sched_getaffinity(0))
    with _sitl_up("--speed", "max", "--log-dir", str(tmp_path), *([] if pin else ["--no-pin"])) as child:
        text = child.text()
        sim_pid, fc_pid = (int(p) for p in re.findall(r"pid (\d+)", text))
        writers = _children(sim_pid) + _children(fc_pid)
        assert len(writers) == 2, writers  # one log writer each
        if pin:
            hot = max(everything)
            assert f"(both on CPU {hot})" in text, text
            assert os.sched_getaffinity(sim_pid) == os.sched_getaffinity(fc_pid) == {hot}
            for pid in writers:
                assert os.sched_getaffinity(pid) == everything - {hot}
        else:
            assert "both on CPU" not in text
            for pid in (sim_pid, fc_pid, *writers):
                assert os.sched_getaffinity(pid) == everything
        assert _ctrl_c(child) == 0


@pytest.mark.parametrize("module", ["simlink", "fc"])
def test_a_cpu_the_process_may_not_use_is_refused_by_name(module: str) -> None:
    child = Child(module, [sys.executable, "-m", module, "--cpu", "4096"])
    line = child.wait_line(re.compile(r"--cpu.*4096.*allowed: \["), timeout_s=30).string
    assert child.proc.wait(timeout=30) == 2, line


def test_sitl_up_signing_key_reaches_fc_and_a_bad_key_file_is_refused(tmp_path: Path) -> None:
    bad = tmp_path / "bad.key"
    bad.write_text("not a key", encoding="ascii")
    child = Child("sitl up", [sys.executable, "-m", "gcs_scripts.cli", "up", "--signing-key", str(bad)])
    child.wait_line(re.compile("must hold 64 hexadecimal characters"), timeout_s=60)
    assert child.proc.wait(timeout=60) == 2 and "not a key" not in child.text()
    key = tmp_path / "vehicle.key"
    key.write_text("5a" * 32, encoding="ascii")
    with _sitl_up("--speed", "max", "--signing-key", str(key)) as up:
        text = up.text()
        assert "MAVLink 2 signing on" in text and "5a" * 32 not in text, text
        assert _ctrl_c(up) == 0
