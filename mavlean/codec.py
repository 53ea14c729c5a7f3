"""Lean MAVLink 2 encoder and datagram parser for the lockstep HIL link.

Frames produced by :class:`Encoder` are byte-identical to what pymavlink
(``pymavlink.dialects.v20.common``, unsigned, ``MAVLink(srcSystem,
srcComponent)``) produces for the same field values and sequence number,
including MAVLink 2 trailing-zero truncation: trailing zero bytes of the
payload are dropped but at least one payload byte is always kept (pymavlink
and the C library both stop at length 1, so an all-zero payload is sent as a
single ``0x00`` byte).

:class:`Parser` decodes whole datagrams; it never raises on any input bytes
and accounts for every byte it was fed (see :class:`Parser`).
"""

from __future__ import annotations

import math
import struct
from collections.abc import Callable, Iterable, Sequence
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as _dialect

from .crc import CRC_TABLE, crc16
from .layout import CRC_EXTRAS, LAYOUTS, MessageLayout, get_layout

__all__ = [
    "DEFAULT_HOT_IDS",
    "MSG_ID_COMMAND_LONG",
    "MSG_ID_HEARTBEAT",
    "MSG_ID_HIL_ACTUATOR_CONTROLS",
    "MSG_ID_HIL_SENSOR",
    "MSG_ID_ODOMETRY",
    "MSG_ID_SYSTEM_TIME",
    "UNKNOWN_COVARIANCE",
    "Encoder",
    "Frame",
    "Parser",
]

MSG_ID_HIL_ACTUATOR_CONTROLS: int = _dialect.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_ID_ODOMETRY: int = _dialect.MAVLINK_MSG_ID_ODOMETRY
MSG_ID_HIL_SENSOR: int = _dialect.MAVLINK_MSG_ID_HIL_SENSOR
MSG_ID_SYSTEM_TIME: int = _dialect.MAVLINK_MSG_ID_SYSTEM_TIME
MSG_ID_HEARTBEAT: int = _dialect.MAVLINK_MSG_ID_HEARTBEAT
MSG_ID_COMMAND_LONG: int = _dialect.MAVLINK_MSG_ID_COMMAND_LONG

#: Message ids a :class:`Parser` decodes into field records by default.
DEFAULT_HOT_IDS: tuple[int, ...] = (MSG_ID_HIL_ACTUATOR_CONTROLS, MSG_ID_ODOMETRY, MSG_ID_HIL_SENSOR)

#: Covariance sent for ``None``: NaN in the first element, zeros elsewhere,
#: which is the MAVLink/PX4 convention for "covariance unknown".
UNKNOWN_COVARIANCE: tuple[float, ...] = (math.nan,) + (0.0,) * 20

_MAGIC_V2 = 0xFD
_MAGIC_V1 = 0xFE
_IFLAG_SIGNED = 0x01
_SIGNATURE_LEN = 13
_V2_MIN = 12  # 10-byte header + 2-byte CRC
_V1_MIN = 8  # 6-byte header + 2-byte CRC
_CRC_LE = struct.Struct("<H")


class Frame(NamedTuple):
    """One valid (CRC-checked) frame returned by :meth:`Parser.feed`.

    ``fields`` is the decoded record (a namedtuple in pymavlink field order,
    numeric arrays as tuples, floats at float32 precision) for the parser's
    hot ids and ``None`` for any other id.  ``raw`` is the complete frame as
    received (header, payload, CRC and signature if present); it can be
    handed to pymavlink, e.g. ``mav.decode(bytearray(frame.raw))``.
    """

    msg_id: int
    seq: int
    sysid: int
    compid: int
    fields: Any
    raw: bytes


def _check_u8(name: str, value: int) -> int:
    value = int(value)
    if not 0 <= value <= 255:
        raise ValueError(f"{name} must be in 0..255, got {value}")
    return value


