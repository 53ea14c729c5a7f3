"""MAVLink 2 signing (fc.mavlink.signing): fc's signed frames are pymavlink's byte for byte and pymavlink accepts
them; fc's check accepts what pymavlink signs with the key and refuses a replay, another key and unsigned frames,
without letting a forged time stamp lock the real sender out; keys from files and passphrases."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink

from fc.mavlink.signing import (
    BAD_SIGNATURE,
    GOOD,
    REPLAYED,
    UNSIGNED,
    SigningKeyError,
    VehicleSigning,
    frame_timestamp,
    key_from_file,
    key_from_hex,
    key_from_passphrase,
    signing_timestamp,
)
from fc.mavlink.telemetry import Outbox

KEY = bytes(range(32))
OTHER = bytes(range(1, 33))
UNIX_S = 1_765_000_000.0


def _client(key: bytes, *, link_id: int = 7, timestamp: int | None = None) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, 255, 190)
    mav.signing.secret_key = key
    mav.signing.sign_outgoing = True
    mav.signing.link_id = link_id
    mav.signing.timestamp = signing_timestamp(UNIX_S) if timestamp is None else timestamp
    return mav


def _vehicle() -> VehicleSigning:
    return VehicleSigning(KEY, unix_clock=lambda: UNIX_S)


def test_signed_telemetry_is_pymavlinks_frame_and_pymavlink_accepts_it() -> None:
    ls = _vehicle().link(0)
    ts0 = ls.mav.signing.timestamp
    assert ts0 == round((UNIX_S - 1420070400) * 1e5)  # 10 us units since 2015-01-01
    ob = Outbox(1)
    ob.encoder.signer = ls.sign
    frame = ob.heartbeat(base_mode=81, custom_mode=4 << 16, system_status=3)
    # pymavlink, the same key, link id, time stamp and sequence number:
    ref = _client(KEY, link_id=0, timestamp=ts0)
    ref.srcSystem, ref.srcComponent = 1, 1
    expected = mavlink.MAVLink_heartbeat_message(2, 12, 81, 4 << 16, 3, 3).pack(ref)
    assert frame == expected and frame[2] == 1 and len(frame) == 12 + 9 + 13
    assert frame_timestamp(frame) == ts0 and ls.mav.signing.timestamp == ts0 + 1
    rx = _client(KEY)
    msg = rx.decode(bytearray(frame))
    assert msg.get_type() == "HEARTBEAT" and msg._signed
    with pytest.raises(mavlink.MAVError):
        _client(OTHER).decode(bytearray(ob.heartbeat(base_mode=81, custom_mode=0, system_status=3)))


def test_check_accepts_signed_refuses_replay_other_key_and_unsigned() -> None:
    ls = _vehicle().link(0)
    client = _client(KEY)
    first = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client)
    second = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client)
    assert ls.check(first, 255, 190) == GOOD
    assert ls.check(second, 255, 190) == GOOD
    assert ls.check(first, 255, 190) == REPLAYED  # older than the stream's last
    assert ls.check(second, 255, 190) == REPLAYED  # the same time stamp again
    forged = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(
        _client(OTHER, timestamp=client.signing.timestamp + 100))
    assert ls.check(forged, 255, 190) == BAD_SIGNATURE
    plain = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(mavlink.MAVLink(None, 255, 190))
    assert ls.check(plain, 255, 190) == UNSIGNED
    assert ls.counters() == {"signed_ok": 2, "unsigned_dropped": 0, "bad_signature": 1, "replayed": 2}


def test_forged_future_timestamp_does_not_lock_out_the_real_sender() -> None:
    ls = _vehicle().link(0)
    client = _client(KEY)
    assert ls.check(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client), 255, 190) == GOOD
    attacker = _client(OTHER, timestamp=client.signing.timestamp + 10**9)  # same stream id, far future
    forged = mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(attacker)
    assert ls.check(forged, 255, 190) == BAD_SIGNATURE
    # (pymavlink alone would now refuse the real sender's next frame as "old timestamp")
    assert ls.check(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client), 255, 190) == GOOD


def test_a_new_stream_more_than_a_minute_behind_is_refused() -> None:
    ls = _vehicle().link(0)
    old = _client(KEY, timestamp=signing_timestamp(UNIX_S - 61.0))
    assert ls.check(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(old), 255, 190) == REPLAYED
    recent = _client(KEY, link_id=8, timestamp=signing_timestamp(UNIX_S - 59.0))
    assert ls.check(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(recent), 255, 190) == GOOD


def test_set_key_and_advance() -> None:
    now = [UNIX_S]
    vs = VehicleSigning(KEY, unix_clock=lambda: now[0])
    ls = vs.link(1)
    now[0] += 5.0
    vs.advance()
    assert ls.mav.signing.timestamp == signing_timestamp(UNIX_S + 5.0)
    vs.set_key(OTHER, 0)
    assert ls.mav.signing.secret_key == OTHER and ls.mav.signing.timestamp == signing_timestamp(UNIX_S + 5.0)
    client = _client(OTHER)
    assert ls.check(mavlink.MAVLink_heartbeat_message(6, 8, 0, 0, 0, 3).pack(client), 255, 190) == GOOD


def test_keys_from_hex_files_and_passphrases(tmp_path: Path) -> None:
    f = tmp_path / "key"
    f.write_text(KEY.hex().upper() + "\n", encoding="ascii")
    assert key_from_file(f) == KEY
    assert key_from_passphrase("correct horse") == hashlib.sha256(b"correct horse").digest()
    for bad in ("ab" * 31, "zz" * 32, "ab" * 33):
        with pytest.raises(SigningKeyError) as exc:
            key_from_hex(bad)
        assert bad not in str(exc.value)  # the message never repeats what was given
    with pytest.raises(SigningKeyError):
        key_from_file(tmp_path / "missing")
    with pytest.raises(SigningKeyError):
        key_from_passphrase("")
