"""Wire layouts derived from pymavlink's generated classes, each on its first lookup.

Nothing here is hand-copied from the MAVLink XML: for every class in
``pymavlink.dialects.v20.common.mavlink_map`` we read

* ``fieldnames`` - fields in XML (definition) order; this is also the order of
  the generated ``__init__`` parameters,
* ``ordered_fieldnames`` - fields in wire order (base fields sorted by type
  size, then the extension fields in XML order, unsorted),
* ``fieldtypes`` - C types, **in XML order** (indexed like ``fieldnames``),
* ``array_lengths`` - **in wire order** (indexed like ``ordered_fieldnames``),
  0 for scalars,
* ``crc_extra`` and ``id``,

build the little-endian ``struct`` format from them, and cross-check it against
the class's own precompiled ``unpacker.format``.  Extension fields are the
``__init__`` parameters that have a default value (pymavlink gives exactly the
extensions a default of 0); they always form a suffix of the wire order.
"""

from __future__ import annotations

import struct
from collections import namedtuple
from collections.abc import Callable, Mapping, Sequence
from operator import itemgetter
from types import MappingProxyType
from typing import Any, NamedTuple

from pymavlink.dialects.v20 import common as _dialect

__all__ = [
    "CRC_EXTRAS",
    "LAYOUTS",
    "LAYOUTS_BY_NAME",
    "MessageLayout",
    "get_layout",
    "layout_from_class",
]

_TYPE_CODES: Mapping[str, str] = MappingProxyType(
    {
        "char": "s",
        "uint8_t": "B",
        "int8_t": "b",
        "uint16_t": "H",
        "int16_t": "h",
        "uint32_t": "I",
        "int32_t": "i",
        "uint64_t": "Q",
        "int64_t": "q",
        "float": "f",
        "double": "d",
    }
)


class MessageLayout(NamedTuple):
    """Precompiled description of one message's MAVLink 2 payload.

    ``packer`` packs/unpacks the *flat wire-order* value tuple: fields in
    ``wire_fieldnames`` order with numeric arrays expanded element by element
    (char arrays are one ``bytes`` item), exactly like pymavlink's
    ``unpacker``.  ``record`` is a namedtuple type whose fields follow
    pymavlink's ``fieldnames`` (XML order), numeric arrays as tuples.
    """

    msg_id: int
    name: str
    crc_extra: int
    packer: struct.Struct
    #: Full payload size, extensions included (the MAVLink 2 maximum).
    size: int
    #: Payload size without the extension fields (the MAVLink 1 size).
    base_size: int
    fieldnames: tuple[str, ...]
    wire_fieldnames: tuple[str, ...]
    #: C type per field, wire order.
    wire_fieldtypes: tuple[str, ...]
    #: Array length per field, wire order (0 = scalar).
    wire_array_lengths: tuple[int, ...]
    extension_fields: tuple[str, ...]
    record: type
    #: flat wire-order tuple -> field values in ``fieldnames`` order.
    to_record_items: Callable[[tuple[Any, ...]], tuple[Any, ...]]
    #: ``pack_fields(*values, **fields) -> bytes``: full (untruncated)
    #: payload; arguments in ``fieldnames`` order or by name, numeric arrays
    #: as sequences, extension fields default to 0.
    pack_fields: Callable[..., bytes]
    #: True if the message has ``char`` fields (their trailing NULs are
    #: stripped on decode, as pymavlink does).
    has_char: bool
    #: ``(msgid as 3 little-endian header bytes, bytes([crc_extra]))``.
    frame_key: tuple[bytes, bytes]

    def unpack_payload(self, payload: bytes) -> Any:
        """Decode a (possibly truncated or over-long) payload into ``record``."""
        size = self.size
        n = len(payload)
        if n < size:
            payload = payload + bytes(size - n)
        flat = self.packer.unpack_from(payload, 0)
        return self.to_record(flat)

    def to_record(self, flat: tuple[Any, ...]) -> Any:
        """Convert a flat wire-order tuple into a ``record`` instance."""
        items = self.to_record_items(flat)
        if self.has_char:
            items = tuple(v.rstrip(b"\x00") if isinstance(v, bytes) else v for v in items)
        return tuple.__new__(self.record, items)

    def flatten(self, values: Mapping[str, Any]) -> tuple[Any, ...]:
        """Flat wire-order tuple from a mapping of field name -> value.

        Missing extension fields default to 0; numeric arrays must be
        sequences of exactly the declared length.
        """
        wire = zip(self.wire_fieldnames, self.wire_array_lengths, self.wire_fieldtypes, strict=True)
        return _flatten(self.name, tuple(wire), self.extension_fields, values)


