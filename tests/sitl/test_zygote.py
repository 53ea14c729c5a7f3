"""The zygote (gcs_scripts.station.zygote): processes forked from it fly as fresh ones, it can be turned off, and
its death never hangs a launcher or leaves a process behind."""

from __future__ import annotations

import os
import signal
import subprocess
from pathlib import Path
from typing import Any

import pytest

from fc.control.cascade import Setpoint
from gcs_scripts.experiments.cases import load_cases
from gcs_scripts.experiments.sitl_flight import fly_case_sitl
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.pytest_plugin import session_zygote
from gcs_scripts.station.zygote import ENV, STATUS_LOST, ForkedProcess, Zygote
from simlink.world.config import load_world
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

EVERY_MODEL_ON = Path(__file__).parent.parent / "data" / "every_model_on.yaml"
SOFT_ATTITUDE = {"attitude": {"kp": [900.0, 900.0, 5.0], "kd": [42.0, 42.0, 5.0]}}  # test_stack's, for that world
ABSOLUTE_US = ("t_us", "t_arm_us")  # simulated times counted from the link's start, not from the arming


def _flown(flight_dir: Path) -> dict[str, list[tuple[int, dict[str, Any]]]]:
    """Per topic of sim.mcap and fc.mcap, each record from fc's arming tick on, its simulated times counted from
    that tick (the wait for a GCS before it is wall time)."""
    ticks = [r for _, _, r in read_messages(flight_dir / "fc.mcap", topics=["/fc/tick"]) if r["armed"]]
    t_arm = min(r["t_us"] for r in ticks)
    out: dict[str, list[tuple[int, dict[str, Any]]]] = {}
    for log in ("sim.mcap", "fc.mcap"):
        for topic, log_ns, record in read_messages(flight_dir / log):
            if record.get("t_us", log_ns // 1000) < t_arm:
                continue
            rebased = {k: v - t_arm if k in ABSOLUTE_US else v for k, v in record.items()}
            out.setdefault(topic, []).append((log_ns // 1000 - t_arm, rebased))
    return out


def test_a_flight_from_forked_processes_is_the_flight_of_fresh_processes_bit_for_bit(
        sitl_zygote: Zygote | None, monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    """z_gust for 1.5 s with every world model on (noise, bias walks, delays, dropouts, lagged motors, Dryden
    wind), once from the session's zygote and once with ``SITL_ZYGOTE=0`` (no zygote: exec'd): every state
    simlink sent and every tick fc ran from the arming on, and their events, are the same to the bit for the
    whole flight (750 exchanges). (The stop's events count wall time; the decimated topics, /sim/disturbance and fc's
    50 Hz ones, are sampled on the link's clock, which starts before a GCS arms: their phase is wall time.)"""
    if sitl_zygote is None:
        pytest.skip(f"{ENV}=0: no zygote in this session")
    book = load_cases(overrides={"cases": {"z_gust": {"duration_s": 1.5}}})
    world = load_world(EVERY_MODEL_ON)
    fly_case_sitl(book, "z_gust", controller="pd_eso", flight_dir=tmp_path / "forked", world=world,
                  fc_overrides=SOFT_ATTITUDE, zygote=sitl_zygote)
    monkeypatch.setenv(ENV, "0")
    with session_zygote() as off:
        assert off is None
        fly_case_sitl(book, "z_gust", controller="pd_eso", flight_dir=tmp_path / "fresh", world=world,
                      fc_overrides=SOFT_ATTITUDE, zygote=off)
    forked, fresh = _flown(tmp_path / "forked"), _flown(tmp_path / "fresh")
    for topic in ("/sim/state", "/fc/tick", "/sim/event", "/fc/event"):
        flown = [[row for row in run[topic] if row[0] < 1_500_000] for run in (forked, fresh)]
        assert repr(flown[0]) == repr(flown[1]), topic  # repr: every value to its last bit
        assert len(flown[0]) >= (750 if topic in ("/sim/state", "/fc/tick") else 1)  # 500 exchanges a second
    drops = [record["dropped"] for _, record in forked["/sim/state"]]
    assert 0 < sum(drops) < len(drops)  # the world's dropouts happened: a flight that draws random numbers


def test_the_fixtures_processes_are_forked_from_the_sessions_zygote(sitl_zygote: Zygote | None,
                                                                    sitl_vehicle: Vehicle) -> None:
    stack: Stack = sitl_vehicle.stack  # type: ignore[attr-defined]
    assert stack.sim is not None and stack.fc is not None
    kind = subprocess.Popen if sitl_zygote is None else ForkedProcess
    assert isinstance(stack.sim.proc, kind) and isinstance(stack.fc.proc, kind)
    sitl_vehicle.fly(lambda t: Setpoint(pos=(0.0, 0.0, 1.0)), duration_s=3.0)
    assert sitl_vehicle.last["LOCAL_POSITION_NED"].z == pytest.approx(-1.0, abs=0.05)


def _gone(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return True
    return Path(f"/proc/{pid}/stat").read_text().split(") ")[1].startswith("Z")  # a zombie not reaped yet


def _stack(tmp_path: Path, zygote: Zygote) -> Stack:
    tmp_path.mkdir()
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    return Stack(scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                 gcs_remote="127.0.0.1:9", api_remote="127.0.0.1:9", zygote=zygote)


def test_a_killed_zygote_leaves_its_children_stoppable_and_later_stacks_execd(
        tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    """Its children run on (each in its own session); their exit is seen on their pidfd and their status
    reported as STATUS_LOST; the next stack asked of it is exec'd, after one warning; nothing is left behind."""
    zygote = Zygote().start()
    try:
        first = _stack(tmp_path / "first", zygote).start(timeout_s=120.0)
        procs: list[Any] = [c.proc for c in (first.sim, first.fc) if c is not None]
        assert len(procs) == 2 and all(isinstance(p, ForkedProcess) for p in procs)
        assert zygote.proc is not None
        zygote.proc.send_signal(signal.SIGKILL)
        zygote.proc.wait(timeout=10.0)
        second = _stack(tmp_path / "second", zygote).start(timeout_s=120.0)
        assert second.sim is not None and second.fc is not None
        assert isinstance(second.sim.proc, subprocess.Popen) and isinstance(second.fc.proc, subprocess.Popen)
        assert first.alive() and second.alive()
        assert first.stop() == {"fc": STATUS_LOST, "simlink": STATUS_LOST}
        assert second.stop() == {"fc": 0, "simlink": 0}
        assert all(_gone(p.pid) for p in procs)
    finally:
        zygote.close()
    warnings = [line for line in capfd.readouterr().err.splitlines() if "zygote" in line]
    assert warnings[0].startswith("launch: the zygote ") and warnings[0].endswith("; starting simlink by exec")
    assert sorted(warnings[1:]) == [f"launch: the zygote died while pid {p.pid} ran: its exit status is lost"
                                    for p in sorted(procs, key=lambda p: str(p.pid))]
