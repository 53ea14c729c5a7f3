"""MAVLink 2 signing through the real stack (simlink + fc on free ports): a pymavlink client with ``setup_signing``
flies (arm, OFFBOARD, land); an unsigned client's arm, mode change, setpoint and PARAM_SET, a frame signed with
another key and a replayed signed frame change nothing and are counted; fc signs what it sends. Also the links'
binding: loopback by default; ``--listen`` beyond it without signing is warned about on stderr and in a STATUSTEXT.
"""

from __future__ import annotations

import re
import socket
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from test_fc_process import Gcs, start_fc, stop_fc

from fc.commander import MainMode, px4_custom_mode
from fc.control.cascade import Setpoint
from fc.mavlink.signing import signing_timestamp
from gcs_scripts.station.client import Vehicle
from gcs_scripts.station.launch import Stack
from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

KEY = bytes.fromhex("8d4a" * 16)
OTHER = bytes.fromhex("17c3" * 16)
ARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
LOITER = px4_custom_mode(MainMode.AUTO, 3)


def _signed(key: bytes, link_id: int, system_id: int = 250) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, system_id, 190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(time.time())
    mav.robust_parsing = True
    return mav


def _param_set(mav: mavlink.MAVLink, name: str, value: float) -> bytes:
    return mav.param_set_encode(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32).pack(mav)


def _counters(text: str) -> dict[str, int]:
    m = re.search(r"fc: stopped; (.*)", text)
    assert m, text
    return {k: int(v) for k, v in (kv.split("=") for kv in m.group(1).split())}


