"""The client's lean receive path (gcs_scripts.station.receive) against mavutil.recv_match on the same datagrams.

Every datagram is sent to the client under test and to a plain mavutil ``udpin`` connection; what the client
hands out must equal what ``recv_match`` returns there, message for message (type, header, every field, the
CRC), and the connection's bookkeeping must match.
"""

from __future__ import annotations

import socket
import struct
import sys
from typing import Any

import pytest
from pymavlink import mavutil

from fc.health import sys_status_sensors
from fc.mavlink.telemetry import Outbox
from gcs_scripts.station.client import Vehicle
from mavlean import get_layout
from mavlean.crc import crc16

# SYS_STATUS's masks of a healthy armed vehicle (fc.health).
HEALTHY = sys_status_sensors(state_seen=True, plant_up=True, gps_present=True, gps_ok=True, battery_ok=True,
                             can_arm=True)

mavlink = mavutil.mavlink


class Pair:
    """The client and a reference mavutil connection, fed the same datagrams."""

    def __init__(self) -> None:
        self.v = Vehicle("udpin:127.0.0.1:0")
        self.ref = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=245, source_component=190,
                                              robust_parsing=True)
        self.tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.tx.bind(("127.0.0.1", 0))
        assert self.v.receiver is not None

    def send(self, data: bytes, timeout_s: float = 2.0) -> tuple[list[Any], list[Any]]:
        """``data`` to both; (the client's messages, the reference's)."""
        self.tx.sendto(data, ("127.0.0.1", self.v.local_port))
        self.tx.sendto(data, ("127.0.0.1", self.ref.port.getsockname()[1]))
        got = []
        msg = self.v.recv(timeout_s)
        while msg is not None:
            got.append(msg)
            msg = self.v.recv(0.0) if self.v._queue else None
        want = []
        msg = self.ref.recv_match(blocking=True, timeout=timeout_s)
        while msg is not None:
            want.append(msg)
            msg = self.ref.recv_match(blocking=False)
        return got, want

    def close(self) -> None:
        self.v.close()
        self.ref.close()
        self.tx.close()


@pytest.fixture
def pair() -> Any:
    p = Pair()
    p.send(Outbox(1).heartbeat(base_mode=0, custom_mode=0, system_status=3))  # mavutil's first datagram
    yield p
    p.close()


def same(a: Any, b: Any) -> bool:
    header = (a.get_type(), a.get_msgId(), a.get_srcSystem(), a.get_srcComponent(), a.get_seq())
    return header == (b.get_type(), b.get_msgId(), b.get_srcSystem(), b.get_srcComponent(), b.get_seq()) \
        and a.to_dict() == b.to_dict() and a == b and a.get_crc() == b.get_crc() \
        and bytes(a.get_msgbuf()) == bytes(b.get_msgbuf())


def telemetry(ob: Outbox, ms: int) -> list[bytes]:
    """One frame of each message fc's telemetry sends (finite values: NaN != NaN)."""
    v3 = (0.25, -1.5, 3.0)
    return [
        ob.heartbeat(base_mode=129, custom_mode=6 << 16, system_status=4),
        ob.attitude(ms, (0.1, -0.2, 0.3), (0.01, 0.02, -0.03)),
        ob.local_position_ned(ms, (1.0, 2.0, -3.0), v3),
        ob.global_position_int(ms, (47.39, 8.54, 490.0), 2.0, v3, 0.7),
        ob.attitude_quaternion(ms, (0.9, 0.1, 0.2, 0.3), v3),
        ob.position_target_local_ned(ms, v3, v3, v3, 0.4, 0.0),
        ob.attitude_target(ms, (1.0, 0.0, 0.0, 0.0), 0.45),
        ob.sys_status(HEALTHY, errors_comm=2, battery=(16.5, 3.2, 0.8)),
        ob.extended_sys_state(2),
        ob.home_position(ms * 1000, (0.0, 0.0, 0.0), (47.39, 8.54, 488.0)),
        ob.estimator_status(ms * 1000, True),
        ob.system_time(1_700_000_000_000_000, ms),
        ob.debug_vect("ESO_DXYZ", ms * 1000, v3),
        ob.gps_raw_int(ms * 1000, (47.39, 8.54, 490.0), v3),
        ob.gps_global_origin(ms * 1000, (47.39, 8.54, 488.0)),
        ob.vfr_hud(v3, 0.7, 0.5, 490.0),
        ob.battery_status(voltage_v=16.4, current_a=3.0, used_mah=120.0, remaining=0.8, n_cells=4, charge_state=1),
        ob.message("MISSION_CURRENT", {"seq": 1, "total": 3, "mission_state": 3, "mission_mode": 1}),
        ob.named_value_int(ms, "CASE_T0", 1234),
        ob.statustext(6, "fc: armed"),
        ob.command_ack(400, 0, 245, 190),
        ob.autopilot_version(8192, 1),
        ob.timesync(0, 5),
    ]


