"""QGroundControl's connect sequence against a real fc over UDP, in the order of QGC's InitialConnectStateMachine
(AUTOPILOT_VERSION, PROTOCOL_VERSION, the standard modes, the component information: COMPONENT_METADATA and its
files over MAVLink FTP, the parameters with ``_HASH_CHECK``, the mission, the geofence, the rally points), each
answer asserted; then the answers around it (COMPONENT_INFORMATION UNSUPPORTED, PROTOCOL_VERSION by
MAV_CMD_REQUEST_PROTOCOL_VERSION, AVAILABLE_MODES by index, CURRENT_MODE requested, streamed and on a mode change,
AVAILABLE_MODES_MONITOR, the ALTITUDE stream). Decoded with pymavlink's ``development`` dialect (the standard-modes
messages are not in ``common``). A step of QGC's sequence is one entry of :data:`QGC_STEPS`.

PROTOCOL_VERSION and COMPONENT_METADATA are in no dialect of this pymavlink (PROTOCOL_VERSION deprecated in
common.xml, COMPONENT_METADATA newer than it): their frames are checked by hand, the CRC with pymavlink's x25crc and
the CRC extras 217 and 182 (their definitions').
"""

from __future__ import annotations

import json
import lzma
import math
import struct
import zlib
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest
from ftp_client import FtpClient
from pymavlink.dialects.v20 import common as mavlink
from pymavlink.dialects.v20 import development
from pymavlink.generator.mavcrc import x25crc
from stack_helpers import LOITER, POSCTL, TIMEOUT_S, Station, vehicle

from fc.mavlink.telemetry import CAPABILITIES, FLIGHT_SW_VERSION
from fc.params import ALL_PARAMS, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, value_from_wire
from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
REQUEST_PROTOCOL_VERSION = mavlink.MAV_CMD_REQUEST_PROTOCOL_VERSION
PROTOCOL_VERSION_ID = 300
COMPONENT_METADATA_ID = 397
COMPONENT_INFORMATION_ID = 395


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


def _frames(raw: list[bytes], msg_id: int, crc_extra: int, fmt: str) -> list[tuple[Any, ...]]:
    """Every frame of message ``msg_id`` in the datagrams, CRC checked, its payload unpacked with ``fmt``."""
    out = []
    size = struct.calcsize(fmt)
    for data in raw:
        pos = 0
        while pos + 12 <= len(data):
            if data[pos] != 0xFD:
                pos += 1
                continue
            n = data[pos + 1]
            frame_id = int.from_bytes(data[pos + 7:pos + 10], "little")
            end = pos + 10 + n
            if frame_id == msg_id:
                crc = x25crc(data[pos + 1:end])
                crc.accumulate([crc_extra])
                assert struct.unpack_from("<H", data, end)[0] == crc.crc, f"message {msg_id} CRC"
                out.append(struct.unpack(fmt, data[pos + 10:end].ljust(size, b"\0")))
            pos = end + 2 + (13 if data[pos + 2] & 1 else 0)
    return out


def _protocol_versions(raw: list[bytes]) -> list[tuple[Any, ...]]:
    return _frames(raw, PROTOCOL_VERSION_ID, 217, "<HHH8s8s")


@dataclass
class Connect:
    """What QGC's steps share: the station, the raw datagrams it received, what the steps learnt."""

    gcs: Station
    raw: list[bytes]
    params: dict[str, Any] = field(default_factory=dict)
    metadata: dict[str, Any] = field(default_factory=dict)


def _autopilot_version(c: Connect) -> None:
    """AUTOPILOT_VERSION: PX4's capabilities of what fc serves, MAVLink FTP, the geofence and rally points among
    them."""
    gcs = c.gcs
    assert gcs.ack_result(REQUEST_MESSAGE, mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION) == mavlink.MAV_RESULT_ACCEPTED
    av = gcs.expect_type("AUTOPILOT_VERSION", timeout=TIMEOUT_S)
    assert av.capabilities == CAPABILITIES
    for cap in (mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2, mavlink.MAV_PROTOCOL_CAPABILITY_FTP,
                mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT, mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE,
                mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE, mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY):
        assert av.capabilities & cap, cap
    assert (av.flight_sw_version, av.uid) == (FLIGHT_SW_VERSION, 1)


