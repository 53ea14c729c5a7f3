"""The plant link through an impairing relay (drop 5 %, duplicate 2 %, reorder 2 % of the datagrams each way,
seeded): the real fc and simlink at --speed max fly the same plant trajectory, bit for bit, as without the relay;
the losses are recovered by resends (simlink) answered from fc's cache (its ``repeats``). The wall-time cost of
the losses is measured by ``bench/bench_stack.py --lossy``, not here."""

from __future__ import annotations

import re
import socket
from pathlib import Path
from typing import Any

import pytest
import yaml
from relay import ImpairingRelay

from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

HOLD_S = 1.2  # case time compared
# The adaptive resend timeout's ceiling (wall ms; 20 ms by default): high enough that round trips on a loaded
# machine (a few ms, spikes of tens) keep the adaptive timeout below it, so the last assertion shows that it
# adapted and not how busy the machine was.
CEILING_MS = 1000.0


def _free_port() -> int:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


def _counters(text: str, prefix: str) -> dict[str, int]:
    m = re.search(prefix + r"(.*)", text)
    assert m, text
    return {k: int(v) for k, v in (kv.split("=") for kv in m.group(1).split() if "=" in kv)}


def _flight(tmp_path: Path, *, lossy: bool,
            zygote: Zygote | None = None) -> tuple[list[Any], dict[str, int], dict[str, int], Any]:
    """Armed in AUTO.LOITER at 2 m, a vertical gust at 0.3-0.6 s case time: the plant's records from release to
    HOLD_S (every input after arming is the plant's and fc's own, so the trajectory is a function of the link)."""
    tmp_path.mkdir(parents=True, exist_ok=True)
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text(yaml.safe_dump({
        "initial_position_m": [0.0, 0.0, 2.0], "ground": False,
        "disturbance": [{"kind": "pulse", "channel": "z", "start_s": 0.3, "end_s": 0.6, "amplitude": 2.0}],
    }), encoding="utf-8")
    sim_config = tmp_path / "sim.yaml"
    sim_config.write_text(yaml.safe_dump({"link": {"resend_timeout_ms": CEILING_MS}}), encoding="utf-8")
    sim_port = _free_port()
    relay = ImpairingRelay(("127.0.0.1", sim_port), seed=10) if lossy else None
    extra = ["--sim", f"127.0.0.1:{relay.port}"] if relay is not None else []
    client = Vehicle("udpin:127.0.0.1:0")
    stack = Stack(speed="max", scenario=scenario, sim_config=sim_config, log_dir=tmp_path, sim_port=sim_port,
                  gcs_bind=0, api_bind=0, gcs_remote="127.0.0.1:9", api_remote=f"127.0.0.1:{client.local_port}",
                  extra_fc_args=extra, zygote=zygote)
    try:
        stack.start()
        client.wait_heartbeat()
        client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=30.0, what="position")
        client.arm()
        client.wait_for(lambda m: (client.case_time_s() or 0.0) > HOLD_S + 0.1, timeout_s=60.0, what="case time")
    finally:
        stack.stop()
        client.close()
        if relay is not None:
            relay.close()
    assert stack.sim is not None and stack.fc is not None
    sim_c = _counters(stack.sim.text(), r"simlink: exchanges=")
    fc_c = _counters(stack.fc.text(), r"fc: stopped; ")
    # From the release on, in case time (the arm instant's absolute time depends on when the command came).
    records = [{k: v for k, v in r.items() if k != "t_us"}
               for _, _, r in read_messages(tmp_path / "sim.mcap", topics=["/sim/state"])
               if r["released"] and r["case_t_us"] <= HOLD_S * 1e6]
    return records, sim_c, fc_c, relay


def test_lossy_plant_link_flies_the_lossless_trajectory_bit_for_bit(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    clean, clean_sim, _, _ = _flight(tmp_path / "clean", lossy=False, zygote=sitl_zygote)
    lossy, lossy_sim, lossy_fc, relay = _flight(tmp_path / "lossy", lossy=True, zygote=sitl_zygote)
    assert len(clean) == round(HOLD_S * 500) + 1 and clean[-1]["case_t_us"] == HOLD_S * 1e6
    assert any(r["d"][2] == 2.0 for r in clean) and abs(clean[-1]["state"][2] - 2.0) > 1e-4  # the gust moved it
    assert lossy == clean  # state, disturbance, controls received and applied: every record, bit for bit
    for d in (relay.up, relay.down):
        assert d.counts["dropped"] > 0.03 * d.counts["in"] and d.counts["duplicated"] > 0 and d.counts["reordered"] > 0
    # Every state or reply dropped costs a resend (the lossless flight has a few too: an exchange slower than the
    # adaptive timeout, answered again from fc's cache); fc answers the resent states from its cache.
    assert lossy_sim["resends"] >= clean_sim["resends"] + relay.up.counts["dropped"] // 2
    assert lossy_fc["repeats"] > 0
    assert lossy_sim["duplicate"] + lossy_sim["stale"] > 0  # duplicated / late replies counted and ignored
    # The adaptive resend timeout started at the ceiling and came down from it (RFC 6298 from the round trips).
    assert lossy_sim["rto_us"] < CEILING_MS * 1e3 / 10