def test_every_telemetry_message_equals_recv_match_s_and_streams_stay_undecoded(pair: Pair) -> None:
    ob = Outbox(1)
    frames = telemetry(ob, 12_340)
    got, want = pair.send(b"".join(frames))  # one datagram, as fc sends the streams due at one tick
    assert len(got) == len(want) == len(frames)
    rx = pair.v.receiver
    assert rx is not None and rx.lean_datagrams == 1
    # Streamed messages arrive undecoded; the client's clock was read from ATTITUDE's frame.
    att = pair.v.last["ATTITUDE"]
    dialect = sys.modules[type(pair.v.conn.mav).__module__]  # mavutil's, after its first datagram (MAVLink 2)
    assert isinstance(att, dialect.MAVLink_attitude_message) and not att.decoded()
    assert pair.v.time_boot_ms == 12_340 and not att.decoded()
    assert pair.v.case_t0_ms == 1234 and pair.v.statustext == ["fc: armed"]  # decoded on arrival
    for a, b in zip(got, want, strict=True):
        assert same(a, b), (a, b)
    assert att.decoded() and att.roll == pytest.approx(0.1)
    # Values read before any other access decode too (the first access is a field).
    got, want = pair.send(b"".join(telemetry(ob, 99)))
    assert [round(m.x, 6) for m in got if m.get_type() == "LOCAL_POSITION_NED"] == [1.0]
    for a, b in zip(got, want, strict=True):
        assert same(a, b)
    # mavutil's bookkeeping is the reference's.
    c, r = pair.v.conn, pair.ref
    assert (c.mav_count, c.mav_loss, c.uptime, c.mav.total_packets_received, c.mav.total_bytes_received) == \
        (r.mav_count, r.mav_loss, r.uptime, r.mav.total_packets_received, r.mav.total_bytes_received)
    assert c.messages["ATTITUDE"] is got[1] and sorted(c.messages) == sorted(r.messages)
    assert "DEBUG_VECT[ESO_DXYZ]" in c.messages and "BATTERY_STATUS[0]" in c.messages  # instance-keyed
    assert not c.messages["DEBUG_VECT[ESO_DXYZ]"].decoded()  # its name was read from the frame
    assert all(same(c.messages[k], r.messages[k]) for k in r.messages if k != "MAV")  # HOME: the GPS fix
    assert c.messages["HOME"].get_type() == "GPS_RAW_INT"


def test_truncated_payloads_and_a_sequence_gap_are_read_as_mavutil_reads_them(pair: Pair) -> None:
    ob = Outbox(1)
    zero = ob.attitude(0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))  # MAVLink 2 truncation: a one-byte payload
    short = ob.local_position_ned(7, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    assert zero[1] == 1 and short[1] == 1
    ob.encoder.seq = ob.encoder.seq + 5  # five frames lost
    gap = ob.attitude(300, (0.5, 0.0, 0.0), (0.0, 0.0, 0.0))
    got, want = pair.send(zero + short + gap)
    assert [m.time_boot_ms for m in got] == [0, 7, 300]
    for a, b in zip(got, want, strict=True):
        assert same(a, b)
    # 255 for the sequence starting over after the fixture's HEARTBEAT (seq 0 again), 5 for the gap.
    assert pair.v.conn.mav_loss == pair.ref.mav_loss == 255 + 5
    assert pair.v.conn.uptime == pair.ref.uptime == 0.3


def test_damaged_v1_signed_and_partial_datagrams_take_mavutil_s_path(pair: Pair) -> None:
    ob = Outbox(1)
    rx = pair.v.receiver
    assert rx is not None
    good = ob.attitude(50, (0.1, 0.2, 0.3), (0.0, 0.0, 0.0))
    bad = bytearray(ob.local_position_ned(50, (1.0, 2.0, 3.0), (0.0, 0.0, 0.0)))
    bad[12] ^= 0xFF  # a payload byte: the CRC fails
    v1 = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(_v1_mav())
    signed = bytearray(ob.attitude(60, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0)))
    signed[2] = 1  # the "signed" flag, with a (meaningless) signature block and the CRC made to match
    body = bytes(signed[1:-2])
    signed[-2:] = struct.pack("<H", _crc_extra(crc16(body), get_layout("ATTITUDE").crc_extra))
    signed += bytes(13)
    unknown = _frame_with_id(1, 42_000, b"\x01\x02")  # no such message in any dialect
    cases = [b"\x00garbage" + good, good + bytes(bad), v1, bytes(signed), unknown + good]
    for data in cases:
        before = rx.general_datagrams
        got, want = pair.send(data)
        assert rx.general_datagrams == before + 1, data
        assert len(got) == len(want) and all(same(a, b) or a.get_type() == b.get_type() == "BAD_DATA"
                                             for a, b in zip(got, want, strict=True)), (got, want)
    # A frame cut in two datagrams: pymavlink joins them; the client reads the second through it too.
    frame = ob.attitude(70, (0.3, 0.2, 0.1), (0.0, 0.0, 0.0))
    before = rx.general_datagrams
    first = pair.send(frame[:20], timeout_s=0.1)
    second = pair.send(frame[20:])
    assert rx.general_datagrams == before + 2
    assert [len(first[0]), len(first[1])] == [0, 0]
    assert len(second[0]) == len(second[1]) == 1 and same(second[0][0], second[1][0])
    assert pair.v.time_boot_ms == 70
    # Then the lean path again.
    lean = rx.lean_datagrams
    got, want = pair.send(good)
    assert rx.lean_datagrams == lean + 1 and same(got[0], want[0])
    c, r = pair.v.conn, pair.ref
    assert (c.mav_count, c.mav_loss, c.mav.total_packets_received, c.mav.total_receive_errors) == \
        (r.mav_count, r.mav_loss, r.mav.total_packets_received, r.mav.total_receive_errors)