def _protocol_version(c: Connect) -> None:
    """PROTOCOL_VERSION: MAVLink 2 in use, 1..2 supported, no hashes."""
    assert c.gcs.ack_result(REQUEST_MESSAGE, PROTOCOL_VERSION_ID) == mavlink.MAV_RESULT_ACCEPTED
    c.gcs.wait(lambda: _protocol_versions(c.raw), "PROTOCOL_VERSION")
    assert _protocol_versions(c.raw) == [(200, 100, 200, bytes(8), bytes(8))]


def _standard_modes(c: Connect) -> None:
    """AVAILABLE_MODES (all): every mode fc flies, in PX4's nav-state order (the orbit, entered by DO_ORBIT only,
    not selectable)."""
    gcs = c.gcs
    start = len(gcs.seen)
    assert gcs.ack_result(REQUEST_MESSAGE, development.MAVLINK_MSG_ID_AVAILABLE_MODES, 0.0) == \
        mavlink.MAV_RESULT_ACCEPTED
    gcs.wait(lambda: sum(m.get_type() == "AVAILABLE_MODES" for m in gcs.seen[start:]) >= 8, "8 AVAILABLE_MODES")
    modes = [m for m in gcs.seen[start:] if m.get_type() == "AVAILABLE_MODES"]
    got = [(m.number_modes, m.mode_index, m.standard_mode, m.custom_mode, m.properties, m.mode_name) for m in modes]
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


def _component_information(c: Connect) -> None:
    """COMPONENT_METADATA names the general metadata file (mftp URI, its CRC); downloaded over FTP (burst reads)
    and decoded it names the parameter metadata file, which holds every parameter of fc.params with its type,
    unit, default and range."""
    gcs = c.gcs
    before_ms = gcs.ms  # the vehicle's clock in the telemetry seen before the request
    assert gcs.ack_result(REQUEST_MESSAGE, COMPONENT_METADATA_ID) == mavlink.MAV_RESULT_ACCEPTED
    after_ms = gcs.expect_type("LOCAL_POSITION_NED", timeout=TIMEOUT_S).time_boot_ms  # sent after the reply
    gcs.wait(lambda: _frames(c.raw, COMPONENT_METADATA_ID, 182, "<II100s"), "COMPONENT_METADATA")
    ((time_boot_ms, general_crc, uri),) = _frames(c.raw, COMPONENT_METADATA_ID, 182, "<II100s")
    uri = uri.rstrip(b"\0").decode()
    assert uri == "mftp://etc/extras/component_general.json.xz" and before_ms <= time_boot_ms <= after_ms
    ftp = FtpClient(gcs)
    general_xz = ftp.download(uri.removeprefix("mftp://"))
    assert zlib.crc32(general_xz) == general_crc
    general = json.loads(lzma.decompress(general_xz))
    ((entry),) = general["metadataTypes"]
    assert general["version"] == 1 and entry["type"] == 1  # COMP_METADATA_TYPE_PARAMETER
    params_xz = ftp.download(entry["uri"].removeprefix("mftp://"))
    assert zlib.crc32(params_xz) == entry["fileCrc"]
    doc = json.loads(lzma.decompress(params_xz))
    by_name = {p["name"]: p for p in doc["parameters"]}
    assert sorted(by_name) == sorted(d.name for d in ALL_PARAMS)
    for d in ALL_PARAMS:
        p = by_name[d.name]
        assert (p["type"], p["units"], p["default"]) == ("Int32" if d.is_int else "Float", d.unit, d.default)
        assert p.get("min", -math.inf) == d.min and p.get("max", math.inf) == d.max and p["shortDesc"]
    c.metadata = by_name


