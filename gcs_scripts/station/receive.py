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
It keeps ``mavutil``'s bookkeeping as ``post_message`` does it (per-system ``messages``, instance-keyed ones
such as ``DEBUG_VECT[ESO_DXYZ]`` included, ``HOME``, ``mav_count``, ``mav_loss``, ``uptime``, ``timestamp``, the
parser's packet and byte counts, the UDP server's clients); the fields it needs for that (time_boot_ms, an
instance field) it reads from the frame. Messages that ``post_message`` or the client read in full when they
arrive (HEARTBEAT, HIGH_LATENCY2, PARAM_VALUE, NAMED_VALUE_INT, STATUSTEXT, and any with a ``usec`` field) are
decoded at once and posted by ``mavutil`` itself.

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
from collections.abc import Callable
from typing import Any

from pymavlink import mavutil

from mavlean import LAYOUTS, Parser

UDP_MAX_PACKET_LEN = mavutil.UDP_MAX_PACKET_LEN
#: Decoded when they arrive: ``mavutil.post_message`` reads their fields, or the client does (``Vehicle._handle``).
EAGER_TYPES = frozenset({"HEARTBEAT", "HIGH_LATENCY2", "PARAM_VALUE", "NAMED_VALUE_INT", "STATUSTEXT",
                         "BAD_DATA"})
_RADIO = (ord("3"), ord("D"))
_U32 = struct.Struct("<I")
#: (lazy class or None: decode at once and post with mavutil, payload offset of time_boot_ms or None, reader of
#: the instance field or None, GPS_RAW_INT: post_message's HOME).
_Entry = tuple[type | None, int | None, Callable[[bytes], Any] | None, bool]
_CODES = {"uint8_t": "B", "int8_t": "b", "uint16_t": "H", "int16_t": "h", "uint32_t": "I", "int32_t": "i",
          "uint64_t": "Q", "int64_t": "q", "float": "f", "double": "d"}
_SIZES = {"char": 1, "uint8_t": 1, "int8_t": 1, "uint16_t": 2, "int16_t": 2, "uint32_t": 4, "int32_t": 4,
          "uint64_t": 8, "int64_t": 8, "float": 4, "double": 8}


class _Lazy:
    """Mixin of the lazy message classes: header from the frame, fields decoded by pymavlink on first use.

    ``_lz``: the ``mavlean.Frame`` (msg_id, seq, sysid, compid, fields, raw); ``_lz_ms``: its ``time_boot_ms``
    if the message has one (read from the frame). Everything of pymavlink's message
    object other than the header getters (fields, ``_header``, ``_msgbuf``, ``to_dict``'s ``_fieldnames``, ...)
    is missing until the first access to one of them, which decodes ``raw`` with the class's ``_lz_decode``
    (a ``MAVLink.decode``) and takes over the decoded object's attributes.
    """

    _lz_decode: Any = None

    def __getattr__(self, name: str) -> Any:
        d = self.__dict__
        if name.startswith("_lz") or "_header" in d or "_lz" not in d:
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
        return self._lz[1]

    def get_srcSystem(self) -> int:  # noqa: N802
        return self._lz[2]

    def get_srcComponent(self) -> int:  # noqa: N802
        return self._lz[3]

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


def _instance_reader(layout: Any, field: str, offset: int) -> Callable[[bytes], Any] | None:
    """The value of the instance field ``field`` (at payload ``offset``) from a frame, as pymavlink decodes it
    (char arrays: up to the first NUL, ASCII; numbers: the struct value); None if it is neither."""
    i = layout.wire_fieldnames.index(field)
    ctype, alen = layout.wire_fieldtypes[i], layout.wire_array_lengths[i]
    size = _SIZES[ctype] * max(1, alen)
    if ctype == "char":
        def read_text(raw: bytes) -> str:
            return _payload(raw, offset, size).split(b"\x00", 1)[0].decode("ascii", errors="replace")
        return read_text
    if alen:
        return None
    unpack = struct.Struct("<" + _CODES[ctype]).unpack

    def read_number(raw: bytes) -> Any:
        return unpack(_payload(raw, offset, size))[0]
    return read_number


def _payload(raw: bytes, offset: int, size: int) -> bytes:
    """``size`` bytes at payload ``offset`` of the MAVLink 2 frame ``raw``, zero-padded past its (truncated) end."""
    plen = raw[1]
    if plen >= offset + size:
        return raw[10 + offset:10 + offset + size]
    return (raw[10 + offset:10 + plen] + bytes(size))[:size]


def _add_instance(messages: dict[str, Any], kind: str, m: Any, value: Any) -> None:
    """mavutil.add_message for a message with an instance field (its copies are ``copy.copy``'s: same class,
    same attributes)."""
    new = object.__new__
    cls = type(m)

    def copy(x: Any) -> Any:
        c = new(cls)
        c.__dict__.update(x.__dict__)
        return c

    first = kind not in messages or messages[kind]._instances is None
    prev = {} if first else messages[kind]._instances
    prev[value] = m
    messages[kind] = copy(m)
    messages[kind]._instances = prev
    messages[f"{kind}[{value!s}]"] = copy(m)


def _has_usec(msgtype: type) -> bool:
    return "usec" in msgtype.fieldnames  # type: ignore[attr-defined]