def _flatten(
    msgname: str,
    wire: Sequence[tuple[str, int, str]],
    extensions: Sequence[str],
    values: Mapping[str, Any],
) -> tuple[Any, ...]:
    flat: list[Any] = []
    for name, alen, ctype in wire:
        if name in values:
            v = values[name]
        elif name in extensions:
            v = b"" if ctype == "char" else ((0,) * alen if alen else 0)
        else:
            raise TypeError(f"{msgname}: missing field {name!r}")
        if alen and ctype != "char":
            if len(v) != alen:
                raise ValueError(f"{msgname}.{name}: expected {alen} elements, got {len(v)}")
            flat.extend(v)
        else:
            flat.append(v)
    return tuple(flat)


def _code(ctype: str, alen: int) -> str:
    """struct code of one field (numeric arrays repeat, char arrays are 'Ns')."""
    if ctype == "char":
        return f"{alen}s" if alen else "c"
    code = _TYPE_CODES[ctype]
    return f"{alen}{code}" if alen else code


def _item_plan(cls: type) -> list[Any]:
    """itemgetter keys mapping the flat wire tuple to XML-ordered values."""
    wire_names = list(cls.ordered_fieldnames)
    xml_types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    offsets: dict[str, Any] = {}
    pos = 0
    for name, alen in zip(wire_names, cls.array_lengths, strict=True):
        if alen and xml_types[name] != "char":
            offsets[name] = slice(pos, pos + alen)
            pos += alen
        else:
            offsets[name] = pos
            pos += 1
    return [offsets[name] for name in cls.fieldnames]


def _make_getter(keys: Sequence[Any]) -> Callable[[tuple[Any, ...]], tuple[Any, ...]]:
    if len(keys) == 1:
        single = itemgetter(keys[0])
        return lambda flat: (single(flat),)
    return itemgetter(*keys)


def _make_pack_fields(
    name: str,
    st: struct.Struct,
    fieldnames: Sequence[str],
    wire: Sequence[tuple[str, int, str]],
    extensions: Sequence[str],
) -> Callable[..., bytes]:
    """Build ``pack(<fields in pymavlink order>) -> bytes`` for one message.

    The parameters are the message's ``fieldnames`` (the order of pymavlink's
    ``MAVLink_<name>_message.__init__``), usable positionally or by keyword;
    extension fields default to zero. The result is ``struct.pack`` of the
    wire-order values with numeric arrays expanded, i.e. the same bytes
    pymavlink's ``pack`` builds. Array lengths are only checked through the
    total item count ``struct`` sees.
    """
    index = {f: i for i, f in enumerate(fieldnames)}
    # Wire order as (position in the pymavlink argument list, is a numeric array).
    plan = tuple((index[f], bool(alen) and ctype != "char") for f, alen, ctype in wire)
    defaults: dict[str, Any] = {}
    for f, alen, ctype in wire:
        if f in extensions:
            defaults[f] = b"" if ctype == "char" else ((0,) * alen if alen else 0)
    n_fields = len(fieldnames)
    pack = st.pack

    def pack_fields(*args: Any, **kwargs: Any) -> bytes:
        if kwargs or len(args) != n_fields:
            if len(args) > n_fields:
                raise TypeError(f"{name}: {len(args)} positional values for {n_fields} fields")
            values = dict(zip(fieldnames, args))
            for key, value in kwargs.items():
                if key not in index:
                    raise TypeError(f"{name}: unknown field {key!r}")
                if key in values:
                    raise TypeError(f"{name}: field {key!r} given twice")
                values[key] = value
            missing = [f for f in fieldnames if f not in values and f not in defaults]
            if missing:
                raise TypeError(f"{name}: missing field(s) {missing}")
            args = tuple(values[f] if f in values else defaults[f] for f in fieldnames)
        flat: list[Any] = []
        for i, is_array in plan:
            if is_array:
                flat.extend(args[i])
            else:
                flat.append(args[i])
        return pack(*flat)

    pack_fields.__doc__ = f"Full (untruncated) {name} payload; args in pymavlink field order."
    return pack_fields


