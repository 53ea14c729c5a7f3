"""MAVLink 2 message signing on the GCS and API links, as PX4 and ArduPilot do it, with pymavlink's implementation.

One 32-byte secret key per vehicle (``sitl-fc --signing-key FILE``: 64 hexadecimal characters; or
``--signing-passphrase TEXT``: the SHA-256 of the text, as MAVProxy's ``signing setup`` derives it). With a key:

- every frame fc sends on a GCS link is signed (``mavlean.Encoder`` builds it with the signed flag, pymavlink's
  ``MAVLink_message.sign_packet`` appends link id, time stamp and signature); link id 0 on the GCS link, 1 on the
  API link (ArduPilot and PX4 use their channel / instance number);
- every frame received is checked before anything is decoded for the commander: accepted only if correctly
  signed with a time stamp newer than the last one seen for its (link id, system, component) stream (one table
  for both links, as ArduPilot and PX4 share theirs), or if it is one of :data:`UNSIGNED_OK`; the rest are
  counted (``unsigned``, ``bad_signature``, ``replayed``) and dropped. A stream fc has not seen yet must not be
  more than a minute older than fc's own signing time (pymavlink's and the C library's rule);
- the signing time stamp (10 us units since 2015-01-01 00:00 UTC, the MAVLink spec) starts at the wall clock,
  goes up by one per frame and is raised to the wall clock again at every housekeeping (ArduPilot raises it from
  GPS time), so a client that connects later accepts fc's new stream.

pymavlink's ``MAVLink.check_signature`` stores a stream's new time stamp before it compares the signature, so a
forged frame with a far-future time stamp would lock the real sender out; :meth:`LinkSigning.check` puts the
old value back when the signature is wrong (the C library updates only after a good signature).

Unsigned messages accepted with a key (:data:`UNSIGNED_OK`): PX4's list in ``mavlink_sign_control.cpp``
(RADIO_STATUS, ADSB_VEHICLE, COLLISION); ArduPilot's ``GCS_Signing.cpp`` accepts RADIO_STATUS and RADIO. Neither
accepts an unsigned HEARTBEAT, COMMAND_*, SET_POSITION_TARGET_* or PARAM_SET, and neither does fc. (fc handles none
of the three accepted ones, so they are counted as ``ignored`` like any unhandled message.)
"""

from __future__ import annotations

import hashlib
import time
from collections.abc import Callable
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink

#: 2015-01-01 00:00:00 UTC in Unix seconds: the signing time stamp's epoch.
SIGNING_EPOCH_UNIX_S = 1420070400
KEY_BYTES = 32
#: Unsigned messages accepted on a signed link (PX4's ``unsigned_messages``).
UNSIGNED_OK = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS, mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE,
                         mavlink.MAVLINK_MSG_ID_COLLISION})
#: Verdicts of :meth:`LinkSigning.check`.
GOOD, UNSIGNED, BAD_SIGNATURE, REPLAYED = 0, 1, 2, 3
_SIGNED_FLAG = 0x01
_SIGNATURE_LEN = 13


class SigningKeyError(ValueError):
    """A key file or passphrase that does not give a 32-byte key (the message never contains the key)."""


def key_from_hex(text: str, *, source: str = "key") -> bytes:
    """64 hexadecimal characters (surrounding whitespace ignored) -> 32 bytes."""
    text = text.strip()
    if len(text) != 2 * KEY_BYTES:
        raise SigningKeyError(f"{source}: must hold {2 * KEY_BYTES} hexadecimal characters, found {len(text)}")
    try:
        return bytes.fromhex(text)
    except ValueError:
        raise SigningKeyError(f"{source}: not hexadecimal") from None


def key_from_file(path: Path) -> bytes:
    try:
        text = path.read_text(encoding="ascii")
    except (OSError, UnicodeDecodeError) as exc:
        raise SigningKeyError(f"{path}: cannot read the key file ({type(exc).__name__})") from None
    return key_from_hex(text, source=str(path))


def key_from_passphrase(passphrase: str) -> bytes:
    """SHA-256 of the passphrase, as MAVProxy's ``signing setup`` / ``signing key`` derive it."""
    if not passphrase:
        raise SigningKeyError("--signing-passphrase: empty")
    try:
        return hashlib.sha256(passphrase.encode("ascii")).digest()
    except UnicodeEncodeError:
        raise SigningKeyError("--signing-passphrase: ASCII only (MAVProxy encodes it as ASCII)") from None


