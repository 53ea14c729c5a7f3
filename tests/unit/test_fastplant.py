"""fc.mavlink.fastplant.StateReader (fc's hot plant read) == mavlean.Parser + plantlink.decode_state, on simlink's
datagrams and on every kind of damage to them: same frames, same states, same counters."""

from __future__ import annotations

import math

import numpy as np

from fc.mavlink.fastplant import StateReader
from mavlean import Encoder, Parser
from mavlean.codec import MSG_ID_ODOMETRY
from mavlean.layout import get_layout
from sitl_common import plantlink


def datagrams(rng: np.random.Generator, count: int) -> list[bytes]:
    out = []
    for k in range(count):
        enc = Encoder(int(rng.integers(256)), int(rng.integers(256)), seq=int(rng.integers(256)))
        fields = list(rng.normal(0.0, [0.1, 10.0, 1e4][k % 3], 24))
        if k % 5 == 0:
            fields[11:24] = [0.0] * 13  # zeros at the ODOMETRY payload's end: truncated frames
        if k % 9 == 0:
            fields[int(rng.integers(24))] = math.nan
        out.append(plantlink.encode_state_fields(enc, int(rng.integers(0, 2**62)), tuple(fields), bool(k % 2)))
    return out


def damaged(rng: np.random.Generator, good: bytes, k: int) -> bytes:
    data = bytearray(good)
    kind = k % 8
    if kind == 0:  # a flipped bit anywhere
        data[int(rng.integers(len(data)))] ^= 1 << int(rng.integers(8))
    elif kind == 1:  # cut short
        del data[int(rng.integers(1, len(data))):]
    elif kind == 2:  # trailing garbage
        data += bytes(rng.integers(0, 256, int(rng.integers(1, 20)), dtype=np.uint8))
    elif kind == 3:  # leading garbage
        data[:0] = bytes(rng.integers(0, 256, int(rng.integers(1, 5)), dtype=np.uint8))
    elif kind == 4:  # the "signed" incompat flag on either frame (CRC then wrong too)
        data[0 if rng.integers(2) else 12 + data[1] + 2] = 1
        data[2 if rng.integers(2) else 12 + data[1] + 2] = 1
    elif kind == 5:  # the two frames swapped
        e1 = 12 + data[1]
        data = data[e1:] + data[:e1]
    elif kind == 6:  # only one of them
        e1 = 12 + data[1]
        data = data[:e1] if rng.integers(2) else data[e1:]
    else:  # the state twice
        e1 = 12 + data[1]
        data += data[e1:]
    return bytes(data)


def same(a: object, b: object) -> bool:
    return repr(a) == repr(b)  # NaN-safe equality of the records


def check(datagram: bytes) -> None:
    reference, fast = Parser(hot_ids=(MSG_ID_ODOMETRY,)), Parser(hot_ids=(MSG_ID_ODOMETRY,))
    reader = StateReader(fast)
    expected = [f for f in reference.feed(datagram) if f.msg_id == plantlink.ID_STATE]
    got = reader.read(datagram)
    if got is None:
        frames = [f for f in fast.feed(datagram) if f.msg_id == plantlink.ID_STATE]
        assert same(frames, expected)
    else:
        frame, state = got
        assert same([frame], expected)
        try:
            ref_state = plantlink.decode_state(expected[0])
        except (ValueError, ZeroDivisionError, OverflowError):
            ref_state = None
        assert same(state, ref_state)
    assert fast.stats() == reference.stats()


def test_simlinks_datagrams_take_the_fast_path_and_decode_as_the_parser_does() -> None:
    rng = np.random.default_rng(11)
    for datagram in datagrams(rng, 400):
        assert StateReader(Parser(hot_ids=(MSG_ID_ODOMETRY,))).read(datagram) is not None
        check(datagram)


def test_damaged_datagrams_leave_the_fast_path_or_decode_identically_and_count_the_same() -> None:
    rng = np.random.default_rng(12)
    good = datagrams(rng, 200)
    for k in range(2400):
        check(damaged(rng, good[k % len(good)], k))


def test_a_longer_odometry_from_a_newer_sender_goes_to_the_parser() -> None:
    enc = Encoder(1, 200)
    sensor = plantlink.encode_state_fields(enc, 2000, tuple(range(1, 25)))
    e1 = 12 + sensor[1]
    # An ODOMETRY payload of 234 bytes (one extension byte more than our definition), CRC made right.
    layout = get_layout(MSG_ID_ODOMETRY)
    payload = bytes(range(1, 235))
    longer = enc._frame(layout.frame_key, payload)
    datagram = sensor[:e1] + longer
    reader = StateReader(Parser(hot_ids=(MSG_ID_ODOMETRY,)))
    assert reader.read(datagram) is None
    check(datagram)
