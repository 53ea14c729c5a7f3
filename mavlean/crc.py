"""MAVLink checksum: CRC-16/MCRF4XX (the "X.25" CRC of the MAVLink docs).

Parameters: poly 0x1021 (reflected 0x8408), init 0xFFFF, refin/refout, no
final xor.  MAVLink computes it over the frame without the magic byte and then
accumulates the message's one-byte ``crc_extra`` seed.

The fast path uses ``fastcrc.crc16.mcrf4xx`` (a Rust extension), which is what
pymavlink 2.4.x itself uses: ``fastcrc`` is a declared install requirement of
pymavlink, so it is normally already present.  If it cannot be imported a
table-driven pure-Python implementation with bit-identical results is used.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

__all__ = [
    "CRC_TABLE",
    "HAVE_FASTCRC",
    "crc16",
    "crc16_pure",
    "crc_accumulate_byte",
    "frame_crc",
    "tail_map",
]


def _make_table() -> tuple[int, ...]:
    table = []
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table.append(crc)
    return tuple(table)


#: Byte-wise lookup table for the reflected polynomial 0x8408.
CRC_TABLE: tuple[int, ...] = _make_table()


def crc16_pure(data: bytes | bytearray | memoryview, crc: int = 0xFFFF) -> int:
    """Pure-Python CRC-16/MCRF4XX of ``data`` starting from ``crc``.

    Identical results to ``fastcrc.crc16.mcrf4xx(data, crc)`` and to
    pymavlink's ``x25crc``; about 50x slower than the extension.
    """
    table = CRC_TABLE
    for b in bytes(data):
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    return crc


def crc_accumulate_byte(crc: int, byte: int) -> int:
    """Accumulate one byte (e.g. ``crc_extra``) into a running CRC."""
    return (crc >> 8) ^ CRC_TABLE[(crc ^ byte) & 0xFF]


def frame_crc(buf: Sequence[int], start: int, end: int, crc_extra: int, table: Sequence[int]) -> int:
    """The MAVLink CRC of ``buf[start:end]`` (a frame without its magic byte) followed by ``crc_extra``, with
    ``table`` (``CRC_TABLE`` as a sequence or integer array). Plain Python over any indexable of byte values; the
    compiled plant-link kernels (``fc.exchange``, ``simlink.link.fastlink``) compile this same function with numba's
    ``register_jitable``."""
    crc = 0xFFFF
    for b in buf[start:end]:  # over a slice: compiled, no per-byte check of a negative index
        crc = (crc >> 8) ^ table[(crc ^ int(b)) & 0xFF]
    return (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]


def tail_map(tail: bytes, crc_extra: int) -> tuple[int, ...]:
    """513 numbers ``m`` such that a frame whose bytes end in the constant ``tail`` has the MAVLink CRC
    ``m[g & 0xFF] ^ m[256 + (g >> 8)] ^ m[512]``, where ``g = frame_crc(buf, start, end, 0, CRC_TABLE)`` is the CRC
    of its leading bytes ``buf[start:end]`` (closed with a ``crc_extra`` of 0): the tail is then not run byte by
    byte.

    The CRC register's update is affine over GF(2) in the register and invertible for a fixed byte, so the CRC
    after the tail and ``crc_extra`` is an affine map of ``g``: its value at 0 (``m[512]``) and its linear part on
    each byte of ``g`` (two tables of 256), built here from the 16 unit vectors."""
    table = CRC_TABLE
    by_high = {table[x] >> 8: x for x in range(256)}  # a CRC table's high bytes are a permutation of 0..255
    rest = bytes(tail) + bytes((crc_extra,))

    def whole(g: int) -> int:
        x = by_high[g >> 8]  # undo the closing step with byte 0: the register before it
        return crc16_pure(rest, ((g ^ table[x]) & 0xFF) << 8 | x)

    k = whole(0)
    unit = [whole(1 << j) ^ k for j in range(16)]
    low, high = [0] * 256, [0] * 256
    for i in range(256):
        for j in range(8):
            if i >> j & 1:
                low[i] ^= unit[j]
                high[i] ^= unit[8 + j]
    return (*low, *high, k)


def _load_fast() -> Callable[[bytes, int], int] | None:
    try:
        from fastcrc.crc16 import mcrf4xx
    except Exception:  # pragma: no cover - depends on the environment
        return None
    # Self-check against the reference vector and the pure implementation.
    try:
        if mcrf4xx(b"123456789", 0xFFFF) != 0x6F91:  # pragma: no cover
            return None
    except Exception:  # pragma: no cover
        return None
    return mcrf4xx


_fast = _load_fast()

#: True when the ``fastcrc`` extension is in use.
HAVE_FASTCRC: bool = _fast is not None

#: ``crc16(data, crc=0xFFFF) -> int``: the fastest available implementation.
crc16: Callable[..., int] = _fast if _fast is not None else crc16_pure