_ODOMETRY = get_layout(MSG_ID_ODOMETRY)
_HIL_ACT = get_layout(MSG_ID_HIL_ACTUATOR_CONTROLS)
_HIL_SENSOR = get_layout(MSG_ID_HIL_SENSOR)
_pack_odometry = _ODOMETRY.pack_fields
_pack_hil_act = _HIL_ACT.pack_fields
_pack_hil_sensor = _HIL_SENSOR.pack_fields
_ODOMETRY_KEY = _ODOMETRY.frame_key
_HIL_ACT_KEY = _HIL_ACT.frame_key
_HIL_SENSOR_KEY = _HIL_SENSOR.frame_key


class Encoder:
    """Builds unsigned MAVLink 2 frames for one (system, component) source.

    Every encode call uses the current :attr:`seq` and then increments it
    modulo 256, like pymavlink's ``MAVLink.send``; so ``Encoder(s, c)`` with
    ``seq == k`` gives the same bytes as ``msg.pack(mav)`` with
    ``mav.seq == k``.  Values are packed with ``struct`` exactly like
    pymavlink: floats are rounded to float32, out-of-range integers raise
    ``struct.error``.  Not thread-safe (the sequence counter is shared).
    """

    __slots__ = ("_compid", "_seq", "_sysid", "signer")

    def __init__(self, system_id: int, component_id: int, *, seq: int = 0,
                 signer: Callable[[bytearray], bytes] | None = None) -> None:
        """Create an encoder; ``seq`` is the first sequence number used.

        ``signer`` (settable later as :attr:`signer`): MAVLink 2 signing. Each frame is then built with the
        "signed" incompat flag (its CRC covers the flag) and handed to ``signer`` as a ``bytearray``, which
        returns it with the 13-byte signature appended (``fc.mavlink.signing`` does that with pymavlink's
        ``MAVLink_message.sign_packet``).
        """
        self._sysid = _check_u8("system_id", system_id)
        self._compid = _check_u8("component_id", component_id)
        self._seq = int(seq) & 0xFF
        self.signer = signer

    @property
    def system_id(self) -> int:
        """Source system id written in every header."""
        return self._sysid

    @property
    def component_id(self) -> int:
        """Source component id written in every header."""
        return self._compid

    @property
    def seq(self) -> int:
        """Sequence number the next frame will carry (0..255)."""
        return self._seq

    @seq.setter
    def seq(self, value: int) -> None:
        self._seq = int(value) & 0xFF

    def _frame(self, key: tuple[bytes, bytes], payload: bytes) -> bytes:
        # MAVLink 2 truncation: strip trailing zeros, keep >= 1 byte.
        p = payload.rstrip(b"\x00") or payload[:1]
        seq = self._seq
        self._seq = (seq + 1) & 0xFF
        signer = self.signer
        if signer is not None:
            body = bytes((len(p), _IFLAG_SIGNED, 0, seq, self._sysid, self._compid)) + key[0] + p
            return signer(bytearray(b"\xfd" + body + _CRC_LE.pack(crc16(body + key[1]))))
        body = bytes((len(p), 0, 0, seq, self._sysid, self._compid)) + key[0] + p
        return b"\xfd" + body + _CRC_LE.pack(crc16(body + key[1]))

    def encode_payload(self, msg_id: int, payload: bytes) -> bytes:
        """Frame an already packed (untruncated) payload of message ``msg_id``.

        The payload must be in MAVLink wire order (``get_layout(msg_id)
        .packer``); it is truncated here.  Raises ``KeyError`` for ids that
        are not in the common dialect.
        """
        layout = LAYOUTS[msg_id]
        return self._frame(layout.frame_key, payload)

    def encode_frame(self, msg_id: int, crc_extra: int, payload: bytes) -> bytes:
        """Frame an already packed (untruncated) wire-order payload of a message outside the common dialect,
        given its id and CRC extra (``layout_from_class(cls).msg_id`` / ``.crc_extra``)."""
        return self._frame((int(msg_id).to_bytes(3, "little"), bytes((int(crc_extra),))), payload)

    def encode(self, msg_id: int, values: Sequence[Any]) -> bytes:
        """Encode ``values`` given in flat wire order (see ``MessageLayout``).

        ``values`` lists the fields in ``get_layout(msg_id).wire_fieldnames``
        order with numeric arrays expanded element by element (char arrays as
        one ``bytes``), i.e. what ``get_layout(msg_id).packer`` packs.
        """
        layout = LAYOUTS[msg_id]
        return self._frame(layout.frame_key, layout.packer.pack(*values))

    def encode_fields(self, msg: int | str, /, **fields: Any) -> bytes:
        """Encode any common-dialect message from named fields.

        ``msg`` is an id or a name (``"SYSTEM_TIME"``); field names and array
        conventions are pymavlink's; extension fields default to zero, e.g.
        ``enc.encode_fields("SYSTEM_TIME", time_unix_usec=t, time_boot_ms=ms)``.
        """
        layout = get_layout(msg)
        return self._frame(layout.frame_key, layout.pack_fields(**fields))

    def hil_actuator_controls(
        self, *, time_usec: int, controls: Sequence[float], mode: int, flags: int
    ) -> bytes:
        """HIL_ACTUATOR_CONTROLS (id 93) frame; ``controls`` has 16 floats."""
        return self._frame(_HIL_ACT_KEY, _pack_hil_act(time_usec, controls, mode, flags))

    def odometry(
        self,
        *,
        time_usec: int,
        frame_id: int,
        child_frame_id: int,
        x: float,
        y: float,
        z: float,
        q: Sequence[float],
        vx: float,
        vy: float,
        vz: float,
        rollspeed: float,
        pitchspeed: float,
        yawspeed: float,
        pose_covariance: Sequence[float] | None = None,
        velocity_covariance: Sequence[float] | None = None,
        reset_counter: int = 0,
        estimator_type: int = 0,
        quality: int = 0,
    ) -> bytes:
        """ODOMETRY (id 331) frame.

        ``q`` is (w, x, y, z).  A ``None`` covariance is sent as
        :data:`UNKNOWN_COVARIANCE` (NaN first element, rest 0: the MAVLink /
        PX4 "unknown" convention); otherwise pass 21 floats (upper-right
        triangle of the 6x6 matrix).  ``reset_counter``, ``estimator_type``
        and ``quality`` are MAVLink 2 extension fields; when all three are 0
        they are truncated away on the wire.
        """
        if pose_covariance is None:
            pose_covariance = UNKNOWN_COVARIANCE
        if velocity_covariance is None:
            velocity_covariance = UNKNOWN_COVARIANCE
        return self._frame(
            _ODOMETRY_KEY,
            _pack_odometry(
                time_usec,
                frame_id,
                child_frame_id,
                x,
                y,
                z,
                q,
                vx,
                vy,
                vz,
                rollspeed,
                pitchspeed,
                yawspeed,
                pose_covariance,
                velocity_covariance,
                reset_counter,
                estimator_type,
                quality,
            ),
        )

    def hil_sensor(
        self,
        *,
        time_usec: int,
        xacc: float,
        yacc: float,
        zacc: float,
        xgyro: float,
        ygyro: float,
        zgyro: float,
        xmag: float,
        ymag: float,
        zmag: float,
        abs_pressure: float,
        diff_pressure: float,
        pressure_alt: float,
        temperature: float,
        fields_updated: int,
        id: int = 0,
    ) -> bytes:
        """HIL_SENSOR (id 107) frame; ``id`` is the extension field (sensor instance)."""
        return self._frame(
            _HIL_SENSOR_KEY,
            _pack_hil_sensor(
                time_usec,
                xacc,
                yacc,
                zacc,
                xgyro,
                ygyro,
                zgyro,
                xmag,
                ymag,
                zmag,
                abs_pressure,
                diff_pressure,
                pressure_alt,
                temperature,
                fields_updated,
                id,
            ),
        )