def test_signed_client_flies_unsigned_forged_and_replayed_frames_change_nothing(tmp_path: Path,
                                                                                sitl_zygote: Zygote | None) -> None:
    key_file = tmp_path / "vehicle.key"
    key_file.write_text(KEY.hex() + "\n", encoding="ascii")
    scenario = tmp_path / "scenario.yaml"
    scenario.write_text("initial_position_m: [0.0, 0.0, 0.0]\nground: true\n", encoding="utf-8")
    client = Vehicle("udpin:127.0.0.1:0")
    stack = Stack(speed="max", scenario=scenario, log_dir=tmp_path / "sitl", sim_port=0, gcs_bind=0, api_bind=0,
                  gcs_remote="127.0.0.1:9", api_remote=f"127.0.0.1:{client.local_port}", signing_key=key_file,
                  zygote=sitl_zygote)
    other = Gcs()  # one socket for the intruder, the forger and the replayer: fc reads its datagrams in order
    try:
        stack.start()
        assert "signing on" in stack.fc_banner and KEY.hex() not in stack.fc_banner
        m = re.search(r"api udp://([\d.]+):(\d+)->", stack.fc_banner)
        assert m and m.group(1) == "127.0.0.1", stack.fc_banner
        other.fc_addr = ("127.0.0.1", int(m.group(2)))
        client.wait_heartbeat()
        # mavutil replaces its MAVLink object when the first MAVLink 2 frame arrives: signing set up after it.
        client.conn.setup_signing(KEY, sign_outgoing=True, link_id=3)
        hb = client.wait_heartbeat()
        assert hb._signed  # fc signs, and pymavlink with the key verified it
        client.wait_for(lambda m: m.get_type() == "LOCAL_POSITION_NED", timeout_s=30.0, what="position")

        # Unsigned: arm, OFFBOARD, a setpoint, PARAM_SET, HEARTBEAT (pymavlink without a key).
        plain = other.mav
        other.send(plain.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0))
        other.command(ARM, 1.0, 21196.0)  # even force-arming
        other.command(mavlink.MAV_CMD_DO_SET_MODE, 1.0, float(MainMode.OFFBOARD))
        other.setpoint((0.0, 0.0, -3.0))
        other.send(plain.param_set_encode(1, 1, b"POS_KP_Z", 7.0, mavlink.MAV_PARAM_TYPE_REAL32))
        # Signed with another key.
        forger = _signed(OTHER, link_id=9)
        other.send_raw(forger.command_long_encode(1, 1, ARM, 0, 1.0, 21196.0, 0, 0, 0, 0, 0).pack(forger))
        other.send_raw(_param_set(forger, "POS_KP_Z", 8.0))
        # Signed with the key (accepted), a newer one (accepted), then the first again: a replay.
        friend = _signed(KEY, link_id=5)
        first = _param_set(friend, "POS_KP_Z", 6.0)
        second = _param_set(friend, "POS_KP_Z", 5.5)
        other.send_raw(first)
        assert other.expect_type("PARAM_VALUE", lambda p: p.param_id == "POS_KP_Z").param_value == 6.0
        other.send_raw(second)
        assert other.expect_type("PARAM_VALUE", lambda p: p.param_id == "POS_KP_Z").param_value == 5.5
        other.send_raw(first)
        # Read back (signed, after the replay on the same socket): 5.5, not 7, 8 or the replayed 6.
        other.send_raw(friend.param_request_read_encode(1, 1, b"POS_KP_Z", -1).pack(friend))
        assert other.expect_type("PARAM_VALUE", lambda p: p.param_id == "POS_KP_Z").param_value == 5.5
        # ... and the vehicle has not moved.
        hb = client.wait_for(lambda m: m.get_type() == "HEARTBEAT", timeout_s=10.0, what="HEARTBEAT")
        assert not hb.base_mode & ARMED and hb.custom_mode == LOITER
        assert abs(client.last["LOCAL_POSITION_NED"].z) < 0.05

        # The signed client flies: setpoints, OFFBOARD, arm, 1 m up; then NAV_LAND until the land detector disarms.
        client.fly(lambda t: Setpoint(pos=(0.0, 0.0, 1.0)), duration_s=3.0)
        assert client.last["LOCAL_POSITION_NED"].z == pytest.approx(-1.0, abs=0.05)
        assert client.command(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
        client.wait_for(lambda m: m.get_type() == "HEARTBEAT" and not m.base_mode & ARMED, timeout_s=60.0,
                        what="disarmed after landing")
        assert abs(client.last["LOCAL_POSITION_NED"].z) < 0.05
    finally:
        stack.stop()
        client.close()
        other.sock.close()
    assert stack.fc is not None
    text = stack.fc.text()
    c = _counters(text)
    # Unsigned: HEARTBEAT, COMMAND_LONG x2, SET_POSITION_TARGET_LOCAL_NED, PARAM_SET.
    assert c["api_unsigned_dropped"] == 5
    assert c["api_bad_signature"] == 2 and c["api_replayed"] == 1
    assert c["api_signed_ok"] > 100  # the client's flight
    assert "param POS_KP_Z=7" not in text and "param POS_KP_Z=8" not in text
    assert text.count("fc: param POS_KP_Z=6") == 1 and KEY.hex() not in text


def _has_statustext(gcs: Gcs, text: str, timeout: float = 10.0) -> bool:
    try:
        gcs.statustext(text)
    except AssertionError:
        return False
    return True


def test_links_bind_loopback_and_listening_beyond_it_unsigned_is_warned(tmp_path: Path) -> None:
    s = start_fc(tmp_path / "default")
    try:
        assert " gcs udp://127.0.0.1:" in s.start_line and " api udp://127.0.0.1:" in s.start_line
        s.gcs.expect_type("HEARTBEAT")
    finally:
        stop_fc(s)
    assert not any("WARNING" in line for line in s.stderr)

    s = start_fc(tmp_path / "exposed", "--listen", "0.0.0.0")
    try:
        assert " gcs udp://0.0.0.0:" in s.start_line and " api udp://0.0.0.0:" in s.start_line
        s.gcs.statustext("links open to the network unsigned")
        s.api.statustext("links open to the network unsigned")
    finally:
        stop_fc(s)
    warning = [line for line in s.stderr if "WARNING" in line]
    assert len(warning) == 1 and "without signing" in warning[0], s.stderr

    key_file = tmp_path / "k"
    key_file.write_text(OTHER.hex(), encoding="ascii")
    s = start_fc(tmp_path / "signed", "--listen", "0.0.0.0", "--signing-key", str(key_file))
    try:
        s.gcs.expect_type("HEARTBEAT")
    finally:
        stop_fc(s)
    assert not any("WARNING" in line for line in s.stderr)


def test_bad_key_files_are_refused_without_showing_the_key(tmp_path: Path) -> None:
    import subprocess
    import sys

    bad = tmp_path / "bad.key"
    secret = "ab" * 31
    bad.write_text(secret, encoding="ascii")
    out = subprocess.run([sys.executable, "-m", "fc", "--signing-key", str(bad), "--gcs-bind", "0", "--api-bind",
                          "0"], capture_output=True, text=True, timeout=60)
    assert out.returncode == 2 and "64 hexadecimal characters" in out.stderr and secret not in out.stderr


def test_setup_signing_from_this_machine_turns_signing_on_and_a_foreign_key_is_refused(tmp_path: Path) -> None:
    s = start_fc(tmp_path)
    try:
        s.gcs.expect_type("HEARTBEAT")
        s.gcs.send(s.gcs.mav.setup_signing_encode(1, 1, list(KEY), signing_timestamp(time.time())))
        s.gcs.statustext("signing key set")
        signed = _signed(KEY, link_id=2, system_id=255)
        s.gcs.mav = signed  # the station signs from now on (and reads fc's signed frames)
        hb = s.gcs.expect_type("HEARTBEAT", lambda m: m._signed)
        assert hb.get_srcSystem() == 1
        # A SETUP_SIGNING signed with another key is refused (a STATUSTEXT), the key stays.
        forger = _signed(OTHER, link_id=4, system_id=255)
        s.gcs.send_raw(forger.setup_signing_encode(1, 1, list(OTHER), 0).pack(forger))
        s.gcs.statustext("SETUP_SIGNING refused: not signed with our key")
        s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        assert s.gcs.ack(mavlink.MAV_CMD_REQUEST_MESSAGE).result == mavlink.MAV_RESULT_ACCEPTED
        # An all-zero key with time stamp 0, signed with the key: signing off.
        s.gcs.send_raw(signed.setup_signing_encode(1, 1, [0] * 32, 0).pack(signed))
        plain = mavlink.MAVLink(None, 255, 190)
        s.gcs.mav = plain
        s.gcs.statustext("signing disabled")
        s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        ack = s.gcs.ack(mavlink.MAV_CMD_REQUEST_MESSAGE)
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and not ack._signed
    finally:
        stop_fc(s)
    assert KEY.hex() not in "".join(s.stderr)


def test_no_setup_signing_refuses_it(tmp_path: Path) -> None:
    s = start_fc(tmp_path, "--no-setup-signing")
    try:
        s.gcs.expect_type("HEARTBEAT")
        s.gcs.send(s.gcs.mav.setup_signing_encode(1, 1, list(KEY), signing_timestamp(time.time())))
        s.gcs.statustext("SETUP_SIGNING refused: disabled")
        s.gcs.command(mavlink.MAV_CMD_REQUEST_MESSAGE, float(mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION))
        ack = s.gcs.ack(mavlink.MAV_CMD_REQUEST_MESSAGE)  # still unsigned, still answered
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED and not ack._signed
    finally:
        stop_fc(s)


def test_setup_signing_from_beyond_this_machine_is_refused(tmp_path: Path) -> None:
    """SETUP_SIGNING from a non-loopback address: refused (the references accept it only on their trusted USB
    link). Needs a non-loopback address of this host to send from."""
    try:
        probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        probe.connect(("192.0.2.1", 9))  # no packet is sent; the kernel picks the outgoing interface
        lan = probe.getsockname()[0]
        probe.close()
    except OSError:
        pytest.skip("no non-loopback IPv4 address")
    if lan.startswith("127."):
        pytest.skip("no non-loopback IPv4 address")
    s = start_fc(tmp_path, "--listen", "0.0.0.0")
    lan_sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        lan_sock.bind((lan, 0))
        s.gcs.expect_type("HEARTBEAT")
        mav = mavlink.MAVLink(None, 255, 190)
        assert s.gcs.fc_addr is not None
        lan_sock.sendto(mav.setup_signing_encode(1, 1, list(KEY), 1).pack(mav), (lan, s.gcs.fc_addr[1]))
        s.gcs.statustext("SETUP_SIGNING refused: only from this machine")
    finally:
        lan_sock.close()
        stop_fc(s)