class Receiver:
    """Datagram receive path of one ``udpin`` mavutil connection (``mavutil.mavudp`` listening)."""

    def __init__(self, conn: Any) -> None:
        self.conn = conn
        self._parser = Parser(hot_ids=(), accept_v1=False)
        self._poll = select.poll()
        self._poll.register(conn.port.fileno(), select.POLLIN)
        self._table: dict[int, _Entry | None] = {}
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

    def _entry(self, msg_id: int) -> _Entry | None:
        """How frames of ``msg_id`` are handed out (:data:`_Entry`); None: not on the lean path (unknown to the
        connection's dialect, or its definition differs from mavlean's)."""
        msgtype = self._dialect.mavlink_map.get(msg_id)
        layout = LAYOUTS.get(msg_id)
        entry: _Entry | None = None
        if msgtype is not None and layout is not None and msgtype.crc_extra == layout.crc_extra \
                and msgtype.unpacker.size == layout.size:
            if msgtype.msgname in EAGER_TYPES or _has_usec(msgtype):
                entry = (None, None, None, False)
            else:
                lazy = type(msgtype.__name__, (_Lazy, msgtype), {"_lz_decode": self._decoder.decode,
                                                                   "__module__": __name__})
                inst = None
                if msgtype.instance_field is not None:
                    inst = _instance_reader(layout, msgtype.instance_field, msgtype.instance_offset)
                    if inst is None:  # a layout this reader does not know: decoded at once
                        lazy = None
                entry = (lazy, _boot_ms_offset(msg_id), inst, msgtype.msgname == "GPS_RAW_INT")
        self._table[msg_id] = entry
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
        mav.total_packets_received += len(frames)
        now = time.time()
        new = object.__new__
        unpack_u32 = _U32.unpack_from
        # post_message's state, kept in locals over the run of undecoded messages and written back before a
        # message mavutil posts itself (it reads and writes the same) and at the end: the values it would leave.
        states = conn.sysid_state
        last_seq = conn.last_seq
        src = key = None
        messages: dict[str, Any] = {}
        prev = -1
        counted = lost = 0
        uptime = None
        for f, (lazy, boot_off, inst, gps) in zip(frames, entries, strict=True):
            if lazy is None:
                if key is not None and key != _RADIO:
                    last_seq[key] = prev
                src = key = None
                conn.mav_count += counted
                conn.mav_loss += lost
                counted = lost = 0
                if uptime is not None:
                    conn.uptime = uptime
                    uptime = None
                m = mav.decode(bytearray(f[5]))
                conn.post_message(m)
                out.append(m)
                continue
            m = new(lazy)
            m._lz = f  # attribute stores: cheaper than through m.__dict__
            m._posted = True
            m._timestamp = now
            raw = f[5]
            if boot_off is not None:  # uptime from time_boot_ms
                ms = unpack_u32(raw, 10 + boot_off)[0] if raw[1] >= boot_off + 4 else _u32_at(raw, boot_off)
                m._lz_ms = ms
                uptime = ms * 1.0e-3
            if f[2] != src:
                src = f[2]
                state = states.get(src)
                if state is None:
                    state = states[src] = mavutil.mavfile_state()
                messages = state.messages
            kind = lazy.msgname  # type: ignore[attr-defined]
            if inst is None:
                messages[kind] = m
            else:
                _add_instance(messages, kind, m, inst(raw))
            k = (src, f[3])
            if k != key:
                if key is not None and key != _RADIO:
                    last_seq[key] = prev
                key = k
                prev = last_seq.get(k, -1)
            if k == _RADIO:
                for st in states.values():
                    st.messages[kind] = m
            else:
                seq = f[1]
                if prev != -1 and seq != (prev + 1) % 256:
                    lost += (seq - prev - 1) % 256
                prev = seq
                counted += 1
            if gps:
                home = messages.get("HOME")
                if home is not None and home.fix_type < 3:
                    messages["HOME"] = m
            out.append(m)
        if key is not None and key != _RADIO:
            last_seq[key] = prev
        conn.mav_count += counted
        conn.mav_loss += lost
        if uptime is not None:
            conn.uptime = uptime
        if entries[-1][0] is not None:
            conn.timestamp = now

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
    return _U32.unpack(_payload(raw, off, 4))[0]


def time_boot_ms_of(msg: Any) -> int | None:
    """``msg.time_boot_ms`` (None if it has none); of a lazy message as read from its frame, without decoding."""
    t = getattr(msg, "_lz_ms", None)
    if t is not None:
        return t
    t = getattr(msg, "time_boot_ms", None)
    return None if t is None else int(t)


def lean_writer(conn: Any) -> Callable[[bytes], None]:
    """``mavudp.write`` of a listening connection without a client timeout (``conn.timeout <= 0``, mavutil's
    default): the datagram to every client that has sent to it, a socket error ending the send as mavutil's does;
    with a timeout, mavutil's own ``write``. To be set as the connection's ``write`` (``mav.file`` is the
    connection)."""
    general = type(conn).write
    port = conn.port
    clients = conn.clients

    def write(buf: bytes) -> None:
        if conn.timeout > 0 or conn.clients is not clients or conn.port is not port:
            general(conn, buf)
            return
        try:
            for address in clients:
                port.sendto(buf, address)
        except OSError:
            pass

    return write

