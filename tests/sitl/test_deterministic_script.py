"""Deterministic flights with a script (SIM_OF_WAIT, docs/sitl.md): the same helix flown twice through the real
stack by a script in its own process gives the same plant trajectory bit for bit, although the second time the
script is stopped (SIGSTOP) for 200 ms of wall time mid-flight: fc holds its tick until the script's samples
cover it, so the stall stalls the simulation instead of changing it. The script stops itself as it is about to
send the sample for STALL_AT_S of case time (so the stop lands inside the flight however loaded the machine is)
and the test lets it go on 200 ms after it sees it stopped."""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
from pathlib import Path
from typing import Any

import pytest
import yaml

from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

DURATION_S = 3.0
STALL_AT_S = 1.5  # case time of the sample the stalled script stops before sending (1.3 s of the vehicle's time)
# The script streams 0.2 s ahead of the vehicle (Vehicle.fly's default is 2 s): a 200 ms stall is then far more
# than its lead at any speed above real time, so without SIM_OF_WAIT the vehicle would fly on stale samples.
SCRIPT = """
import os, signal, sys
from gcs_scripts.station.client import Vehicle
from gcs_scripts.experiments.trajectories import Helix
v = Vehicle("udpin:127.0.0.1:" + sys.argv[1], sync=True)
print(v.local_port, flush=True)
v.wait_heartbeat(timeout_s=120.0)  # the stack starts after this script (a cold numba cache compiles)
helix = Helix(kind="helix", center_m=(0.0, -1.0, 1.0))
stall_at = float(sys.argv[3])  # < 0: no stall
def trajectory(t):
    global stall_at
    if 0 <= stall_at <= t:
        stall_at = -1.0
        os.kill(os.getpid(), signal.SIGSTOP)  # stopped here until the test sends SIGCONT
    return helix(t)
v.fly(trajectory, duration_s=float(sys.argv[2]), lead_s=0.2)
print("done", flush=True)
"""


def _flight(tmp_path: Path, *, stall: bool,
            zygote: Zygote | None = None) -> tuple[list[dict[str, Any]], dict[str, int]]:
    tmp_path.mkdir(parents=True, exist_ok=True)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({"initial_position_m": [0.0, 0.0, 1.0], "ground": False}), encoding="utf-8")
    script = subprocess.Popen([sys.executable, "-c", SCRIPT, "0", str(DURATION_S), str(STALL_AT_S if stall else -1)],
                              stdout=subprocess.PIPE, text=True, env={**os.environ, "PYTHONUNBUFFERED": "1"})
    assert script.stdout is not None
    port = int(script.stdout.readline())
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                  gcs_remote="127.0.0.1:9", api_remote=f"127.0.0.1:{port}", zygote=zygote)
    try:
        stack.start()
        assert stack.fc is not None
        if stall:
            # Until the script has stopped itself mid-flight (waitpid in a thread: the wait has a timeout).
            got: list[int] = []
            waiter = threading.Thread(target=lambda: got.append(os.waitpid(script.pid, os.WUNTRACED)[1]), daemon=True)
            waiter.start()
            waiter.join(60.0)
            assert got and os.WIFSTOPPED(got[0]) and os.WSTOPSIG(got[0]) == signal.SIGSTOP, got
            threading.Event().wait(0.2)  # the script stands still for 200 ms of wall time
            os.kill(script.pid, signal.SIGCONT)
        assert script.stdout.readline().strip() == "done"
        assert script.wait(60) == 0
    finally:
        if script.poll() is None:
            script.kill()
            script.wait()
        stack.stop()
    assert stack.fc is not None
    m = re.search(r"fc: stopped; (.*)", stack.fc.text())
    assert m, stack.fc.text()
    counters = {k: int(v) for k, v in (kv.split("=") for kv in m.group(1).split())}
    records = [{k: v for k, v in r.items() if k != "t_us"}
               for _, _, r in read_messages(tmp_path / "sim.mcap", topics=["/sim/state"])
               if r["released"] and r["case_t_us"] <= DURATION_S * 1e6]
    return records, counters


def test_a_stalled_script_changes_nothing_in_the_plant_trajectory(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    first, _ = _flight(tmp_path / "first", stall=False, zygote=sitl_zygote)
    second, c2 = _flight(tmp_path / "stalled", stall=True, zygote=sitl_zygote)
    assert len(first) == round(DURATION_S * 500) + 1
    assert second == first  # every record from release to the end of the stream, bit for bit
    # The vehicle flew the helix (not a hold), and the stall made fc wait for the script at least once.
    xs = [r["state"][0] for r in first]
    assert max(xs) - min(xs) > 1.5
    assert c2["held_states"] >= 1


def test_a_script_that_dies_waiting_is_given_up_on_and_the_offboard_failsafe_acts(tmp_path: Path,
                                                                                  sitl_zygote: Zygote | None) -> None:
    """SIM_OF_WAIT = 1 and then silence (the script never declares it is done): fc waits COM_OF_LOSS_T of wall
    time, then answers the plant again, and the offboard-loss failsafe takes over as without SIM_OF_WAIT."""
    from fc.control.cascade import Setpoint
    from gcs_scripts.station.client import Vehicle

    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({"initial_position_m": [0.0, 0.0, 1.0], "ground": False}), encoding="utf-8")
    v = Vehicle("udpin:127.0.0.1:0")
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path, sim_port=0, gcs_bind=0, api_bind=0,
                  gcs_remote="127.0.0.1:9", api_remote=f"127.0.0.1:{v.local_port}", zygote=sitl_zygote)
    try:
        stack.start()
        v.wait_heartbeat()
        v.set_param_int("SIM_OF_WAIT", 1)
        v.fly(lambda t: Setpoint(pos=(0.0, 0.0, 1.5)), duration_s=0.5, lead_s=0.2, sync=False)  # no "done"
        end_ms = v.time_boot_ms
        v.wait_for(lambda m: m.get_type() == "STATUSTEXT" and "offboard setpoints lost" in m.text.lower(),
                   timeout_s=30.0, what="the offboard-loss failsafe")
        assert v.time_boot_ms - end_ms > 500  # simulated time went on past the stream's end (0.2 s ahead)
    finally:
        stack.stop()
        v.close()
    assert stack.fc is not None
    m = re.search(r"held_states=(\d+)", stack.fc.text())
    assert m and int(m.group(1)) >= 1