def _build(cls: type) -> MessageLayout:
    xml_types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    wire_types = tuple(xml_types[n] for n in cls.ordered_fieldnames)
    alens = tuple(int(a) for a in cls.array_lengths)
    fmt = "<" + "".join(_code(t, a) for t, a in zip(wire_types, alens, strict=True))
    if fmt != cls.unpacker.format:
        raise RuntimeError(
            f"mavlean: derived layout {fmt!r} for {cls.msgname} does not match "
            f"pymavlink's {cls.unpacker.format!r}"
        )
    st = struct.Struct(fmt)
    # The generated __init__(self, <fieldnames...>) gives defaults (0) to
    # exactly the extension fields.
    code = cls.__init__.__code__
    params = code.co_varnames[1 : code.co_argcount]
    if list(params) != list(cls.fieldnames):
        raise RuntimeError(f"mavlean: unexpected __init__ signature for {cls.msgname}")
    n_defaults = len(cls.__init__.__defaults__ or ())
    extensions = tuple(params[len(params) - n_defaults :])
    wire_names = tuple(cls.ordered_fieldnames)
    n_base = len(wire_names) - len(extensions)
    if wire_names[n_base:] != extensions:
        raise RuntimeError(f"mavlean: extensions of {cls.msgname} are not a wire-order suffix")
    base_fmt = "<" + "".join(_code(t, a) for t, a in zip(wire_types[:n_base], alens[:n_base], strict=True))
    keys = _item_plan(cls)
    record = namedtuple(cls.msgname, cls.fieldnames)
    record.__doc__ = f"Decoded {cls.msgname} (id {cls.id}); fields in pymavlink order."
    wire = list(zip(wire_names, alens, wire_types, strict=True))
    return MessageLayout(
        msg_id=int(cls.id),
        name=str(cls.msgname),
        crc_extra=int(cls.crc_extra),
        packer=st,
        size=st.size,
        base_size=struct.calcsize(base_fmt),
        fieldnames=tuple(cls.fieldnames),
        wire_fieldnames=wire_names,
        wire_fieldtypes=wire_types,
        wire_array_lengths=alens,
        extension_fields=extensions,
        record=record,
        to_record_items=_make_getter(keys),
        pack_fields=_make_pack_fields(cls.msgname, st, cls.fieldnames, wire, extensions),
        has_char="char" in wire_types,
        frame_key=(int(cls.id).to_bytes(3, "little"), bytes((int(cls.crc_extra),))),
    )


class _Lazy(dict):  # type: ignore[type-arg]
    """A read-only mapping (behind ``MappingProxyType``) of every key in ``ids`` to ``build(ids[key])``, built on
    the key's first lookup and kept: a process derives the layouts it uses (a dozen), not all ~210 (~40 ms of
    every start). A lookup of a built key is a plain dict lookup."""

    def __init__(self, ids: Mapping[Any, int], build: Callable[[int], MessageLayout]) -> None:
        super().__init__()
        self._ids = ids
        self._make = build

    def __missing__(self, key: Any) -> MessageLayout:
        layout = self._make(self._ids[key])  # (KeyError: not a message of the dialect)
        dict.__setitem__(self, key, layout)
        return layout

    def __contains__(self, key: object) -> bool:
        return key in self._ids

    def __iter__(self) -> Any:
        return iter(self._ids)

    def __len__(self) -> int:
        return len(self._ids)

    def get(self, key: Any, default: Any = None) -> Any:
        return self[key] if key in self._ids else default

    def keys(self) -> Any:
        return self._ids.keys()

    def values(self) -> Any:
        return [self[k] for k in self._ids]

    def items(self) -> Any:
        return [(k, self[k]) for k in self._ids]


_CLASSES: Mapping[int, type] = {int(mid): cls for mid, cls in sorted(_dialect.mavlink_map.items())}

#: Layout of every message of the common dialect, by message id (read-only).
LAYOUTS: Mapping[int, MessageLayout] = MappingProxyType(_Lazy({mid: mid for mid in _CLASSES},
                                                              lambda mid: _build(_CLASSES[mid])))

#: Same layouts keyed by message name, e.g. ``"ODOMETRY"``.
LAYOUTS_BY_NAME: Mapping[str, MessageLayout] = MappingProxyType(
    _Lazy({str(cls.msgname): mid for mid, cls in _CLASSES.items()}, LAYOUTS.__getitem__))

#: Every message's CRC extra by id (what a parser needs of the messages whose fields it does not decode).
CRC_EXTRAS: Mapping[int, int] = MappingProxyType({mid: int(cls.crc_extra) for mid, cls in _CLASSES.items()})


def layout_from_class(cls: type) -> MessageLayout:
    """The layout of one pymavlink generated message class of any dialect (e.g. ``development``'s standard-modes
    messages, which ``common`` lacks), derived and cross-checked as the common dialect's are. It is not added to
    :data:`LAYOUTS` (the parser knows the common dialect only)."""
    return _build(cls)


def get_layout(msg: int | str) -> MessageLayout:
    """Layout for a message id or name; raises ``KeyError`` if unknown."""
    if isinstance(msg, str):
        return LAYOUTS_BY_NAME[msg.upper()]
    return LAYOUTS[msg]
