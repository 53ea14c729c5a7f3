"""The connect-sequence answers a GCS (QGroundControl) asks PX4 for, from a real fc over UDP, decoded with
pymavlink (its ``development`` dialect: the standard-modes messages are not in ``common``): AUTOPILOT_VERSION's
capabilities, PROTOCOL_VERSION (REQUEST_MESSAGE and MAV_CMD_REQUEST_PROTOCOL_VERSION), AVAILABLE_MODES (all and
one), CURRENT_MODE (requested, streamed and on a mode change), AVAILABLE_MODES_MONITOR, the `_HASH_CHECK`
PARAM_VALUE (equal to the hash QGC computes over the list it downloaded), the ALTITUDE stream.

PROTOCOL_VERSION is in no dialect of this pymavlink (deprecated in common.xml): its frame is checked by hand, the
CRC with pymavlink's x25crc and CRC extra 217 (the message's last definition).
"""

from __future__ import annotations

import math
import struct
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development
from pymavlink.generator.mavcrc import x25crc
from stack_helpers import LOITER, POSCTL, TIMEOUT_S, Station, vehicle

from fc.mavlink.telemetry import CAPABILITIES
from fc.params import ALL_PARAMS, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32

pytestmark = pytest.mark.sitl

REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
REQUEST_PROTOCOL_VERSION = mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION
PROTOCOL_VERSION_ID = 300


