"""Hostile input on every fc port while the vehicle holds a hover through the real stack.

Random bytes (numpy's seeded generator), frames with a bad CRC, truncated frames, unknown message ids, well-formed
frames with NaN fields, and floods go to the GCS port, the API port and fc's plant port (from a stranger's
address: fc drops them without breaking the lockstep with simlink). fc must keep flying the hold, count what it
dropped (its exit counters line), and lose no log data: ``fc.mcap`` has a ``/fc/tick`` record for every armed
exchange.
"""

from __future__ import annotations

import itertools
import math
import re
import socket
import struct
from pathlib import Path

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import ARM, LOITER, Station, vehicle

from gcs_scripts.station.zygote import Zygote
from mavlean.crc import crc16
from sitl_common.mcaplog import read_messages

pytestmark = pytest.mark.sitl

HOLD_TOL_M = 0.05
ROUNDS = 60


def _unknown_id_frame(seq: int) -> bytes:
    """A well-formed MAVLink 2 frame with message id 0xABCDEF (in no dialect; its CRC cannot be checked)."""
    payload = b"\x01\x02\x03\x04"
    header = struct.pack("<BBBBBBB", 0xFD, len(payload), 0, 0, seq & 0xFF, 255, 190) + (0xABCDEF).to_bytes(3, "little")
    crc = crc16(header[1:] + payload)
    return header + payload + struct.pack("<H", crc)


