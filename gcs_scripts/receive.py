"""The client's receive path: whole datagrams from its UDP socket, pymavlink messages decoded on first use.

``mavutil.recv_match`` pays for every message it hands out: a ``recvfrom`` per message (most of them failing
with EAGAIN, an exception each, while it drains the frames of one datagram), pymavlink's byte-buffer parser, a
full decode into a message object, and ``post_message``. A script streaming setpoints uses two fields of two
message types; the API link sends some 230 messages per simulated second.

:class:`Receiver` reads one datagram per ``recvfrom``, splits it into CRC-checked MAVLink 2 frames with
``mavlean.Parser`` (byte-identical framing to pymavlink's, tested) and hands out, per frame, a pymavlink message
of the message's own class (``isinstance`` holds) that holds the frame's bytes and is decoded by pymavlink
(``MAVLink.decode``, the function ``recv_match`` uses) on the first access to anything but its header
(``get_type``, ``get_msgId``, ``get_srcSystem``, ``get_srcComponent``, ``get_seq``). Its values are pymavlink's.
It keeps ``mavutil``'s bookkeeping as ``post_message`` does it (per-system ``messages``, ``mav_count``,
``mav_loss``, ``uptime``, ``timestamp``, the parser's packet and byte counts, the UDP server's clients).
Messages that ``post_message`` or the client read when they arrive (HEARTBEAT, PARAM_VALUE, GPS_RAW_INT,
HIGH_LATENCY2, NAMED_VALUE_INT, STATUSTEXT, and instance-keyed types) are decoded at once and posted by
``mavutil`` itself.

Anything unusual takes ``mavutil``'s own path for the whole datagram (``MAVLink.parse_char`` and
``post_message``, what ``recv_match`` does): the first datagram (``mavutil`` picks the wire protocol from it),
bytes left in pymavlink's buffer, signing set up on the connection, a signed, MAVLink 1, damaged or unknown
frame, or garbage anywhere in the datagram, a message id whose definition in the connection's dialect differs
from mavlean's, a pymavlink callback or message hook installed.
"""

from __future__ import annotations

import errno
import math
import select
import struct
import sys
import time
from collections import deque
from typing import Any

from pymavlink import mavutil

from mavlean import LAYOUTS, Parser

UDP_MAX_PACKET_LEN = mavutil.UDP_MAX_PACKET_LEN
#: Decoded when they arrive: ``mavutil.post_message`` reads their fields, or the client does (``Vehicle._handle``).
EAGER_TYPES = frozenset({"HEARTBEAT", "HIGH_LATENCY2", "PARAM_VALUE", "GPS_RAW_INT", "NAMED_VALUE_INT",
                         "STATUSTEXT", "BAD_DATA"})
_RADIO = (ord("3"), ord("D"))
_U32 = struct.Struct("<I")
_SIZES = {"char": 1, "uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "uint32_t": 4, "int32_t": 4,
          "uint64_t": 8, "int64_t": 8, "float": 4, "double": 8}


class _Lazy:
    """Mixin of the lazy message classes: header from the frame, fields decoded by pymavlink on first use.

    ``_lz``: the ``mavlean.Frame`` (msg_id, seq, sysid, compid, fields, raw). Everything of pymavlink's message
    object other than the header getters (fields, ``_header``, ``_msgbuf``, ``to_dict``'s ``_fieldnames``, ...)
    is missing until the first access to one of them, which decodes ``raw`` with the class's ``_lz_decode``
    (a ``MAVLink.decode``) and takes over the decoded object's attributes.
    """

    _lz_decode: Any = None

    def __getattr__(self, name: str) -> Any:
        d = self.__dict__
        if name == "_lz" or "_header" in d or "_lz" not in d:
            raise AttributeError(name)
        m = self._lz_decode(bytearray(d["_lz"][5]))
        for key, value in m.__dict__.items():
            d.setdefault(key, value)  # _posted/_timestamp set on arrival stay
        return getattr(self, name)

    def get_type(self) -> str:
        return self.msgname  # type: ignore[attr-defined]

    def get_msgId(self) -> int:  # noqa: N802 (pymavlink's names)
        return self.id  # type: ignore[attr-defined]

    def get_seq(self) -> int:
        return self.__dict__["_lz"][1]

    def get_srcSystem(self) -> int:  # noqa: N802
        return self.__dict__["_lz"][2]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self.__dict__["_lz"][3]

    def decoded(self) -> bool:
        """Whether pymavlink has decoded this message yet (for tests and curiosity)."""
        return "_header" in self.__dict__


