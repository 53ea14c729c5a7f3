"""``sitl up`` as a user runs it: starts both processes, prints the ports, stops on Ctrl-C, fails if one dies."""

from __future__ import annotations

import itertools
import os
import re
import signal
import subprocess
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from stack_helpers import Station

from gcs_scripts.station.launch import Child
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import is_complete, read_messages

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


_VEHICLE = re.compile(r"vehicle (\d+): system id (\d+); simlink udp 127\.0\.0\.1:(\d+) \(pid (\d+)\); fc pid (\d+)"
                      r".* gcs udp://[\d.]+:(\d+)->\(peers only\) api udp://[\d.]+:(\d+)->\(peers only\)")
_DEFAULT_PORTS = {14540, 14550, *range(4560, 4570), *range(14580, 14590), *range(18570, 18580)}


def _vehicles(text: str) -> list[dict[str, int]]:
    keys = ("instance", "sysid", "sim_port", "sim_pid", "fc_pid", "gcs_port", "api_port")
    return [dict(zip(keys, map(int, m.groups()), strict=True)) for m in _VEHICLE.finditer(text)]


def _talk(api_port: int) -> tuple[int, Any]:
    """A ground station on the vehicle's API port: a HEARTBEAT makes it a peer; fc's HEARTBEAT comes back."""
    station = Station()
    try:
        station.fc_addr = ("127.0.0.1", api_port)
        station.heartbeat()
        hb = station.expect_type("HEARTBEAT", timeout=30)
        station.wait(lambda: station.last("LOCAL_POSITION_NED"), "position telemetry", timeout=30)
        station.run_for(1.0, timeout=30)  # a second of vehicle time: the lockstep runs
        return hb.get_srcSystem(), hb
    finally:
        station.sock.close()


HOME = (-33.8568, 151.2153, 20.0)  # --home: not fc's default


@pytest.mark.parametrize("kill", ["ctrl_c", "child_dies"])
def test_sitl_up(tmp_path: Path, kill: str) -> None:
    with _sitl_up("--speed", "max", "--log-dir", str(tmp_path), "--free-ports",
                  "--home=" + ",".join(map(str, HOME))) as child:
        proc = child.proc
        (v,) = _vehicles(child.text())
        ports = {v["sim_port"], v["gcs_port"], v["api_port"]}
        assert len(ports) == 3 and not ports & _DEFAULT_PORTS, v  # free ports, never PX4's defaults
        sysid, hb = _talk(v["api_port"])
        assert sysid == 1 and hb.autopilot == 12 and hb.type == 2  # PX4, quadrotor
        pids = [v["sim_pid"], v["fc_pid"]]
        if kill == "ctrl_c":
            assert _ctrl_c(child) == 0
            for pid in pids:  # both children are gone
                with pytest.raises(ProcessLookupError):
                    os.kill(pid, 0)
            # Both logs finished, one state and one tick record per exchange from the first, at the same instants,
            # and fc's counters (its exit line) at the end of its log.
            logs = tmp_path / "vehicle0"
            assert is_complete(logs / "sim.mcap") and is_complete(logs / "fc.mcap")
            sim_t = [r["t_us"] for _, _, r in read_messages(logs / "sim.mcap", ["/sim/state"])]
            fc_t = [r["t_us"] for _, _, r in read_messages(logs / "fc.mcap", ["/fc/tick"])]
            assert len(sim_t) >= 500 and sim_t[0] == 0  # at least the second the station saw
            assert all(b - a == 2000 for a, b in itertools.pairwise(sim_t))
            assert fc_t == sim_t[:len(fc_t)] and len(sim_t) - len(fc_t) <= 1
            events = [r["event"] for _, _, r in read_messages(logs / "fc.mcap", ["/fc/event"])]
            assert events[-1] == "counters"
            # --home reached both: their Foxglove LocationFix of the vehicle landed at the origin is that home.
            for name, topic in (("sim.mcap", "/sim/location"), ("fc.mcap", "/fc/location")):
                with open(logs / name, "rb") as f:
                    fixes = [d for _, _, _, d in make_reader(f, decoder_factories=[DecoderFactory()])
                             .iter_decoded_messages(topics=[topic])]
                assert len(fixes) >= 5, name
                assert all(abs(d.latitude - HOME[0]) < 1e-7 and abs(d.longitude - HOME[1]) < 1e-7 for d in fixes)
        else:
            os.kill(pids[1], signal.SIGKILL)  # fc dies
            assert proc.wait(timeout=30) != 0
            with pytest.raises(ProcessLookupError):
                os.kill(pids[0], 0)
            assert "vehicle 0 died" in child.text()


def test_sitl_up_refuses_a_bad_home_before_it_starts_anything() -> None:
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "up", "--home=-95,0,0"], capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 2 and "--home: latitude -95.0: must be in -90..90 deg" in proc.stderr
    assert "vehicle 0" not in proc.stdout


