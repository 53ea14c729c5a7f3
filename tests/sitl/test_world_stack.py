"""A named world through the real processes: the pytest fixture's ``world=``, truth and measurement in sim.mcap,
``sitl up --world`` refusing a bad world before it starts anything."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from fc.control.cascade import Setpoint
from gcs_scripts.station.client import Vehicle
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

# PD alone (the paper's observer does not survive this noise: issue 8) with attitude gains the realistic world's
# 25 ms motors can carry (the paper's wn = 100 rad/s rings with them).
PD_SOFT = {"observer": {"enabled": False}, "attitude": {"kp": [900.0, 900.0, 5.0], "kd": [42.0, 42.0, 5.0]}}


@pytest.mark.sitl_scenario(world="realistic", fc_config=PD_SOFT)
def test_the_fixture_flies_the_realistic_world_and_logs_truth_and_measurement(sitl_vehicle: Vehicle) -> None:
    """Take off in 5 m/s of turbulent wind with noisy, delayed sensors and a plant 10 % heavier than fc's model:
    the vehicle climbs and holds about 0.25 m short of 2 m (PD alone carries the mismatch's 0.9 m/s^2 thrust
    deficit, plus the tanh shortfall, over kp_z = 5 as a steady error); sim.mcap has the true state beside what fc
    was sent, which differs from it by the sensors' noise."""
    sitl_vehicle.fly(lambda t: Setpoint(pos=(0.0, 0.0, 2.0)), duration_s=6.0)
    assert sitl_vehicle.last["LOCAL_POSITION_NED"].z == pytest.approx(-1.75, abs=0.1)  # NED: up is -z
    stack = sitl_vehicle.stack  # type: ignore[attr-defined]
    stack.stop()  # the logs are complete once the processes are stopped
    root = stack.log_dir
    rows = [r for _, _, r in read_messages(root / "sim.mcap", topics=["/sim/state"]) if r["released"]]
    state = np.array([r["state"] for r in rows])
    meas = np.array([r["meas"] for r in rows])
    wind = np.array([r["wind"] for r in rows])
    hover = state[3:, 2] > 1.5
    assert hover.sum() > 500
    # Delay 5 ms: meas(t) = state(t - 5 ms) + noise, the state 5 ms back being midway between the exchanges
    # 4 and 6 ms back (rows every 2 ms).
    delayed = 0.5 * (state[1:-2] + state[:-3])
    err = (meas[3:] - delayed)[hover]
    assert err[:, 0].std() == pytest.approx(0.005, rel=0.25)
    assert err[:, 3].std() == pytest.approx(0.002, rel=0.25)
    assert wind[:, 0].mean() == pytest.approx(5.0, abs=1.5) and wind[:, 0].std() > 0.1


def test_sitl_up_refuses_a_bad_world_by_name(tmp_path: Path) -> None:
    proc = subprocess.run([sys.executable, "-m", "gcs_scripts.cli", "up", "--world", "mars"],
                          capture_output=True, text=True, timeout=60, check=False)
    assert proc.returncode == 2
    assert "world = 'mars': not one of ['ideal', 'mocap', 'realistic', 'rtk']" in proc.stderr


def test_sitl_up_flies_the_world_named(tmp_path: Path) -> None:
    """``sitl up --world mocap`` (free ports, logs): a client on the printed API port flies to 2 m, and the plant
    fc was sent is the motion-capture world's: the measured position is the true one plus its 3.54 mm of noise
    (the ideal world sends the truth). The paper's PD+ESO holds 2.12 m on average over 5-8 s in that noise
    (measured; seeded and under SIM_OF_WAIT, so the same every run)."""
    from test_sitl_up import _ctrl_c, _sitl_up, _vehicles

    with _sitl_up("--world", "mocap", "--speed", "max", "--free-ports", "--log-dir", str(tmp_path)) as child:
        (v,) = _vehicles(child.text())
        client = Vehicle(f"udpout:127.0.0.1:{v['api_port']}", sync=True)
        try:
            client.wait_heartbeat(timeout_s=30.0)
            client.fly(lambda t: Setpoint(pos=(0.0, 0.0, 2.0)), duration_s=8.0)
        finally:
            client.close()
        assert _ctrl_c(child) == 0
    rows = [r for _, _, r in read_messages(tmp_path / "vehicle0" / "sim.mcap", topics=["/sim/state"])
            if r["released"] and r["case_t_us"] <= 8_000_000]
    assert len(rows) == 4001  # 8 s at 500 exchanges per second
    held = np.array([r["state"][2] for r in rows if r["case_t_us"] >= 5_000_000])
    assert held.mean() == pytest.approx(2.0, abs=0.15) and held.min() > 1.8 and held.max() < 2.3
    err = np.array([r["meas"][:3] for r in rows]) - np.array([r["state"][:3] for r in rows])
    assert err.std(axis=0) == pytest.approx([0.00354] * 3, rel=0.2)