def _boot_ms_offset(msg_id: int) -> int | None:
    """Payload offset of ``time_boot_ms`` (uint32) in the wire layout of ``msg_id``, None if it has none."""
    layout = LAYOUTS[msg_id]
    off = 0
    for name, ctype, alen in zip(layout.wire_fieldnames, layout.wire_fieldtypes, layout.wire_array_lengths,
                                 strict=True):
        if name == "time_boot_ms":
            return off if ctype == "uint32_t" and alen == 0 else None
        off += _SIZES[ctype] * max(1, alen)
    return None


def _has_usec(msgtype: type) -> bool:
    return "usec" in msgtype.fieldnames  # type: ignore[attr-defined]


class Receiver:
    """Datagram receive path of one ``udpin`` mavutil connection (``mavutil.mavudp`` listening)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self._parser = Parser(hot_ids=(), accept_v1=False)
        self._poll = select.poll()
        self._poll.register(conn.port.fileno(), select.POLLIN)
        self._table: dict[int, tuple[type | None, int | None] | None] = {}
        self._dialect: Any = None
        self._decoder: Any = None
        #: Datagrams read through the lean path and through mavutil's (the unusual ones).
        self.lean_datagrams = 0
        self.general_datagrams = 0

    # -- the table of message ids ------------------------------------------------------------------------------
    def _check_dialect(self) -> None:
        module = sys.modules[type(self.conn.mav).__module__]
        if module is not self._dialect:  # first use, or mavutil switched dialects
            self._dialect = module
            self._decoder = module.MAVLink(None)
            self._table = {}

    def _entry(self, msg_id: int) -> tuple[type | None, int | None] | None:
        """(lazy class or None: decode at once, payload offset of time_boot_ms or None); None: not for the lean
        path (unknown to the connection's dialect, or its definition differs from mavlean's)."""
        module = self._dialect
        table = self._table
        msgtype = module.mavlink_map.get(msg_id)
        layout = LAYOUTS.get(msg_id)
        entry: tuple[type | None, int | None] | None = None
        if msgtype is not None and layout is not None and msgtype.crc_extra == layout.crc_extra \
                and msgtype.unpacker.size == layout.size:
            if msgtype.msgname in EAGER_TYPES or msgtype.instance_field is not None or _has_usec(msgtype):
                entry = (None, None)
            else:
                lazy = type(msgtype.__name__, (_Lazy, msgtype), {"_lz_decode": self._decoder.decode,
                                                                   "__module__": __name__})
                entry = (lazy, _boot_ms_offset(msg_id))
        table[msg_id] = entry
        return entry

    # -- reading -----------------------------------------------------------------------------------------------
    def fill(self, out: deque, timeout_s: float) -> bool:
        """Read datagrams until ``out`` has a message or ``timeout_s`` passed (False then)."""
        sock = self.conn.port
        deadline = time.monotonic() + timeout_s
        poll = self._poll.poll
        while True:
            remaining = deadline - time.monotonic()
            if not poll(max(0, math.ceil(remaining * 1000.0))):
                if remaining <= 0:
                    return False
                continue
            try:
                data, addr = sock.recvfrom(UDP_MAX_PACKET_LEN)
            except OSError as e:  # as mavutil.mavudp.recv: no data, or an ICMP error of an earlier send
                if e.errno in (errno.EAGAIN, errno.EWOULDBLOCK, errno.ECONNREFUSED):
                    if remaining <= 0:
                        return False
                    continue
                raise
            self.datagram(data, addr, out)
            if out:
                return True
            if remaining <= 0:
                return False

    def datagram(self, data: bytes, addr: Any, out: deque) -> None:
        """One datagram from ``addr``: its messages appended to ``out``, mavutil's bookkeeping done."""
        conn = self.conn
        conn.clients.add(addr)  # mavutil.mavudp.recv of a udpin connection
        conn.clients_last_alive[addr] = time.time()
        mav = conn.mav
        if conn.first_byte or mav.buf_len() or mav.signing.secret_key is not None or mav.callback is not None \
                or conn.message_hooks:
            self._general(data, out)
            return
        parser = self._parser
        garbage = parser.garbage_bytes
        frames = parser.feed(data)
        if parser.garbage_bytes != garbage or not frames:
            self._general(data, out)
            return
        self._check_dialect()
        table = self._table
        entries = []
        for f in frames:
            entry = table[f[0]] if f[0] in table else self._entry(f[0])
            if entry is None or f[5][2]:  # not for this path, or signed
                self._general(data, out)
                return
            entries.append(entry)
        self.lean_datagrams += 1
        mav.total_bytes_received += len(data)
        now = time.time()
        states = conn.sysid_state
        last_seq = conn.last_seq
        new = object.__new__
        for f, (lazy, boot_off) in zip(frames, entries, strict=True):
            mav.total_packets_received += 1
            if lazy is None:
                m = mav.decode(bytearray(f[5]))
                conn.post_message(m)
                out.append(m)
                continue
            m = new(lazy)
            d = m.__dict__
            d["_lz"] = f
            d["_posted"] = True
            d["_timestamp"] = now
            if boot_off is not None:  # post_message: uptime from time_boot_ms
                conn.uptime = _u32_at(f[5], boot_off) * 1.0e-3
            src, comp, seq = f[2], f[3], f[1]
            state = states.get(src)
            if state is None:
                state = states[src] = mavutil.mavfile_state()
            kind = lazy.msgname  # type: ignore[attr-defined]
            state.messages[kind] = m
            key = (src, comp)
            if key == _RADIO:
                for s in states.values():
                    s.messages[kind] = m
            else:
                prev = last_seq.get(key, -1)
                if prev != -1:
                    expected = (prev + 1) % 256
                    if seq != expected:
                        conn.mav_loss += (seq - expected) % 256
                last_seq[key] = seq
                conn.mav_count += 1
            conn.timestamp = now
            out.append(m)

    def _general(self, data: bytes, out: deque) -> None:
        """mavutil's path (``mavudp.recv_msg`` over the datagram's messages)."""
        self.general_datagrams += 1
        conn = self.conn
        if conn.first_byte:
            conn.auto_mavlink_version(data)
        m = conn.mav.parse_char(data)
        while m is not None:
            conn.post_message(m)
            out.append(m)
            m = conn.mav.parse_char(b"")


def _u32_at(raw: bytes, off: int) -> int:
    """The uint32 at payload offset ``off`` of the MAVLink 2 frame ``raw`` (zero-padded if truncated)."""
    if raw[1] >= off + 4:
        return _U32.unpack_from(raw, 10 + off)[0]
    return _U32.unpack((raw[10 + off:10 + raw[1]] + bytes(4))[:4])[0]


def time_boot_ms_of(msg: Any) -> int | None:
    """``msg.time_boot_ms`` without decoding a lazy message whose layout has it at a known offset."""
    d = msg.__dict__
    f = d.get("_lz")
    if f is not None and "_header" not in d:
        off = _BOOT_OFFSETS.get(f[0], -1)
        if off >= 0:
            return _u32_at(f[5], off)
    t = getattr(msg, "time_boot_ms", None)
    return None if t is None else int(t)


_BOOT_OFFSETS: dict[int, int] = {}
for _mid in LAYOUTS:
    _off = _boot_ms_offset(_mid)
    if _off is not None:
        _BOOT_OFFSETS[_mid] = _off
del _mid, _off
