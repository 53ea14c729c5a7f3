"""Tests for mavlean: byte identity with pymavlink, decoding, robustness."""

from __future__ import annotations

import inspect
import math
import struct
from typing import Any

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2
from pymavlink.generator.mavcrc import x25crc_slow

import mavlean
import mavlean.codec
from mavlean import crc as mcrc
from mavlean.layout import LAYOUTS, MessageLayout, get_layout

HOT = {
    "HIL_ACTUATOR_CONTROLS": "hil_actuator_controls",
    "ODOMETRY": "odometry",
    "HIL_SENSOR": "hil_sensor",
}
GENERIC = ["SYSTEM_TIME", "HEARTBEAT", "COMMAND_LONG", "STATUSTEXT", "PARAM_SET", "ATTITUDE"]

_INT_RANGES = {
    "uint8_t": (0, 2**8 - 1),
    "int8_t": (-(2**7), 2**7 - 1),
    "uint16_t": (0, 2**16 - 1),
    "int16_t": (-(2**15), 2**15 - 1),
    "uint32_t": (0, 2**32 - 1),
    "int32_t": (-(2**31), 2**31 - 1),
    "uint64_t": (0, 2**64 - 1),
    "int64_t": (-(2**63), 2**63 - 1),
}


# --------------------------------------------------------------------------
# helpers


class _Capture:
    """File-like sink for pymavlink's MAVLink.send."""

    def __init__(self) -> None:
        self.frames: list[bytes] = []

    def write(self, buf: bytes) -> None:
        self.frames.append(bytes(buf))


def _pymav(sysid: int = 1, compid: int = 1) -> tuple[mavlink2.MAVLink, _Capture]:
    cap = _Capture()
    return mavlink2.MAVLink(cap, srcSystem=sysid, srcComponent=compid), cap


def _rand_scalar(rng: np.random.Generator, ctype: str, p_zero: float) -> Any:
    if rng.random() < p_zero:
        return 0 if ctype not in ("float", "double") else 0.0
    if ctype in ("float", "double"):
        r = rng.random()
        if r < 0.02:
            return math.nan
        if r < 0.04:
            return math.inf if r < 0.03 else -math.inf
        if r < 0.06:
            return -0.0
        return float(rng.standard_normal() * 10.0 ** rng.integers(-6, 7))
    lo, hi = _INT_RANGES[ctype]
    # rng.integers is limited to int64; build wide values from two draws.
    span = hi - lo
    v = int(rng.integers(0, 2**32)) << 32 | int(rng.integers(0, 2**32))
    return lo + v % (span + 1)


def random_fields(layout: MessageLayout, rng: np.random.Generator, p_zero: float = 0.25) -> dict[str, Any]:
    """Random values for every field (pymavlink names, arrays as lists)."""
    kinds = dict(
        zip(
            layout.wire_fieldnames,
            zip(layout.wire_array_lengths, layout.wire_fieldtypes, strict=True),
            strict=True,
        )
    )
    out: dict[str, Any] = {}
    for name in layout.fieldnames:
        alen, ctype = kinds[name]
        if ctype == "char":
            n = int(rng.integers(0, max(alen, 1) + 1)) if rng.random() > p_zero else 0
            out[name] = bytes(rng.integers(32, 127, size=n, dtype=np.uint8))
        elif alen:
            out[name] = [_rand_scalar(rng, ctype, p_zero) for _ in range(alen)]
        else:
            out[name] = _rand_scalar(rng, ctype, p_zero)
    return out


def pymav_frame(layout: MessageLayout, fields: dict[str, Any], mav: mavlink2.MAVLink) -> bytes:
    """What pymavlink packs for these values at the current ``mav.seq``."""
    cls = mavlink2.mavlink_map[layout.msg_id]
    return cls(**fields).pack(mav)


def f32(v: float) -> float:
    """Round to float32 like the wire does."""
    return struct.unpack("<f", struct.pack("<f", v))[0]


