"""fc's hot read of the plant link: simlink's state datagram decoded without the general parser.

Every exchange brings one datagram that is, byte for byte, what ``sitl_common.plantlink`` specifies: an unsigned
MAVLink 2 ``HIL_SENSOR`` frame and then an unsigned ``ODOMETRY`` frame, nothing before, between or after.
:meth:`StateReader.read` checks exactly that (magic, lengths within the message definitions, incompat flags 0,
ids, both CRCs with their ``crc_extra``) and returns the ODOMETRY ``Frame`` that ``mavlean.Parser.feed`` would
return for it, and the paper-frame ``PlantState``, for about half the Python work (no per-byte scan, no frame
object for HIL_SENSOR, which fc does not read). Anything else (a corrupt, truncated, signed or longer frame,
another message, garbage) returns None, untouched: the caller gives it to the parser, whose counters then tell
what was wrong exactly as before. On success the parser's ``frames`` counter advances by the two frames it
would have counted, so every counter reads as if the parser had seen the datagram. The unit tests hold the two
paths to the same frames, states and counters on valid and damaged datagrams.
"""

from __future__ import annotations

import struct
from typing import Any

from mavlean import Frame, Parser
from mavlean.codec import MSG_ID_ODOMETRY
from mavlean.crc import CRC_TABLE, crc16
from mavlean.layout import get_layout
from sitl_common import plantlink
from sitl_common.plantlink import PlantState, state_frames, state_from_odometry

_ODOMETRY = get_layout(MSG_ID_ODOMETRY)
_ODOMETRY_MAX = plantlink.ODOMETRY_SIZE
_SENSOR_EXTRA = plantlink.SENSOR_CRC_EXTRA
_ODOMETRY_EXTRA = plantlink.ODOMETRY_CRC_EXTRA
_UNPACK = _ODOMETRY.packer.unpack_from
_PAD = bytes(_ODOMETRY_MAX)
_ITEMS = _ODOMETRY.to_record_items
_RECORD = _ODOMETRY.record
_CRC2 = struct.Struct("<H").unpack_from
if _RECORD is None or _ODOMETRY.has_char:  # pragma: no cover - the dialect's ODOMETRY has neither
    raise ImportError("fc.mavlink.fastplant: ODOMETRY is expected to decode into a plain record")


class StateReader:
    """Reads simlink's state datagrams for ``parser`` (the plant link's ``mavlean.Parser``, whose counters it
    keeps)."""

    __slots__ = ("parser",)

    def __init__(self, parser: Parser) -> None:
        self.parser = parser

    def read(self, data: bytes) -> tuple[Frame, PlantState | None] | None:
        """(the ODOMETRY frame, its paper-frame state) of a plain state datagram; None for anything else (give it
        to the parser). The state is None where ``plantlink.decode_state`` would raise (the caller's decode then
        raises and counts it as it does for the parser's frames)."""
        out = decode(data)
        if out is not None:
            self.parser.frames += 2
        return out


def decode(data: bytes) -> tuple[Frame, PlantState | None] | None:
    """:meth:`StateReader.read` without counting: what a plain state datagram decodes to (fc.exchange's kernel
    keeps the datagrams it took, and the shell decodes the last one with this when the core's state is read)."""
    n = len(data)
    e1 = state_frames(data, n)
    if e1 < 0:
        return None
    l1 = e1 - 12
    l2 = n - e1 - 12
    table = CRC_TABLE
    crc = crc16(data[1:10 + l1])
    if (crc >> 8) ^ table[(crc ^ _SENSOR_EXTRA) & 0xFF] != _CRC2(data, 10 + l1)[0]:
        return None
    crc = crc16(data[e1 + 1:e1 + 10 + l2])
    if (crc >> 8) ^ table[(crc ^ _ODOMETRY_EXTRA) & 0xFF] != _CRC2(data, e1 + 10 + l2)[0]:
        return None
    p0 = e1 + 10
    flat = _UNPACK(data, p0) if l2 == _ODOMETRY_MAX else _UNPACK(data[p0:p0 + l2] + _PAD[l2:])
    f = tuple.__new__(_RECORD, _ITEMS(flat))
    frame = tuple.__new__(Frame, (MSG_ID_ODOMETRY, data[e1 + 4], data[e1 + 5], data[e1 + 6], f, data[e1:]))
    try:
        return frame, state_from_odometry(f)
    except (ValueError, ZeroDivisionError, OverflowError):
        return frame, None


def odometry_fields(data: bytes) -> Any:
    """The ODOMETRY fields (``Frame.fields``) of a plain state datagram already checked (``decode``'s, or fc's
    exchange kernel's checks): no check here."""
    e1 = 12 + data[1]
    l2 = data[e1 + 1]
    p0 = e1 + 10
    flat = _UNPACK(data, p0) if l2 == _ODOMETRY_MAX else _UNPACK(data[p0:p0 + l2] + _PAD[l2:])
    return tuple.__new__(_RECORD, _ITEMS(flat))