def test_recv_returns_none_after_its_timeout_of_silence() -> None:
    v = Vehicle("udpin:127.0.0.1:0")
    try:
        assert v.receiver is not None and v.recv(0.05) is None
    finally:
        v.close()


def test_connections_other_than_a_listening_udp_port_use_recv_match() -> None:
    v = Vehicle("udpout:127.0.0.1:9")
    try:
        assert v.receiver is None and v.recv(0.05) is None
    finally:
        v.close()


def _v1_mav() -> Any:
    from pymavlink.dialects.v10 import common as v1

    return v1.MAVLink(None, 1, 1)


def _crc_extra(crc: int, extra: int) -> int:
    return crc16(bytes([extra]), crc)


def _frame_with_id(seq: int, msg_id: int, payload: bytes) -> bytes:
    body = bytes((len(payload), 0, 0, seq, 1, 1)) + msg_id.to_bytes(3, "little") + payload
    return b"\xfd" + body + struct.pack("<H", crc16(body))



def test_setpoints_go_to_every_client_as_mavutil_sends_them(pair: Pair) -> None:
    from fc.control.cascade import Setpoint

    peers = [socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2)]
    try:
        for p in peers:  # each becomes a client of both connections (mavutil's udpin)
            p.bind(("127.0.0.1", 0))
            p.settimeout(2.0)
            hb = Outbox(3).heartbeat(base_mode=0, custom_mode=0, system_status=3)
            p.sendto(hb, ("127.0.0.1", pair.v.local_port))
            p.sendto(hb, ("127.0.0.1", pair.ref.port.getsockname()[1]))
            pair.v.recv(2.0)
            pair.ref.recv_match(blocking=True, timeout=2.0)
        assert pair.v.conn.clients == pair.ref.clients >= {p.getsockname() for p in peers}
        sp = Setpoint(pos=(1.0, 2.0, 3.0), vel=(0.1, 0.2, 0.3), acc=(0.0, 0.0, -0.5), yaw_rad=0.5)
        pair.ref.mav.seq = pair.v.conn.mav.seq
        pair.v.send_setpoint(sp, stamp_ms=1234)
        mine = [p.recvfrom(4096)[0] for p in peers]
        ref = Vehicle.__new__(Vehicle)  # the same setpoint through mavutil's own write
        ref.conn, ref.target_system, ref.target_component = pair.ref, pair.v.target_system, pair.v.target_component
        ref.send_setpoint(sp, stamp_ms=1234)
        theirs = [p.recvfrom(4096)[0] for p in peers]
        assert mine == theirs and mine[0] == mine[1]
        pair.v.conn.timeout = 5  # a client timeout: mavutil's own write (it prunes silent clients)
        before = pair.v.conn.mav.total_packets_sent
        pair.v.send_setpoint(sp, stamp_ms=1300)
        assert pair.v.conn.mav.total_packets_sent == before + 1
        assert all(p.recvfrom(4096)[0][7] == mavlink.MAVLINK_MSG_ID_SET_POSITION_TARGET_LOCAL_NED for p in peers)
    finally:
        for p in peers:
            p.close()