def same(a: Any, b: Any) -> bool:
    """Equality where NaN == NaN and sequences compare element-wise."""
    if isinstance(a, (list, tuple)) and isinstance(b, (list, tuple)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


def expected_decoded(layout: MessageLayout, fields: dict[str, Any]) -> dict[str, Any]:
    """Values a receiver must see: float32 rounding, NUL-free char arrays."""
    types = dict(zip(layout.wire_fieldnames, layout.wire_fieldtypes, strict=True))
    out = {}
    for name, v in fields.items():
        t = types[name]
        if t == "float":
            v = [f32(x) for x in v] if isinstance(v, list) else f32(v)
        if isinstance(v, list):
            v = tuple(v)
        out[name] = v
    return out


def encode_ours(enc: mavlean.Encoder, name: str, fields: dict[str, Any]) -> bytes:
    if name in HOT:
        return getattr(enc, HOT[name])(**fields)
    return enc.encode_fields(name, **fields)


# --------------------------------------------------------------------------
# CRC and layouts


def test_crc_reference_vector_and_backends_agree() -> None:
    assert mcrc.crc16_pure(b"123456789") == 0x6F91
    assert mavlean.crc16(b"123456789") == 0x6F91
    rng = np.random.default_rng(1)
    for n in [0, 1, 2, 7, 64, 255, 1000]:
        data = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
        ref = x25crc_slow(data).crc
        assert mcrc.crc16_pure(data) == ref
        assert mavlean.crc16(data) == ref
        seed = int(rng.integers(0, 2**16))
        assert mcrc.crc16_pure(data, seed) == mavlean.crc16(data, seed)
        for b in (0, 91, 255):
            assert mcrc.crc_accumulate_byte(ref, b) == x25crc_slow(data + bytes([b])).crc


def test_frame_crc_is_the_crc_of_the_span_then_crc_extra_in_python_and_compiled() -> None:
    # The one CRC loop the compiled plant-link kernels (fc.exchange, simlink.link.fastlink) compile.
    from numba import njit

    compiled = njit(mcrc.frame_crc)
    table = np.array(mcrc.CRC_TABLE, dtype=np.int64)
    rng = np.random.default_rng(2)
    for n in [12, 40, 300]:
        frame = rng.integers(0, 256, size=n, dtype=np.uint8)
        for start, end, extra in ((1, n - 2, 0), (1, n // 2, 124), (3, n, 255)):
            ref = x25crc_slow(frame[start:end].tobytes() + bytes([extra])).crc
            assert mcrc.frame_crc(frame.tobytes(), start, end, extra, mcrc.CRC_TABLE) == ref
            assert compiled(frame, start, end, extra, table) == ref


def test_tail_map_gives_a_frames_crc_from_the_crc_of_its_leading_bytes() -> None:
    # What simlink's state datagram does with ODOMETRY's constant tail (plantlink.frame_into's tail_crc).
    rng = np.random.default_rng(4)
    for n_head, n_tail, extra in ((1, 1, 0), (9, 170, 50), (69, 173, 255), (40, 3, 124)):
        tail = rng.integers(0, 256, size=n_tail, dtype=np.uint8).tobytes()
        m = mcrc.tail_map(tail, extra)
        assert len(m) == 513
        for _ in range(20):
            head = rng.integers(0, 256, size=n_head, dtype=np.uint8).tobytes()
            g = mcrc.frame_crc(head, 0, n_head, 0, mcrc.CRC_TABLE)
            assert m[g & 0xFF] ^ m[256 + (g >> 8)] ^ m[512] == x25crc_slow(head + tail + bytes([extra])).crc


def test_pure_python_crc_fallback_end_to_end(monkeypatch: pytest.MonkeyPatch) -> None:
    rng = np.random.default_rng(2)
    layout = get_layout("ODOMETRY")
    fields = [random_fields(layout, rng) for _ in range(20)]
    fast = [mavlean.Encoder(1, 2).odometry(**f) for f in fields]
    monkeypatch.setattr(mavlean.codec, "crc16", mcrc.crc16_pure)
    assert [mavlean.Encoder(1, 2).odometry(**f) for f in fields] == fast
    assert [f.raw for f in mavlean.Parser().feed(b"".join(fast))] == fast


def _crc_extra(layout: MessageLayout) -> int:
    """MAVLink's crc_extra recomputed from our derived layout (mavparse algorithm)."""
    crc = x25crc_slow((layout.name + " ").encode())
    n_base = len(layout.wire_fieldnames) - len(layout.extension_fields)
    for i in range(n_base):
        crc.accumulate((layout.wire_fieldtypes[i] + " ").encode())
        crc.accumulate((layout.wire_fieldnames[i] + " ").encode())
        if layout.wire_array_lengths[i]:
            crc.accumulate(bytes([layout.wire_array_lengths[i]]))
    return (crc.crc & 0xFF) ^ (crc.crc >> 8)


def test_layouts_cover_dialect_and_match_pymavlink() -> None:
    assert set(LAYOUTS) == set(mavlink2.mavlink_map)
    for mid, layout in LAYOUTS.items():
        cls = mavlink2.mavlink_map[mid]
        assert layout.msg_id == mid == cls.id
        assert layout.packer.format == cls.unpacker.format
        assert layout.size == cls.unpacker.size
        assert layout.fieldnames == tuple(cls.fieldnames)
        assert layout.wire_fieldnames == tuple(cls.ordered_fieldnames)
        # Recomputing crc_extra from our wire order, C types, array lengths
        # and extension split checks the whole derivation.
        assert _crc_extra(layout) == layout.crc_extra == cls.crc_extra, layout.name
        assert layout.base_size <= layout.size


def test_hot_layout_details() -> None:
    odo = get_layout("ODOMETRY")
    assert odo.msg_id == mavlean.MSG_ID_ODOMETRY == 331
    assert odo.extension_fields == ("reset_counter", "estimator_type", "quality")
    assert (odo.base_size, odo.size) == (230, 233)
    # base fields sorted by size, then frame ids, then extensions in XML order
    assert odo.wire_fieldnames[-5:] == (
        "frame_id",
        "child_frame_id",
        "reset_counter",
        "estimator_type",
        "quality",
    )
    act = get_layout(93)
    assert act.wire_fieldnames == ("time_usec", "flags", "controls", "mode")
    assert (act.base_size, act.size) == (81, 81)
    sens = get_layout("hil_sensor")
    assert sens.extension_fields == ("id",)
    assert (sens.base_size, sens.size) == (64, 65)


def test_layout_helpers() -> None:
    layout = get_layout("ODOMETRY")
    rng = np.random.default_rng(5)
    fields = random_fields(layout, rng, p_zero=0.5)
    payload = layout.pack_fields(**fields)
    assert len(payload) == layout.size
    flat = layout.flatten(fields)
    assert layout.packer.pack(*flat) == payload
    expected = expected_decoded(layout, fields)
    for data in (payload, payload.rstrip(b"\x00"), payload + b"\x01\x02"):
        rec = layout.unpack_payload(data)
        assert all(same(getattr(rec, n), expected[n]) for n in layout.fieldnames)
    no_ext = {k: v for k, v in fields.items() if k not in layout.extension_fields}
    assert layout.flatten(no_ext)[-3:] == (0, 0, 0)
    with pytest.raises(TypeError, match="missing field 'x'"):
        layout.flatten({k: v for k, v in fields.items() if k != "x"})
    with pytest.raises(ValueError, match="expected 4 elements"):
        layout.flatten({**fields, "q": [1.0, 0.0]})
    with pytest.raises(KeyError):
        get_layout("NO_SUCH_MESSAGE")


@pytest.mark.parametrize("name", sorted(HOT))
def test_encoder_method_signature_matches_layout(name: str) -> None:
    params = inspect.signature(getattr(mavlean.Encoder, HOT[name])).parameters
    names = [p for p in params if p != "self"]
    assert names == list(get_layout(name).fieldnames)
    assert all(params[p].kind is inspect.Parameter.KEYWORD_ONLY for p in names)


# --------------------------------------------------------------------------
# byte identity


@pytest.mark.parametrize("name", sorted(HOT) + GENERIC)
def test_byte_identical_to_pymavlink_random_values(name: str) -> None:
    layout = get_layout(name)
    rng = np.random.default_rng(layout.msg_id)
    lengths = set()
    for trial in range(400):
        sysid, compid, seq = (int(v) for v in rng.integers(0, 256, size=3))
        fields = random_fields(layout, rng, p_zero=(0.0, 0.25, 0.9)[trial % 3])
        mav, _ = _pymav(sysid, compid)
        mav.seq = seq
        expected = pymav_frame(layout, fields, mav)
        enc = mavlean.Encoder(sysid, compid, seq=seq)
        assert encode_ours(enc, name, fields) == expected, (name, trial, fields)
        assert enc.seq == (seq + 1) % 256
        lengths.add(len(expected))
    assert len(lengths) >= 3  # truncation produced several frame lengths


@pytest.mark.parametrize("name", sorted(HOT) + GENERIC)
def test_generic_encode_wire_order_and_payload(name: str) -> None:
    layout = get_layout(name)
    rng = np.random.default_rng(7 + layout.msg_id)
    for _ in range(50):
        fields = random_fields(layout, rng)
        mav, _ = _pymav(42, 17)
        expected = pymav_frame(layout, fields, mav)
        flat = layout.flatten(fields)
        assert mavlean.Encoder(42, 17).encode(layout.msg_id, flat) == expected
        assert mavlean.Encoder(42, 17).encode_fields(layout.msg_id, **fields) == expected
        payload = layout.pack_fields(**fields)
        assert mavlean.Encoder(42, 17).encode_payload(layout.msg_id, payload) == expected


def test_sequence_numbers_match_pymavlink_send_and_wrap() -> None:
    rng = np.random.default_rng(3)
    layout = get_layout("HIL_ACTUATOR_CONTROLS")
    mav, cap = _pymav(1, 190)
    enc = mavlean.Encoder(1, 190)
    ours = []
    for _ in range(600):
        fields = random_fields(layout, rng)
        mav.send(mavlink2.MAVLink_hil_actuator_controls_message(**fields))
        ours.append(enc.hil_actuator_controls(**fields))
    assert ours == cap.frames
    assert [f[4] for f in ours] == [i % 256 for i in range(600)]
    assert enc.seq == mav.seq == 600 % 256

    enc = mavlean.Encoder(1, 1, seq=254)
    seqs = [enc.encode_fields("SYSTEM_TIME", time_unix_usec=1, time_boot_ms=2)[4] for _ in range(4)]
    assert seqs == [254, 255, 0, 1]
    enc.seq = 300
    assert enc.seq == 44


def test_truncation_cases() -> None:
    mav, _ = _pymav(1, 1)
    enc = mavlean.Encoder(1, 1)

    def check(name: str, fields: dict[str, Any], payload_len: int) -> bytes:
        mav.seq = enc.seq
        ours = encode_ours(enc, name, fields)
        assert ours == pymav_frame(get_layout(name), fields, mav)
        assert ours[1] == payload_len
        assert len(ours) == 12 + payload_len
        return ours

    # all-zero payload: MAVLink keeps one byte
    zero_act = {"time_usec": 0, "controls": [0.0] * 16, "mode": 0, "flags": 0}
    assert check("HIL_ACTUATOR_CONTROLS", zero_act, 1)[10] == 0
    # only the first byte non-zero
    check("HIL_ACTUATOR_CONTROLS", {**zero_act, "time_usec": 5}, 1)
    # trailing zero controls and mode=0 are cut inside the controls array
    check("HIL_ACTUATOR_CONTROLS", {**zero_act, "time_usec": 1, "controls": [0.5] + [0.0] * 15}, 20)
    check("HIL_ACTUATOR_CONTROLS", {**zero_act, "mode": 1}, 81)
    # float 1.0 is 00 00 80 3f: no zero tail; 2**-149 (denormal) is 01 00 00 00
    check("HIL_ACTUATOR_CONTROLS", {**zero_act, "controls": [0.0] * 15 + [2.0**-149]}, 77)

    odo = {
        "time_usec": 10,
        "frame_id": 1,
        "child_frame_id": 8,
        "x": 1.0,
        "y": 2.0,
        "z": 3.0,
        "q": [1.0, 0.0, 0.0, 0.0],
        "vx": 0.0,
        "vy": 0.0,
        "vz": 0.0,
        "rollspeed": 0.0,
        "pitchspeed": 0.0,
        "yawspeed": 0.0,
        "pose_covariance": [0.0] * 21,
        "velocity_covariance": [0.0] * 21,
    }
    # extensions all zero: truncated to the base length
    check("ODOMETRY", odo, 230)
    check("ODOMETRY", {**odo, "reset_counter": 1}, 231)
    check("ODOMETRY", {**odo, "estimator_type": 3}, 232)
    check("ODOMETRY", {**odo, "quality": -1}, 233)
    # frame ids zero too: the zero tail reaches into the floats
    check("ODOMETRY", {**odo, "frame_id": 0, "child_frame_id": 0}, 24)  # ends at q[0]

    sens = dict.fromkeys(get_layout("HIL_SENSOR").fieldnames, 0.0)
    sens.update(time_usec=0, fields_updated=0, id=0)
    check("HIL_SENSOR", sens, 1)
    check("HIL_SENSOR", {**sens, "fields_updated": 1}, 61)
    check("HIL_SENSOR", {**sens, "id": 2}, 65)


def test_odometry_none_covariance_is_unknown_nan() -> None:
    enc = mavlean.Encoder(1, 1)
    kw: dict[str, Any] = {
        "time_usec": 1,
        "frame_id": 1,
        "child_frame_id": 8,
        "x": 0.0,
        "y": 0.0,
        "z": 0.0,
        "q": (1.0, 0.0, 0.0, 0.0),
        "vx": 0.0,
        "vy": 0.0,
        "vz": 0.0,
        "rollspeed": 0.0,
        "pitchspeed": 0.0,
        "yawspeed": 0.0,
    }
    frame = enc.odometry(**kw)
    (f,) = mavlean.Parser().feed(frame)
    for cov in (f.fields.pose_covariance, f.fields.velocity_covariance):
        assert math.isnan(cov[0])
        assert cov[1:] == (0.0,) * 20
    nan_cov = [math.nan] + [0.0] * 20
    mav, _ = _pymav(1, 1)
    expected = mavlink2.MAVLink_odometry_message(
        **kw, pose_covariance=nan_cov, velocity_covariance=nan_cov
    ).pack(mav)
    enc.seq = 0
    assert enc.odometry(**kw) == expected
    assert len(mavlean.UNKNOWN_COVARIANCE) == 21


def test_encoder_argument_validation() -> None:
    with pytest.raises(ValueError):
        mavlean.Encoder(256, 1)
    with pytest.raises(ValueError):
        mavlean.Encoder(1, -1)
    enc = mavlean.Encoder(1, 1)
    with pytest.raises(TypeError):
        enc.hil_actuator_controls(1, [0.0] * 16, 0, 0)  # type: ignore[misc]
    with pytest.raises(struct.error):
        enc.hil_actuator_controls(time_usec=1, controls=[0.0] * 15, mode=0, flags=0)
    with pytest.raises(struct.error):
        enc.hil_actuator_controls(time_usec=-1, controls=[0.0] * 16, mode=0, flags=0)
    with pytest.raises(KeyError):
        enc.encode(999_999, ())
    assert enc.seq == 0  # failed encodes do not consume sequence numbers


def test_numpy_inputs_encode_identically() -> None:
    enc_a, enc_b = mavlean.Encoder(1, 1), mavlean.Encoder(1, 1)
    controls = np.linspace(-1.0, 1.0, 16)
    a = enc_a.hil_actuator_controls(time_usec=np.uint64(123), controls=controls, mode=np.uint8(129), flags=1)
    b = enc_b.hil_actuator_controls(time_usec=123, controls=controls.tolist(), mode=129, flags=1)
    assert a == b


# --------------------------------------------------------------------------
# decoding


@pytest.mark.parametrize("name", sorted(HOT))
def test_round_trip_decode(name: str) -> None:
    layout = get_layout(name)
    rng = np.random.default_rng(100 + layout.msg_id)
    parser = mavlean.Parser()
    enc = mavlean.Encoder(7, 8)
    for trial in range(300):
        fields = random_fields(layout, rng, p_zero=(0.0, 0.3, 0.95)[trial % 3])
        frame = encode_ours(enc, name, fields)
        (f,) = parser.feed(frame)
        assert (f.msg_id, f.seq, f.sysid, f.compid) == (layout.msg_id, trial % 256, 7, 8)
        assert f.raw == frame
        assert isinstance(f.fields, layout.record)
        expected = expected_decoded(layout, fields)
        for fname in layout.fieldnames:
            assert same(getattr(f.fields, fname), expected[fname]), (fname, trial)
    assert parser.stats() == {
        "frames": 300,
        "garbage_bytes": 0,
        "truncated": 0,
        "bad_flags": 0,
        "unknown_id": 0,
        "bad_crc": 0,
    }


def test_pymavlink_parses_our_frames() -> None:
    rng = np.random.default_rng(11)
    enc = mavlean.Encoder(3, 4)
    rx = mavlink2.MAVLink(None)
    for trial in range(300):
        name = (sorted(HOT) + GENERIC)[trial % (len(HOT) + len(GENERIC))]
        layout = get_layout(name)
        fields = random_fields(layout, rng)
        msgs = rx.parse_buffer(encode_ours(enc, name, fields))
        assert msgs is not None and len(msgs) == 1
        m = msgs[0]
        assert m.get_type() == name
        assert (m.get_seq(), m.get_srcSystem(), m.get_srcComponent()) == (trial % 256, 3, 4)
        expected = expected_decoded(layout, fields)
        for fname in layout.fieldnames:
            got = getattr(m, fname)
            if isinstance(got, str):  # pymavlink decodes char[] to str
                got = got.encode()
            assert same(got, expected[fname]), (name, fname)


def test_we_parse_pymavlink_frames() -> None:
    rng = np.random.default_rng(12)
    mav, cap = _pymav(9, 10)
    names = sorted(HOT) + GENERIC
    sent = []
    for trial in range(300):
        name = names[trial % len(names)]
        layout = get_layout(name)
        fields = random_fields(layout, rng)
        mav.send(mavlink2.mavlink_map[layout.msg_id](**fields))
        sent.append((layout, fields))
    parser = mavlean.Parser()
    frames = parser.feed(b"".join(cap.frames))  # one big datagram
    assert len(frames) == 300 and parser.garbage_bytes == 0
    rx = mavlink2.MAVLink(None)
    for i, (f, (layout, fields), raw) in enumerate(zip(frames, sent, cap.frames, strict=True)):
        assert (f.msg_id, f.seq, f.sysid, f.compid) == (layout.msg_id, i % 256, 9, 10)
        assert f.raw == raw
        if layout.name in HOT:
            expected = expected_decoded(layout, fields)
            assert all(same(getattr(f.fields, n), expected[n]) for n in layout.fieldnames)
        else:
            assert f.fields is None
            assert rx.decode(bytearray(f.raw)).get_type() == layout.name


def test_hot_ids_are_configurable() -> None:
    enc = mavlean.Encoder(1, 1)
    frame = enc.encode_fields("SYSTEM_TIME", time_unix_usec=1_700_000_000_000_000, time_boot_ms=1234)
    assert mavlean.Parser().feed(frame)[0].fields is None
    parser = mavlean.Parser(hot_ids=["SYSTEM_TIME", mavlean.MSG_ID_HEARTBEAT])
    assert parser.hot_ids == {mavlean.MSG_ID_SYSTEM_TIME, mavlean.MSG_ID_HEARTBEAT}
    (f,) = parser.feed(frame)
    assert f.fields == (1_700_000_000_000_000, 1234)
    assert f.fields.time_boot_ms == 1234
    st = enc.encode_fields("STATUSTEXT", severity=6, text=b"hello")
    (f,) = mavlean.Parser(hot_ids=["STATUSTEXT"]).feed(st)
    assert f.fields.text == b"hello" and f.fields.severity == 6


def test_parse_mavlink1_frames() -> None:
    rng = np.random.default_rng(13)
    mav, cap = _pymav(5, 6)
    sent = []
    for name in ("HIL_SENSOR", "HIL_ACTUATOR_CONTROLS", "HEARTBEAT") * 10:
        layout = get_layout(name)
        fields = random_fields(layout, rng)
        mav.send(mavlink2.mavlink_map[layout.msg_id](**fields), force_mavlink1=True)
        sent.append((layout, fields))
    assert all(f[0] == 0xFE for f in cap.frames)
    datagram = b"".join(cap.frames)
    parser = mavlean.Parser()
    frames = parser.feed(datagram)
    assert len(frames) == 30 and parser.garbage_bytes == 0
    for i, (f, (layout, fields)) in enumerate(zip(frames, sent, strict=True)):
        assert (f.msg_id, f.seq, f.sysid, f.compid) == (layout.msg_id, i, 5, 6)
        if f.fields is not None:
            expected = expected_decoded(layout, fields)
            assert all(same(getattr(f.fields, n), expected[n]) for n in layout.fieldnames)
    # a real MAVLink 1 sender omits extensions: HIL_SENSOR without "id" (64 bytes)
    payload = get_layout("HIL_SENSOR").pack_fields(**{**sent[0][1], "id": 0})[:64]
    body = bytes([64, 0, 5, 6, 107]) + payload
    crc = mcrc.crc_accumulate_byte(mavlean.crc16(body), get_layout(107).crc_extra)
    v1 = b"\xfe" + body + struct.pack("<H", crc)
    (f,) = mavlean.Parser().feed(v1)
    assert f.fields.id == 0 and f.fields.time_usec == sent[0][1]["time_usec"]
    assert mavlink2.MAVLink(None).decode(bytearray(v1)).get_type() == "HIL_SENSOR"
    # v1 disabled: everything is garbage, no exception
    p = mavlean.Parser(accept_v1=False)
    assert p.feed(datagram) == []
    assert p.garbage_bytes == len(datagram) and p.frames == 0


def test_parse_signed_frames() -> None:
    mav, cap = _pymav(1, 1)
    mav.signing.secret_key = bytes(range(32))
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 3
    mav.signing.timestamp = 1_000_000
    mav.hil_sensor_send(1, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 0.9, 1000.0, 0.0, 10.0, 20.0, 7)
    frame = cap.frames[0]
    assert frame[2] == 1 and len(frame) == 12 + frame[1] + 13
    parser = mavlean.Parser()
    (f,) = parser.feed(frame + frame)[:1]
    assert f.raw == frame and f.fields.fields_updated == 7
    assert parser.frames == 2 and parser.garbage_bytes == 0


def test_payload_longer_than_definition_is_accepted() -> None:
    # A sender with a newer dialect may append extension bytes.
    layout = get_layout("HIL_SENSOR")
    payload = layout.pack_fields(1, *[1.5] * 13, 3, 4) + b"\x09\x08"
    body = bytes([len(payload), 0, 0, 0, 1, 1]) + (107).to_bytes(3, "little") + payload
    crc = mcrc.crc_accumulate_byte(mavlean.crc16(body), layout.crc_extra)
    frame = b"\xfd" + body + struct.pack("<H", crc)
    parser = mavlean.Parser()
    (f,) = parser.feed(frame)
    assert f.fields.fields_updated == 3 and f.fields.id == 4 and f.fields.temperature == 1.5


def test_feed_accepts_bytes_like() -> None:
    frame = mavlean.Encoder(1, 1).hil_actuator_controls(time_usec=1, controls=[0.25] * 16, mode=1, flags=2)
    for data in (frame, bytearray(frame), memoryview(frame)):
        (f,) = mavlean.Parser().feed(data)
        assert f.fields.controls == (0.25,) * 16 and f.fields.flags == 2


# --------------------------------------------------------------------------
# robustness


def _sample_frames(rng: np.random.Generator, count: int) -> list[bytes]:
    enc = mavlean.Encoder(1, 1)
    names = sorted(HOT) + GENERIC
    return [
        encode_ours(enc, names[i % len(names)], random_fields(get_layout(names[i % len(names)]), rng))
        for i in range(count)
    ]


def _assert_accounted(parser: mavlean.Parser, fed: int, frames: list[mavlean.Frame]) -> None:
    assert parser.garbage_bytes + sum(len(f.raw) for f in frames) == fed


def test_random_bytes_never_raise() -> None:
    rng = np.random.default_rng(20)
    parser = mavlean.Parser()
    fed = 0
    for trial in range(3000):
        n = int(rng.integers(0, 400))
        if trial % 2:
            # heavy on magic bytes and plausible headers to exercise every branch
            data = rng.choice(
                np.array([0xFD, 0xFE, 0, 1, 0x4B, 93, 107, 255], dtype=np.uint8), size=n
            ).tobytes()
        else:
            data = rng.integers(0, 256, size=n, dtype=np.uint8).tobytes()
        assert parser.feed(data) == []
        fed += n
    assert parser.frames == 0
    assert parser.garbage_bytes == fed
    s = parser.stats()
    assert s["truncated"] > 0 and s["bad_crc"] > 0 and s["unknown_id"] > 0 and s["bad_flags"] > 0


def test_every_single_bit_flip_is_rejected() -> None:
    rng = np.random.default_rng(21)
    for frame in _sample_frames(rng, 9):
        for bit in range(len(frame) * 8):
            corrupted = bytearray(frame)
            corrupted[bit // 8] ^= 1 << (bit % 8)
            parser = mavlean.Parser()
            assert parser.feed(bytes(corrupted)) == [], bit
            assert parser.garbage_bytes == len(frame)
            rejected = parser.truncated + parser.bad_crc + parser.unknown_id + parser.bad_flags
            if bit >= 8:  # magic intact: the candidate itself was rejected
                assert rejected >= 1
            # the same corrupted frame followed by a good one: the good one survives
            parser = mavlean.Parser()
            frames = parser.feed(bytes(corrupted) + frame)
            assert [f.raw for f in frames] == [frame]
            _assert_accounted(parser, 2 * len(frame), frames)


def test_truncated_frames() -> None:
    rng = np.random.default_rng(22)
    for frame in _sample_frames(rng, 9):
        for k in range(len(frame)):
            parser = mavlean.Parser()
            assert parser.feed(frame[:k]) == []
            assert parser.garbage_bytes == k
            assert parser.truncated >= (1 if k else 0)
        # good frame followed by a truncated one
        parser = mavlean.Parser()
        frames = parser.feed(frame + frame[:-1])
        assert [f.raw for f in frames] == [frame]
        assert parser.truncated >= 1
        _assert_accounted(parser, 2 * len(frame) - 1, frames)


def test_concatenated_frames() -> None:
    rng = np.random.default_rng(23)
    frames = _sample_frames(rng, 200)
    parser = mavlean.Parser()
    got = parser.feed(b"".join(frames))
    assert [f.raw for f in got] == frames
    assert [f.seq for f in got] == [i % 256 for i in range(200)]
    assert parser.stats() == {
        "frames": 200,
        "garbage_bytes": 0,
        "truncated": 0,
        "bad_flags": 0,
        "unknown_id": 0,
        "bad_crc": 0,
    }


def test_garbage_between_frames() -> None:
    rng = np.random.default_rng(24)
    frames = _sample_frames(rng, 100)
    # garbage without magic bytes: counted exactly, nothing else
    plain = np.array([b for b in range(256) if b not in (0xFD, 0xFE)], dtype=np.uint8)
    chunks, garbage = [], 0
    for fr in frames:
        g = rng.choice(plain, size=int(rng.integers(0, 40))).tobytes()
        chunks += [g, fr]
        garbage += len(g)
    parser = mavlean.Parser()
    got = parser.feed(b"".join(chunks))
    assert [f.raw for f in got] == frames
    assert parser.garbage_bytes == garbage
    assert parser.truncated == parser.bad_crc == parser.unknown_id == parser.bad_flags == 0

    # garbage full of magic bytes and frame fragments: every frame recovered
    chunks = []
    for fr in frames:
        g = rng.integers(0, 256, size=int(rng.integers(0, 40)), dtype=np.uint8)
        g[rng.random(g.size) < 0.3] = 0xFD
        frag = frames[int(rng.integers(0, len(frames)))]
        chunks += [g.tobytes(), frag[: int(rng.integers(1, len(frag)))], fr]
    data = b"".join(chunks)
    parser = mavlean.Parser()
    got = parser.feed(data)
    assert [f.raw for f in got] == frames
    _assert_accounted(parser, len(data), got)
    assert parser.truncated + parser.bad_crc + parser.unknown_id + parser.bad_flags >= 100


def test_crafted_bad_headers() -> None:
    good = mavlean.Encoder(1, 1).encode_fields(
        "HEARTBEAT", type=2, autopilot=12, base_mode=0, custom_mode=0, system_status=4, mavlink_version=3
    )
    unknown = bytearray(good)
    unknown[7:10] = (0xABCDEF).to_bytes(3, "little")
    flags = bytearray(good)
    flags[2] = 0x02
    for bad, counter in ((unknown, "unknown_id"), (flags, "bad_flags")):
        parser = mavlean.Parser()
        got = parser.feed(bytes(bad) + good)
        assert [f.raw for f in got] == [good]
        assert getattr(parser, counter) == 1
        assert parser.garbage_bytes == len(bad)
    parser = mavlean.Parser()
    assert parser.feed(b"\xfd") == [] and parser.truncated == 1
    parser.reset_stats()
    assert set(parser.stats().values()) == {0}
