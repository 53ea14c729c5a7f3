"""What the onboard logs keep when a process is SIGKILLed mid-flight (docs/sitl.md, "Logs", says what is promised).

- fc and simlink killed: each one's log-writer child sees its pipe close, formats what was already in the pipe and
  finishes the file: sim.mcap and fc.mcap are complete (summary and footer), every record from the first to the
  last in order with no gap, and at most the killed process's unflushed buffer (``FLUSH_BYTES``) is missing at the
  end.
- A log writer killed: its process flies on (the log is given up); the file has no summary, and reads back
  without an error up to its last complete chunk, every record in order from the first.
"""

from __future__ import annotations

import math
import os
import signal
import time
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import ARM, LOITER, vehicle

from fc.log import EVENT_TOPIC, TICK_FIELDS, TICK_TOPIC
from gcs_scripts.station.zygote import Zygote
from simlink.link.fastlink import RECORD_BODY
from sitl_common.logwriter import FLUSH_BYTES
from sitl_common.mcaplog import is_complete, read_messages

pytestmark = pytest.mark.sitl

TIMEOUT_S = 60.0
TICK_US = 2000  # one fc tick record per exchange (500 Hz), armed or not
_TICK_DOUBLES = sum(n if isinstance(n, int) else 1 for _, n in TICK_FIELDS)
#: Records a killed fc can have had in its unflushed buffer (each: 13 bytes of header and the doubles).
MAX_LOST_TICKS = FLUSH_BYTES // (13 + 8 * _TICK_DOUBLES) + 1
#: The same for simlink's /sim/state records (4 head values and the body): smaller, so more of them fit.
MAX_LOST_STATES = FLUSH_BYTES // (13 + 8 * (4 + RECORD_BODY)) + 1


def _writers(pid: int) -> list[int]:
    """The log-writer children of ``pid`` (forked: they run its command line; or exec'd ones)."""
    out = []
    for entry in os.listdir("/proc"):
        if not entry.isdigit():
            continue
        try:
            stat = Path(f"/proc/{entry}/stat").read_text()
            cmd = Path(f"/proc/{entry}/cmdline").read_bytes()
        except OSError:
            continue
        ppid = int(stat.rsplit(")", 1)[1].split()[1])
        if ppid == pid and (b"sitl_common.logwriter" in cmd or cmd == Path(f"/proc/{pid}/cmdline").read_bytes()):
            out.append(int(entry))
    return out


def _wait(pred, what: str) -> None:  # type: ignore[no-untyped-def]
    deadline = time.monotonic() + TIMEOUT_S
    while not pred():
        assert time.monotonic() < deadline, f"timed out waiting for {what}"
        time.sleep(0.05)  # polling a file for a condition, with a deadline


def _ticks_us(path: Path) -> np.ndarray:
    return np.array([r["t_us"] for _, _, r in read_messages(path, [TICK_TOPIC])], dtype=np.int64)


def _states_us(path: Path) -> np.ndarray:
    return np.array([r["t_us"] for _, _, r in read_messages(path, ["/sim/state"])], dtype=np.int64)


def _fly_up(v) -> int:  # type: ignore[no-untyped-def]
    """Arm, take off; return the vehicle time (us) the station has seen once it is 1 m up."""
    gcs = v.gcs
    nan = math.nan
    assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    # 2.5 m above home (488 m AMSL): MIS_TAKEOFF_ALT, the least takeoff altitude (a lower one is raised to it).
    assert gcs.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 490.5) == \
        mavlink.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: gcs.altitude() > 1.0, "1 m up")
    return gcs.ms * 1000


def test_sigkill_of_fc_and_simlink_mid_flight_leaves_complete_logs(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        seen_us = _fly_up(v)
        fc, sim = v.stack.fc, v.stack.sim
        assert fc is not None and sim is not None
        writers = _writers(fc.proc.pid) + _writers(sim.proc.pid)
        assert len(writers) == 2
        for child in (fc, sim):
            child.proc.send_signal(signal.SIGKILL)
            child.proc.wait(timeout=TIMEOUT_S)
        _wait(lambda: is_complete(tmp_path / "fc.mcap") and is_complete(tmp_path / "sim.mcap"),
              "both writers to finish their files")
    ticks = _ticks_us(tmp_path / "fc.mcap")
    states = _states_us(tmp_path / "sim.mcap")
    # Every record from the first on, none missing in between.
    assert ticks[0] == 0 and np.all(np.diff(ticks) == TICK_US)
    assert np.all(np.diff(states) > 0)
    assert len(np.unique(np.diff(states))) == 1
    # Up to the kill, but for at most the unflushed buffer.
    assert ticks[-1] >= seen_us - MAX_LOST_TICKS * TICK_US
    assert states[-1] >= ticks[-1] - MAX_LOST_STATES * TICK_US
    events = [r["event"] for _, _, r in read_messages(tmp_path / "fc.mcap", [EVENT_TOPIC])]
    assert "arm" in events and "counters" not in events  # the exit line's counters need an orderly stop


def test_sigkill_of_the_fc_log_writer_mid_flight(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        gcs = v.gcs
        seen_us = _fly_up(v)
        fc = v.stack.fc
        assert fc is not None
        (writer,) = _writers(fc.proc.pid)
        # The writer runs behind (niced, a 1 MB pipe): kill it once it has 500 records on disk.
        on_disk: list[int] = []
        fc_mcap = tmp_path / "fc.mcap"  # created by the writer child once it runs: none on disk until then
        _wait(lambda: on_disk.append(len(_ticks_us(fc_mcap)) if fc_mcap.exists() else 0) or on_disk[-1] >= 500,
              "500 tick records on disk")
        os.kill(writer, signal.SIGKILL)
        gcs.drain()  # the vehicle's time now: at or after the kill
        killed_us = gcs.ms * 1000
        # fc flies on: the takeoff completes and telemetry keeps coming.
        gcs.wait(gcs.mode_is(LOITER, armed=True), "the takeoff to complete")
        gcs.run_for(1.0)
        assert gcs.altitude() == pytest.approx(2.5, abs=0.2)  # holding at the takeoff altitude
        assert v.stack.alive()
        codes = v.stack.stop()
    assert codes["fc"] == 0 and codes["simlink"] == 0
    fc_log, sim_log = tmp_path / "fc.mcap", tmp_path / "sim.mcap"
    assert not is_complete(fc_log) and is_complete(sim_log)
    ticks = _ticks_us(fc_log)  # no error: read up to the cut
    assert len(ticks) >= on_disk[-1] and ticks[0] == 0 and np.all(np.diff(ticks) == TICK_US)  # what was on disk
    assert ticks[-1] <= killed_us  # nothing after the writer's death
    assert seen_us > 0 and _states_us(sim_log)[-1] >= killed_us + 1_000_000  # simlink's log goes on to the end