def _parameters(c: Connect) -> None:
    """`_HASH_CHECK` (QGC's cache test: the hash of the defaults), then the whole list as QGC downloads it, whose
    QGC hash is the one fc sent."""
    gcs = c.gcs
    gcs.send(gcs.mav.param_request_read_encode(1, 1, b"_HASH_CHECK", -1))
    h = gcs.expect_type("PARAM_VALUE", lambda m: m.param_id == "_HASH_CHECK", timeout=TIMEOUT_S)
    assert (h.param_type, h.param_index, h.param_count) == (mavlink.MAV_PARAM_TYPE_UINT32, 65535, len(ALL_PARAMS))
    first_hash = struct.unpack("<I", struct.pack("<f", h.param_value))[0]
    gcs.send(gcs.mav.param_request_list_encode(1, 1))

    def all_params() -> bool:
        for m in gcs.seen:
            if m.get_type() == "PARAM_VALUE" and m.param_id != "_HASH_CHECK":
                c.params[m.param_id] = m
        return len(c.params) == len(ALL_PARAMS)

    gcs.wait(all_params, "the parameter list")
    assert {m.param_type for m in c.params.values()} <= {MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32}
    assert {m.param_count for m in c.params.values()} == {len(ALL_PARAMS)}
    assert first_hash == _qgc_hash(c.params)
    for name, m in c.params.items():  # the values are the defaults the metadata names
        assert value_from_wire(m.param_value, m.param_type) == pytest.approx(c.metadata[name]["default"]), name


def _download(mission_type: int) -> Callable[[Connect], None]:
    def step(c: Connect) -> None:
        gcs = c.gcs
        gcs.send(gcs.mav.mission_request_list_encode(1, 1, mission_type))
        count = gcs.expect_type("MISSION_COUNT", lambda m: m.mission_type == mission_type, timeout=TIMEOUT_S)
        assert (count.count, count.target_system, count.target_component) == (0, 255, 190)

    step.__doc__ = f"The download of mission type {mission_type}: a fresh vehicle holds none (MISSION_COUNT 0)."
    return step


_mission = _download(mavlink.MAV_MISSION_TYPE_MISSION)
_geofence = _download(mavlink.MAV_MISSION_TYPE_FENCE)
_rally_points = _download(mavlink.MAV_MISSION_TYPE_RALLY)


#: QGC's InitialConnectStateMachine, in its order.
QGC_STEPS: tuple[Callable[[Connect], None], ...] = (
    _autopilot_version, _protocol_version, _standard_modes, _component_information, _parameters, _mission,
    _geofence, _rally_points,
)


def test_qgc_connect_sequence_then_the_mode_and_altitude_answers(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        gcs: Station = v.gcs
        raw: list[bytes] = []
        ingest = gcs._ingest

        def keep(data: bytes) -> None:
            raw.append(data)
            ingest(data)

        gcs._ingest = keep  # type: ignore[method-assign]
        gcs.mav = development.MAVLink(None, 255, 190)
        gcs.mav.robust_parsing = True
        c = Connect(gcs, raw)
        for step in QGC_STEPS:
            step(c)

        # COMPONENT_INFORMATION (deprecated; QGC asks it only when COMPONENT_METADATA fails): UNSUPPORTED.
        assert gcs.ack_result(REQUEST_MESSAGE, COMPONENT_INFORMATION_ID) == mavlink.MAV_RESULT_UNSUPPORTED
        # PROTOCOL_VERSION by its own command too.
        assert gcs.ack_result(REQUEST_PROTOCOL_VERSION, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(lambda: len(_protocol_versions(raw)) >= 2, "a second PROTOCOL_VERSION")
        assert _protocol_versions(raw)[1] == (200, 100, 200, bytes(8), bytes(8))
        # AVAILABLE_MODES by index; a bad index DENIED.
        std = development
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

        # ALTITUDE (1 Hz on the GCS link): on the ground at home, 488 m AMSL, no terrain or distance sensor.
        alt = gcs.expect_type("ALTITUDE", timeout=TIMEOUT_S)
        assert alt.altitude_amsl == pytest.approx(488.0, abs=0.01)
        assert alt.altitude_monotonic == alt.altitude_amsl
        assert abs(alt.altitude_local) <= 0.01 and abs(alt.altitude_relative) <= 0.01
        assert math.isnan(alt.altitude_terrain) and math.isnan(alt.bottom_clearance)
        assert alt.time_usec > 0