def _hostile_datagrams(mav: mavlink.MAVLink, rng: np.random.Generator) -> list[bytes]:
    nan, inf = math.nan, math.inf
    good = [
        mav.command_long_encode(1, 1, ARM, 0, nan, nan, nan, nan, nan, nan, nan).pack(mav),
        mav.command_long_encode(1, 1, mavlink.MAV_CMD_DO_SET_MODE, 0, nan, inf, -1e30, 0, 0, 0, 0).pack(mav),
        mav.command_long_encode(1, 1, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, nan, nan, 0, 0, 0, 0, 0).pack(mav),
        mav.command_long_encode(99, 1, ARM, 0, 0, 21196, 0, 0, 0, 0, 0).pack(mav),  # a forced disarm, not for us
        mav.set_position_target_local_ned_encode(0, 1, 1, 1, 0, nan, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.set_position_target_local_ned_encode(0, 1, 1, 99, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0).pack(mav),
        mav.set_attitude_target_encode(0, 1, 1, 0, [nan, 0, 0, 0], 0, 0, 0, nan).pack(mav),
        mav.set_mode_encode(1, 0xFF, 0xFFFFFFFF).pack(mav),
        mav.timesync_encode(0, -1).pack(mav),
        mav.param_set_encode(1, 1, b"NO_SUCH_PARAM", nan, 9).pack(mav),
    ]
    out: list[bytes] = []
    for frame in good:
        out.append(frame)
        out.append(frame[:-1] + bytes([frame[-1] ^ 0xFF]))  # bad CRC
        out.append(frame[: len(frame) // 2])  # truncated
    out.append(_unknown_id_frame(1))
    out.append(b"".join(good))  # many frames in one datagram
    for n in (1, 2, 10, 280, 1500, 8000):
        out.append(rng.integers(0, 256, n, dtype=np.uint8).tobytes())
    out.append(b"\xfd" * 600)
    out.append(b"\xfe\xff" + bytes(300))
    return out


def _plant_port(text: str) -> int:
    m = re.search(r"flight controller at 127\.0\.0\.1:(\d+)", text)
    assert m, text
    return int(m.group(1))


def _udp_drops(port: int) -> int:
    """Datagrams the kernel dropped for the UDP socket bound to ``port`` (a full receive buffer), from /proc."""
    total = 0
    for line in Path("/proc/net/udp").read_text().splitlines()[1:]:
        fields = line.split()
        if int(fields[1].split(":")[1], 16) == port:
            total += int(fields[-1])
    return total


def _counters(text: str) -> dict[str, int]:
    line = next(ln for ln in text.splitlines() if ln.startswith("fc: stopped;"))
    return {k: int(v) for k, v in re.findall(r"(\w+)=(-?\d+)", line)}


def test_fc_keeps_holding_counts_the_garbage_and_logs_every_exchange(tmp_path: Path,
                                                                     sitl_zygote: Zygote | None) -> None:
    rng = np.random.default_rng(20240611)
    with vehicle(tmp_path, ground=True, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        nan = math.nan
        assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 490.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        api.wait(api.mode_is(LOITER, armed=True), "the hold after the takeoff")
        api.run_for(6.0)  # settled in the hold
        hold = api.last("LOCAL_POSITION_NED")
        hold_xyz = (hold.x, hold.y, hold.z)
        plant_addr = ("127.0.0.1", _plant_port(v.stack.sim.text()))  # type: ignore[union-attr]
        attacker = Station(system_id=66)
        stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        worst = 0.0
        try:
            junk = _hostile_datagrams(attacker.mav, rng)
            targets = [gcs.fc_addr, api.fc_addr, plant_addr]
            for r in range(ROUNDS):
                for data in junk:
                    for addr in targets:
                        stranger.sendto(data, addr)
                    gcs.send_raw(data)  # from a known peer too
                for _ in range(20):  # a flood of random datagrams
                    blob = rng.integers(0, 256, int(rng.integers(1, 300)), dtype=np.uint8).tobytes()
                    stranger.sendto(blob, targets[r % 3])
                api.run_for(0.05)
                lpos = api.last("LOCAL_POSITION_NED")
                worst = max(worst, math.dist((lpos.x, lpos.y, lpos.z), hold_xyz))
        finally:
            stranger.close()
            attacker.sock.close()
        api.run_for(1.0)
        lpos = api.last("LOCAL_POSITION_NED")
        assert worst <= HOLD_TOL_M and math.dist((lpos.x, lpos.y, lpos.z), hold_xyz) <= HOLD_TOL_M
        assert api.mode_is(LOITER, armed=True)()  # nothing the junk said changed the mode or disarmed it
        plant_drops = _udp_drops(plant_addr[1])  # what the flood overflowed never reached fc
        stack = v.stack
    codes = stack.stop()
    assert codes == {"fc": 0, "simlink": 0}
    assert stack.fc is not None
    text = stack.fc.text()
    assert "internal error" not in text
    c = _counters(text)
    for link in ("gcs", "api"):
        assert c[f"{link}_bad_crc"] >= ROUNDS and c[f"{link}_unknown_id"] >= ROUNDS, c
        assert c[f"{link}_garbage_bytes"] > 0 and c[f"{link}_malformed"] > 0, c
    # Every stranger's datagram on the plant port is counted by fc and dropped unparsed, unless the kernel
    # dropped it first (a flood overflows the receive buffer; UDP promises no delivery).
    assert c["foreign"] + plant_drops >= ROUNDS * len(junk), (c, plant_drops)
    assert c["setpoints_refused"] >= ROUNDS and c["attitude_setpoints_refused"] >= ROUNDS, c
    assert c["not_for_us"] >= ROUNDS and c["internal_errors"] == 0
    events = [r for _, _, r in read_messages(v.log_dir / "fc.mcap", ["/fc/event"]) if r["event"] == "counters"]
    assert len(events) == 1 and events[0]["gcs_bad_crc"] == c["gcs_bad_crc"]  # the same counters in the log
    # No log data lost: one /fc/tick per armed exchange, contiguous, covering every released plant state.
    armed = [r["t_us"] for _, _, r in read_messages(v.log_dir / "fc.mcap", ["/fc/tick"]) if r["armed"]]
    assert armed and all(b - a == 2000 for a, b in itertools.pairwise(armed))
    released = [r["t_us"] for _, _, r in read_messages(v.log_dir / "sim.mcap", ["/sim/state"]) if r["released"]]
    assert set(released) <= set(armed) and len(released) >= len(armed) - 1