def test_sitl_up_many_vehicles_have_their_own_ids_and_ports() -> None:
    with _sitl_up("--instances", "2", "--speed", "max", "--free-ports", timeout_s=90) as child:
        vehicles = _vehicles(child.text())
        assert [v["instance"] for v in vehicles] == [0, 1] and [v["sysid"] for v in vehicles] == [1, 2]
        ports = [p for v in vehicles for p in (v["sim_port"], v["gcs_port"], v["api_port"])]
        assert len(set(ports)) == 6 and not set(ports) & _DEFAULT_PORTS, vehicles
        for v in vehicles:
            assert _talk(v["api_port"])[0] == v["sysid"]
        assert _ctrl_c(child) == 0


def _children(pid: int) -> list[int]:
    return [int(p) for p in Path(f"/proc/{pid}/task/{pid}/children").read_text().split()]


@pytest.mark.serial  # the whole machine's CPUs (an xdist worker has one)
@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="CPU placement needs Linux")
@pytest.mark.parametrize("pin", [True, False])
def test_sitl_up_puts_simlink_and_fc_on_one_cpu_and_their_log_writers_elsewhere(tmp_path: Path, pin: bool) -> None:
    everything = set(os.sched_getaffinity(0))
    if len(everything) < 2:  # asked here: under xdist the CPUs are widened for this test only (tests/conftest.py)
        pytest.skip("CPU placement needs two CPUs")
    with _sitl_up("--speed", "max", "--log-dir", str(tmp_path), "--free-ports",
                  *([] if pin else ["--no-pin"])) as child:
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
    with _sitl_up("--speed", "max", "--free-ports", "--signing-key", str(key)) as up:
        text = up.text()
        assert "MAVLink 2 signing on" in text and "5a" * 32 not in text, text
        assert _ctrl_c(up) == 0


_DEFAULT_VEHICLE = re.compile(r"vehicle (\d+): system id (\d+); simlink udp 127\.0\.0\.1:(\d+) .* gcs udp://[\d.]+:(\d+)"
                              r"->127\.0\.0\.1:(\d+) api udp://[\d.]+:(\d+)->127\.0\.0\.1:(\d+)")


@pytest.mark.xdist_group("px4_ports")
def test_sitl_up_default_ports_are_px4s_per_instance_layout() -> None:
    """Without --free-ports, vehicle N (simlink and fc ``--instance N``) is PX4 SITL's: simlink on 4560+N, fc's
    GCS link on 18570+N sending to 14550 (every vehicle), its API link on 14580+N sending to 14540+N; the ground
    stations listening there hear each vehicle's HEARTBEAT with its system id N+1."""
    import select
    import socket
    import time

    from pymavlink.dialects.v20 import common as mavlink

    heard: dict[int, set[int]] = {}
    listeners = {}
    try:
        for port in (14550, 14540, 14541):
            s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            s.bind(("127.0.0.1", port))  # taken by another run on this machine: EADDRINUSE, rerun alone
            listeners[port] = (s, mavlink.MAVLink(None))
            heard[port] = set()
        with _sitl_up("--instances", "2", "--speed", "max", timeout_s=90) as child:
            rows = [tuple(map(int, m.groups())) for m in _DEFAULT_VEHICLE.finditer(child.text())]
            assert rows == [(n, n + 1, 4560 + n, 18570 + n, 14550, 14580 + n, 14540 + n) for n in (0, 1)], \
                child.text()
            want = {14550: {1, 2}, 14540: {1}, 14541: {2}}
            deadline = time.monotonic() + 30.0
            while not all(want[p] <= heard[p] for p in want):
                assert time.monotonic() < deadline, (heard, want)
                ready, _, _ = select.select([s for s, _ in listeners.values()], [], [], 0.5)
                for port, (s, mav) in listeners.items():
                    if s in ready:
                        heard[port] |= {m.get_srcSystem() for m in mav.parse_buffer(s.recv(65536)) or []
                                        if m.get_type() == "HEARTBEAT"}
            assert _ctrl_c(child) == 0
    finally:
        for s, _ in listeners.values():
            s.close()


@pytest.mark.xdist_group("px4_ports")
def test_instance_n_puts_simlink_and_fc_on_px4s_ports_for_n(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """``sitl-sim --instance 3`` and ``sitl-fc --instance 3`` with no port given: simlink on 4563, fc on
    18573 (GCS) and 14583 (API) with system id 4, its API link sending to 14543 where a ground station hears
    it, its GCS link to 14550."""
    import socket

    from pymavlink.dialects.v20 import common as mavlink

    from gcs_scripts.station.launch import Stack

    api = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    api.bind(("127.0.0.1", 14543))  # taken by another run on this machine: EADDRINUSE, rerun alone
    api.settimeout(30.0)
    stack = Stack(instance=3, speed="max", log_dir=tmp_path, zygote=sitl_zygote)
    try:
        stack.start()
        assert stack.sim_port == 4563
        assert re.search(r"gcs udp://127\.0\.0\.1:18573->127\.0\.0\.1:14550 api udp://127\.0\.0\.1:14583->"
                         r"127\.0\.0\.1:14543", stack.fc_banner), stack.fc_banner
        mav = mavlink.MAVLink(None)
        hb = None
        while hb is None:
            hb = next((m for m in mav.parse_buffer(api.recv(65536)) or [] if m.get_type() == "HEARTBEAT"), None)
        assert hb.get_srcSystem() == 4 and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4
    finally:
        stack.stop()
        api.close()