def _crc32_part(data: bytes, crc: int) -> int:
    """NuttX's crc32part bit by bit (QGC's QGC::crc32): reflected polynomial 0xEDB88320, no inversions."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
    return crc


def _qgc_hash(params: dict[str, Any]) -> int:
    """QGC's ParameterManager cache hash: names in QMap (sorted) order, each name then its value's 4 bytes."""
    crc = 0
    for name in sorted(params):
        m = params[name]
        raw = struct.pack("<f", m.param_value)  # the wire's 4 bytes (INT32 bytewise)
        crc = _crc32_part(name.encode("ascii"), crc)
        crc = _crc32_part(raw, crc)
    return crc


def _protocol_versions(raw: list[bytes]) -> list[tuple[int, int, int, bytes, bytes]]:
    """Every PROTOCOL_VERSION frame in the datagrams, CRC checked."""
    out = []
    for data in raw:
        pos = 0
        while pos + 12 <= len(data):
            if data[pos] != 0xFD:
                pos += 1
                continue
            n = data[pos + 1]
            msg_id = int.from_bytes(data[pos + 7:pos + 10], "little")
            end = pos + 10 + n
            if msg_id == PROTOCOL_VERSION_ID:
                crc = x25crc(data[pos + 1:end])
                crc.accumulate([217])
                assert struct.unpack_from("<H", data, end)[0] == crc.crc, "PROTOCOL_VERSION CRC"
                payload = data[pos + 10:end].ljust(22, b"\0")
                out.append(struct.unpack("<HHH8s8s", payload))
            pos = end + 2 + (13 if data[pos + 2] & 1 else 0)
    return out


def test_connect_sequence_answers(tmp_path: Path) -> None:
    with vehicle(tmp_path) as v:
        gcs: Station = v.gcs
        raw: list[bytes] = []
        ingest = gcs._ingest

        def keep(data: bytes) -> None:
            raw.append(data)
            ingest(data)

        gcs._ingest = keep  # type: ignore[method-assign]
        gcs.mav = development.MAVLink(None, 255, 190)
        gcs.mav.robust_parsing = True

        # AUTOPILOT_VERSION: MISSION_FENCE and MISSION_RALLY (fc.fence), no FTP (not served: QGC would use it).
        assert gcs.ack_result(REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mavlink.MAV_RESULT_ACCEPTED
        av = gcs.expect_type("AUTOPILOT_VERSION", timeout=TIMEOUT_S)
        assert av.capabilities == CAPABILITIES
        assert not av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_FTP
        for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
            assert av.capabilities & cap
        assert av.capabilities & mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2

        # PROTOCOL_VERSION, both ways of asking: MAVLink 2 in use, 1..2 supported, no hashes.
        assert gcs.ack_result(REQUEST_MESSAGE, PROTOCOL_VERSION_ID) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(REQUEST_PROTOCOL_VERSION, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(lambda: len(_protocol_versions(raw)) >= 2, "two PROTOCOL_VERSION")
        assert _protocol_versions(raw) == [(200, 100, 200, bytes(8), bytes(8))] * 2

        # AVAILABLE_MODES: every mode fc flies, in PX4's nav-state order (the orbit, entered by DO_ORBIT only, not
        # selectable), then one by index; a bad index DENIED.
        start = len(gcs.seen)
        assert gcs.ack_result(REQUEST_MESSAGE, development.MAVLINK_MSG_ID_AVAILABLE_MODES, 0.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(lambda: sum(m.get_type() == "AVAILABLE_MODES" for m in gcs.seen[start:]) >= 8, "8 AVAILABLE_MODES")
        modes = [m for m in gcs.seen[start:] if m.get_type() == "AVAILABLE_MODES"]
        got = [(m.number_modes, m.mode_index, m.standard_mode, m.custom_mode, m.properties, m.mode_name)
               for m in modes]
        std = development
        assert got == [
            (8, 1, std.MAV_STANDARD_MODE_POSITION_HOLD, POSCTL, 0, ""),
            (8, 2, std.MAV_STANDARD_MODE_MISSION, 4 << 16 | 4 << 24, 0, ""),
            (8, 3, std.MAV_STANDARD_MODE_NON_STANDARD, LOITER, 0, "Hold"),
            (8, 4, std.MAV_STANDARD_MODE_SAFE_RECOVERY, 4 << 16 | 5 << 24, 0, ""),
            (8, 5, std.MAV_STANDARD_MODE_NON_STANDARD, 6 << 16, std.MAV_MODE_PROPERTY_ADVANCED, "Offboard"),
            (8, 6, std.MAV_STANDARD_MODE_TAKEOFF, 4 << 16 | 2 << 24, 0, ""),
            (8, 7, std.MAV_STANDARD_MODE_LAND, 4 << 16 | 6 << 24, 0, ""),
            (8, 8, std.MAV_STANDARD_MODE_ORBIT, 3 << 16 | 1 << 24, std.MAV_MODE_PROPERTY_NOT_USER_SELECTABLE, ""),
        ]
        assert gcs.ack_result(REQUEST_MESSAGE, std.MAVLINK_MSG_ID_AVAILABLE_MODES, 3.0) == mavlink.MAV_RESULT_ACCEPTED
        one = gcs.expect_type("AVAILABLE_MODES", timeout=TIMEOUT_S)
        assert (one.mode_index, one.custom_mode, one.mode_name) == (3, LOITER, "Hold")
        assert gcs.ack_result(REQUEST_MESSAGE, std.MAVLINK_MSG_ID_AVAILABLE_MODES, 9.0) == mavlink.MAV_RESULT_DENIED

        # CURRENT_MODE requested (the boot mode, AUTO.LOITER: no standard mode), AVAILABLE_MODES_MONITOR (seq 0).
        assert gcs.ack_result(REQUEST_MESSAGE, std.MAVLINK_MSG_ID_CURRENT_MODE) == mavlink.MAV_RESULT_ACCEPTED
        cur = gcs.expect_type("CURRENT_MODE", timeout=TIMEOUT_S)
        assert (cur.standard_mode, cur.custom_mode, cur.intended_custom_mode) == (0, LOITER, LOITER)
        assert gcs.ack_result(REQUEST_MESSAGE, std.MAVLINK_MSG_ID_AVAILABLE_MODES_MONITOR) == \
            mavlink.MAV_RESULT_ACCEPTED
        assert gcs.expect_type("AVAILABLE_MODES_MONITOR", timeout=TIMEOUT_S).seq == 0
        # A mode change: CURRENT_MODE at once with the new mode (and streamed at 0.5 Hz).
        assert gcs.ack_result(mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 3.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        cur = gcs.expect_type("CURRENT_MODE", lambda m: m.custom_mode == POSCTL, timeout=TIMEOUT_S)
        assert (cur.standard_mode, cur.intended_custom_mode) == (std.MAV_STANDARD_MODE_POSITION_HOLD, POSCTL)

        # _HASH_CHECK: download the list as QGC does, then read the hash: it is QGC's hash of that list.
        gcs.send(gcs.mav.param_request_list_encode(1, 1))
        params: dict[str, Any] = {}

        def all_params() -> bool:
            for m in gcs.seen:
                if m.get_type() == "PARAM_VALUE" and m.param_id != "_HASH_CHECK":
                    params[m.param_id] = m
            return len(params) == len(ALL_PARAMS)

        gcs.wait(all_params, "the parameter list")
        assert {m.param_type for m in params.values()} <= {MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32}
        gcs.send(gcs.mav.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
        h = gcs.expect_type("PARAM_VALUE", lambda m: m.param_id == "_HASH_CHECK", timeout=TIMEOUT_S)
        assert (h.param_type, h.param_index, h.param_count) == (mavlink.MAV_PARAM_TYPE_UINT32, 65535, len(ALL_PARAMS))
        assert struct.unpack("<I", struct.pack("<f", h.param_value))[0] == _qgc_hash(params)

        # ALTITUDE (1 Hz on the GCS link): on the ground at home, 488 m AMSL, no terrain or distance sensor.
        alt = gcs.expect_type("ALTITUDE", timeout=TIMEOUT_S)
        assert alt.altitude_amsl == pytest.approx(488.0, abs=0.01)
        assert alt.altitude_monotonic == alt.altitude_amsl
        assert abs(alt.altitude_local) <= 0.01 and abs(alt.altitude_relative) <= 0.01
        assert math.isnan(alt.altitude_terrain) and math.isnan(alt.bottom_clearance)
        assert alt.time_usec > 0