# Per-id parser entry: (crc_extra, size, unpack_from, zero pad, to_items, record)
_Entry = tuple[int, int, Any, bytes, Any, Any]


def _entry(crc_extra: int, layout: MessageLayout | None) -> _Entry:
    """``layout``: a hot message's (its fields are decoded); None: a message whose CRC only is checked."""
    if layout is None:
        return (crc_extra, 0, None, b"", None, None)
    if layout.has_char:
        # Rare path: strip NULs of char fields like pymavlink does.
        return (
            layout.crc_extra,
            layout.size,
            layout.packer.unpack_from,
            bytes(layout.size),
            layout.to_record,
            None,
        )
    return (
        layout.crc_extra,
        layout.size,
        layout.packer.unpack_from,
        bytes(layout.size),
        layout.to_record_items,
        layout.record,
    )


class Parser:
    """Datagram parser for MAVLink 2 (and MAVLink 1) frames.

    :meth:`feed` takes one datagram and returns the valid frames it contains;
    frames never span two ``feed`` calls (no buffering: for UDP a datagram
    is self-contained).  It never raises on any input bytes.

    Resynchronisation: the parser scans for the 0xFD (v2) / 0xFE (v1) magic.
    A candidate frame is accepted only if its header fits, its declared
    length fits in the datagram, its incompat flags are 0 or "signed", its id
    is in the common dialect (so its ``crc_extra`` is known) and its CRC
    matches.  A rejected candidate is counted once in the matching counter
    and scanning restarts at the byte after its magic, so a corrupt frame
    cannot hide a good one that follows it (short of a 1-in-65536 CRC
    collision).  The bytes of a frame with an id outside the common dialect
    are garbage too (its CRC cannot be checked); 0xFD/0xFE bytes inside it
    may add further counts.

    Counters (cumulative, see :meth:`stats`):

    * ``frames``: frames returned,
    * ``garbage_bytes``: bytes that are not part of a returned frame (so
      ``garbage_bytes + sum(len(f.raw)) == bytes fed``),
    * ``truncated``: candidates whose header or declared length runs past the
      end of the datagram,
    * ``bad_flags``: v2 candidates with unsupported incompat flags,
    * ``unknown_id``: candidates with an id not in the common dialect,
    * ``bad_crc``: candidates with a wrong checksum.

    Payloads longer than the local definition (a sender with newer extension
    fields) are accepted as MAVLink 2 allows; the known prefix is decoded.
    Signed frames are accepted with their CRC checked; the signature itself
    is not verified (same as pymavlink without a secret key).
    """

    __slots__ = (
        "_table",
        "accept_v1",
        "bad_crc",
        "bad_flags",
        "frames",
        "garbage_bytes",
        "truncated",
        "unknown_id",
    )

    def __init__(self, hot_ids: Iterable[int | str] = DEFAULT_HOT_IDS, *, accept_v1: bool = True) -> None:
        """Create a parser that decodes the fields of ``hot_ids`` (ids or names).

        With ``accept_v1=False`` MAVLink 1 (0xFE) frames are treated as
        garbage instead of being decoded.
        """
        hot = {get_layout(m).msg_id for m in hot_ids}
        self._table: dict[int, _Entry] = {mid: _entry(crc, LAYOUTS[mid] if mid in hot else None)
                                          for mid, crc in CRC_EXTRAS.items()}
        self.accept_v1 = bool(accept_v1)
        self.frames = 0
        self.garbage_bytes = 0
        self.truncated = 0
        self.bad_flags = 0
        self.unknown_id = 0
        self.bad_crc = 0

    @property
    def hot_ids(self) -> frozenset[int]:
        """Ids whose payload is decoded into ``Frame.fields``."""
        return frozenset(mid for mid, e in self._table.items() if e[2] is not None)

    def stats(self) -> dict[str, int]:
        """Snapshot of the counters."""
        return {
            "frames": self.frames,
            "garbage_bytes": self.garbage_bytes,
            "truncated": self.truncated,
            "bad_flags": self.bad_flags,
            "unknown_id": self.unknown_id,
            "bad_crc": self.bad_crc,
        }

    def reset_stats(self) -> None:
        """Zero all counters."""
        self.frames = self.garbage_bytes = self.truncated = 0
        self.bad_flags = self.unknown_id = self.bad_crc = 0

    def feed(self, data: bytes | bytearray | memoryview) -> list[Frame]:
        """Parse one datagram and return its valid frames in order."""
        if type(data) is not bytes:
            data = bytes(data)
        n = len(data)
        out: list[Frame] = []
        table = self._table
        crc_table = CRC_TABLE
        new = tuple.__new__
        accept_v1 = self.accept_v1
        i = 0
        garbage = 0
        next_fd = next_fe = -1
        while i < n:
            magic = data[i]
            if magic == _MAGIC_V2:
                if n - i < _V2_MIN:
                    self.truncated += 1
                    garbage += 1
                    i += 1
                    continue
                plen = data[i + 1]
                flags = data[i + 2]
                end = i + _V2_MIN + plen
                if flags:
                    if flags != _IFLAG_SIGNED:
                        self.bad_flags += 1
                        garbage += 1
                        i += 1
                        continue
                    end += _SIGNATURE_LEN
                if end > n:
                    self.truncated += 1
                    garbage += 1
                    i += 1
                    continue
                msg_id = data[i + 7] | (data[i + 8] << 8) | (data[i + 9] << 16)
                h = i + 4  # seq, sysid, compid
                off = i + 10
            elif magic == _MAGIC_V1 and accept_v1:
                if n - i < _V1_MIN:
                    self.truncated += 1
                    garbage += 1
                    i += 1
                    continue
                plen = data[i + 1]
                end = i + _V1_MIN + plen
                if end > n:
                    self.truncated += 1
                    garbage += 1
                    i += 1
                    continue
                msg_id = data[i + 5]
                h = i + 2
                off = i + 6
            else:
                # Skip to the next magic byte (positions cached: linear time).
                if next_fd < i:
                    next_fd = data.find(b"\xfd", i)
                    if next_fd < 0:
                        next_fd = n
                if accept_v1 and next_fe < i:
                    next_fe = data.find(b"\xfe", i)
                    if next_fe < 0:
                        next_fe = n
                j = min(next_fd, next_fe) if accept_v1 else next_fd
                if j <= i:  # pragma: no cover - defensive, cannot happen
                    j = i + 1
                garbage += j - i
                i = j
                continue
            entry = table.get(msg_id)
            if entry is None:
                self.unknown_id += 1
                garbage += 1
                i += 1
                continue
            pend = off + plen
            crc = crc16(data[i + 1 : pend])
            crc = (crc >> 8) ^ crc_table[(crc ^ entry[0]) & 0xFF]
            if crc != data[pend] | (data[pend + 1] << 8):
                self.bad_crc += 1
                garbage += 1
                i += 1
                continue
            fields = None
            size = entry[1]
            if size:
                # MAVLink 2 truncation: re-pad the payload with zeros.
                flat = entry[2](data, off) if plen >= size else entry[2](data[off:pend] + entry[3][plen:])
                record = entry[5]
                fields = entry[4](flat) if record is None else new(record, entry[4](flat))
            raw = data if (i == 0 and end == n) else data[i:end]
            out.append(new(Frame, (msg_id, data[h], data[h + 1], data[h + 2], fields, raw)))
            i = end
        self.garbage_bytes += garbage
        self.frames += len(out)
        return out