def signing_timestamp(unix_s: float) -> int:
    """Unix time (s) -> signing time stamp (10 us units since 2015-01-01)."""
    return int((max(unix_s, SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S) * 100_000)


def frame_timestamp(raw: bytes) -> int:
    """The time stamp of a signed MAVLink 2 frame (48 bits little-endian before the 6-byte signature)."""
    return int.from_bytes(raw[-12:-6], "little")


class _Packet:
    """What ``MAVLink_message.sign_packet`` works on: the frame being built."""

    __slots__ = ("_msgbuf",)

    def __init__(self, buf: bytearray) -> None:
        self._msgbuf = buf


_sign_packet = mavlink.MAVLink_message.sign_packet


class LinkSigning:
    """Signing state of one link: a pymavlink ``MAVLink`` whose ``signing`` holds the key, this link's id and
    outgoing time stamp, and the vehicle's shared stream table."""

    __slots__ = ("bad_signature", "good", "link_id", "mav", "replayed", "unsigned")

    def __init__(self, key: bytes, link_id: int, streams: dict[tuple[int, int, int], int], timestamp: int) -> None:
        self.mav = mavlink.MAVLink(None)
        s = self.mav.signing
        s.secret_key = key
        s.sign_outgoing = True
        s.link_id = link_id
        s.timestamp = timestamp
        s.stream_timestamps = streams
        self.link_id = link_id
        self.good = self.unsigned = self.bad_signature = self.replayed = 0

    def sign(self, frame: bytearray) -> bytes:
        """``frame`` (built with the signed flag and its CRC) with link id, time stamp and signature."""
        packet = _Packet(frame)
        _sign_packet(packet, self.mav)  # type: ignore[arg-type]
        return bytes(packet._msgbuf)

    def check(self, raw: bytes, sysid: int, compid: int) -> int:
        """GOOD, UNSIGNED (no signature: MAVLink 1 or unsigned MAVLink 2), BAD_SIGNATURE or REPLAYED (a time
        stamp not newer than the stream's last, or a new stream more than a minute behind); counts it (UNSIGNED
        is counted by the caller, which may accept it: :data:`UNSIGNED_OK`)."""
        if raw[0] != 0xFD or not raw[2] & _SIGNED_FLAG or len(raw) < 12 + _SIGNATURE_LEN:
            return UNSIGNED
        streams = self.mav.signing.stream_timestamps
        stream = (raw[-13], sysid, compid)
        before = streams.get(stream)
        ts = frame_timestamp(raw)
        if self.mav.check_signature(bytearray(raw), sysid, compid):
            self.good += 1
            return GOOD
        if before is not None and ts <= before:
            self.replayed += 1
            return REPLAYED
        if before is None and ts + 6_000_000 < self.mav.signing.timestamp and stream not in streams:
            self.replayed += 1  # a "new" stream from more than a minute ago: an old recording
            return REPLAYED
        # The signature is wrong: undo pymavlink's early update of the stream's time stamp.
        if before is None:
            streams.pop(stream, None)
        else:
            streams[stream] = before
        self.bad_signature += 1
        return BAD_SIGNATURE

    def counters(self) -> dict[str, int]:
        return {"signed_ok": self.good, "unsigned_dropped": self.unsigned, "bad_signature": self.bad_signature,
                "replayed": self.replayed}


class VehicleSigning:
    """The vehicle's key and the stream table its links share; one :class:`LinkSigning` per link."""

    def __init__(self, key: bytes, *, unix_clock: Callable[[], float] = time.time) -> None:
        if len(key) != KEY_BYTES:
            raise SigningKeyError(f"signing key: {KEY_BYTES} bytes needed")
        self._clock = unix_clock
        self.streams: dict[tuple[int, int, int], int] = {}
        self.key = bytes(key)
        self.links: list[LinkSigning] = []

    def link(self, link_id: int) -> LinkSigning:
        ls = LinkSigning(self.key, link_id, self.streams, signing_timestamp(self._clock()))
        self.links.append(ls)
        return ls

    def set_key(self, key: bytes, initial_timestamp: int) -> None:
        """A new key (SETUP_SIGNING): every link signs and checks with it from now on; the streams start over."""
        self.key = bytes(key)
        self.streams.clear()
        for ls in self.links:
            ls.mav.signing.secret_key = self.key
            ls.mav.signing.timestamp = max(ls.mav.signing.timestamp, int(initial_timestamp))

    def advance(self) -> None:
        """Raise every link's outgoing time stamp to the wall clock (never lower it)."""
        now = signing_timestamp(self._clock())
        for ls in self.links:
            s = ls.mav.signing
            if s.timestamp < now:
                s.timestamp = now
