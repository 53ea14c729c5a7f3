"""fc.params: the parameter table is the FcConfig schema; the store range-checks; the wire encoding is PX4's."""

from __future__ import annotations

import math
import struct
import typing
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink

from fc.config import FcConfig, defaults_dict, load_config
from fc.params import (
    ALL_PARAMS,
    CONFIG_PARAMS,
    FAILSAFE_PARAMS,
    HASH_CHECK,
    MAV_PARAM_TYPE_INT32,
    MAV_PARAM_TYPE_REAL32,
    UNNAMED,
    ParamError,
    ParamServer,
    ParamStore,
    describe_table,
    hash_check,
    storage_command,
    value_from_wire,
    value_to_wire,
)
from mavlean import Encoder


def _schema_leaves() -> list[str]:
    """Every scalar and tuple element of FcConfig as ``section.field`` or ``section.field[i]``."""
    out = []
    for section, sinfo in FcConfig.__pydantic_fields__.items():
        for fname, finfo in sinfo.annotation.__pydantic_fields__.items():
            ann = finfo.annotation
            if typing.get_origin(ann) is tuple:
                out += [f"{section}.{fname}[{i}]" for i in range(len(typing.get_args(ann)))]
            else:
                out.append(f"{section}.{fname}")
    return out


def _yaml_default(path: str) -> Any:
    """The value of ``section.field[i]`` in fc/defaults.yaml."""
    data = defaults_dict()
    head, _, idx = path.partition("[")
    section, fname = head.split(".")
    value = data[section][fname]
    return value[int(idx[:-1])] if idx else value


# ---- the table -----------------------------------------------------------------------------------------------
def test_every_config_leaf_has_exactly_one_parameter() -> None:
    assert UNNAMED == ()
    assert sorted(d.path for d in CONFIG_PARAMS) == sorted(_schema_leaves())
    assert len(CONFIG_PARAMS) == 89  # 67 + CA_ROTOR_COUNT, CA_ROTOR0..3_PX/PY/KM, ATT_FF_SRC/ACC, MPC_USE_HTE, HTE_*


def test_names_are_short_unique_ascii_upper_case() -> None:
    names = [d.name for d in ALL_PARAMS]
    assert len(set(names)) == len(names)
    for name in names:
        assert 0 < len(name) <= 16 and name.isascii() and name == name.upper() and " " not in name


def test_defaults_are_fc_defaults_yaml() -> None:
    for d in CONFIG_PARAMS:
        expected = _yaml_default(d.path)
        if d.values is not None:  # bool / Literal: the code of the YAML value
            assert d.config_value(d.default) == expected, d.name
        else:
            assert d.default == expected, d.name
    store = ParamStore()
    assert store.to_config() == load_config()


def test_types_ranges_and_units_come_from_the_schema() -> None:
    by = {d.name: d for d in ALL_PARAMS}
    mass = by["MDL_MASS"]
    assert (mass.type, mass.min, mass.max, mass.min_exclusive, mass.unit) == (MAV_PARAM_TYPE_REAL32, 0, 1000, True,
                                                                              "kg")
    assert by["POS_KP_Z"].path == "position.kp[2]" and by["POS_KP_Z"].unit == "1/s^2"
    assert (by["POS_KP_Z"].min, by["POS_KP_Z"].max, by["POS_KP_Z"].min_exclusive) == (0, 1e4, False)
    assert by["ATT_FF"].type == MAV_PARAM_TYPE_INT32 and by["ATT_FF"].values == {0: "off", 1: "on"}
    assert by["ESO_EN"].default == 1
    assert by["ESO_OUT"].values == {0: "position", 1: "filtered_velocity"} and by["ESO_OUT"].default == 0
    assert by["RATE_ESO"].type == MAV_PARAM_TYPE_INT32 and by["RATE_ESO"].divides == 1_000_000
    assert by["ESO_K_YAW"].path == "observer.compensation[5]"
    listing = describe_table()
    assert all(d.name in listing for d in ALL_PARAMS) and "(0, 1000]" in listing
    for d in ALL_PARAMS:
        assert d.description and d.min <= d.default <= d.max, d.name


def test_per_channel_observer_options_are_parameters_with_range_and_unit() -> None:
    by = {d.name: d for d in ALL_PARAMS}
    assert by["ESO_W_YAW"].path == "observer.bandwidth_radps[5]" and by["ESO_W_YAW"].unit.startswith("rad/s")
    assert (by["ESO_W_X"].min, by["ESO_W_X"].max, by["ESO_W_X"].default) == (0, 1e4, 0.0)
    assert by["ESO_DLT_R"].path == "observer.delta_per_channel[3]" and by["ESO_DLT_R"].max == 100
    assert by["ESO_PF_Z"].path == "observer.prefilter_tau_s[2]" and by["ESO_PF_Z"].unit.startswith("s")
    assert by["ESO_PF_Z"].max == 1
    store = ParamStore()
    assert store.set("ESO_W_Z", 25.0) == (True, "")
    assert store.set("ESO_PF_P", 0.004) == (True, "")
    assert store.set("ESO_DLT_YAW", 0.05) == (True, "")
    assert store.set("ESO_PF_X", 2.0) == (False, "ESO_PF_X 2: out of range [0, 1]")
    obs = store.to_config().observer
    assert obs.channel_gains(2) == ((75.0, 1875.0, 15625.0), (1.0, 1.0, 1.0), 0.01)
    assert obs.channel_gains(5) == ((100.0, 950.0, 6800.0), (1.0, 0.5, 0.25), 0.05)
    assert obs.prefilter_tau_s == (0.0, 0.0, 0.0, 0.0, 0.004, 0.0)


def test_failsafe_block() -> None:
    by = {d.name: d for d in FAILSAFE_PARAMS}
    assert by["COM_OF_LOSS_T"].default == 1.0 and (by["COM_OF_LOSS_T"].min, by["COM_OF_LOSS_T"].max) == (0, 60)
    assert by["COM_OBL_RC_ACT"].type == MAV_PARAM_TYPE_INT32 and by["COM_OBL_RC_ACT"].default == 4  # Land ...
    assert by["COM_FAIL_ACT_T"].default == 5.0  # ... after holding 5 s
    assert by["COM_DL_LOSS_T"].default == 10 and by["NAV_DLL_ACT"].values is not None
    assert by["GF_MAX_HOR_DIST"].default == 0.0 and by["GF_MAX_VER_DIST"].unit == "m"
    assert all(d.path is None for d in FAILSAFE_PARAMS)
    jerk = by["MPC_JERK_AUTO"]  # PX4 v1.14 mc_pos_control: 4 m/s^3, 1..80
    assert (jerk.default, jerk.min, jerk.max, jerk.unit, jerk.type) == (4.0, 1.0, 80.0, "m/s^3", MAV_PARAM_TYPE_REAL32)
    store = ParamStore()
    assert store.get("COM_OF_LOSS_T") == 1.0 and store.get("COM_DL_LOSS_T") == 10


def test_failsafe_actions_cover_px4s_documented_values() -> None:
    """Every value PX4 documents for COM_OBL_RC_ACT (0..7), NAV_DLL_ACT (0, 1, 2, 3, 5, 6), GF_ACTION (0..5) and
    RTL_TYPE (0..3) is either one fc flies (fc.failsafe and fc.fence map each to an action) or refused with a
    reason: none is silently another action."""
    from fc.failsafe import DLL_ACTIONS, OBL_ACTIONS

    by = {d.name: d for d in FAILSAFE_PARAMS}
    from fc.fence import GF_ACTIONS, GF_NONE, GF_WARNING

    for name, documented, flown in (("COM_OBL_RC_ACT", range(8), OBL_ACTIONS),
                                    ("NAV_DLL_ACT", (0, 1, 2, 3, 5, 6), {0: None, **DLL_ACTIONS}),
                                    ("GF_ACTION", range(6), {GF_NONE: None, GF_WARNING: None, **GF_ACTIONS}),
                                    ("RTL_TYPE", range(4), {0: None})):
        d = by[name]
        assert d.values is not None and d.refused is not None
        assert set(d.values) == set(flown), name
        assert set(d.values) | set(d.refused) == set(documented) and not set(d.values) & set(d.refused), name


def test_param_file_with_an_unsupported_failsafe_action_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("COM_OBL_RC_ACT: 6\nPOS_KP_Z: 6.0\n", encoding="utf-8")
    store = ParamStore()
    with pytest.raises(ParamError, match=r"p.yaml: COM_OBL_RC_ACT 6: Terminate unsupported"):
        store.load_yaml(path)
    assert store.get("COM_OBL_RC_ACT") == 4 and store.get("POS_KP_Z") == 5.0  # nothing changed


# ---- the store -----------------------------------------------------------------------------------------------
def test_set_in_range_changes_the_config() -> None:
    store = ParamStore()
    assert store.set("POS_KP_Z", 6.5) == (True, "")
    assert store.set("ESO_OUT", 1) == (True, "")
    assert store.set("ATT_FF", True) == (True, "")
    assert store.set("RATE_POS", 200.0) == (True, "")  # an integral float is an integer
    cfg = store.to_config()
    assert cfg.position.kp == (5.0, 5.0, 6.5)
    assert cfg.observer.output == "filtered_velocity" and cfg.attitude.feedforward is True
    assert cfg.rates.position_hz == 200 and isinstance(store.get("RATE_POS"), int)
    assert store.version == 4


@pytest.mark.parametrize(
    ("name", "value", "reason"),
    [
        ("POS_KP_Z", 1e5, "POS_KP_Z 100000: out of range [0, 10000]"),
        ("POS_KP_Z", -1.0, "out of range [0, 10000]"),
        ("MDL_MASS", 0.0, "MDL_MASS 0: out of range (0, 1000]"),
        ("POS_KP_Z", math.nan, "not a finite number"),
        ("POS_KP_Z", math.inf, "not a finite number"),
        ("ESO_EN", 2, "ESO_EN 2: not one of 0, 1"),
        ("ESO_EN", 0.5, "not an integer"),
        ("ESO_OUT", 7, "not one of 0, 1"),
        ("RATE_POS", 300, "RATE_POS 300: must divide 1000000"),
        ("RATE_ATT", 0, "out of range [1, 100000]"),
        ("MPC_JERK_AUTO", 0.5, "out of range [1, 80]"),
        ("MPC_JERK_AUTO", 81.0, "out of range [1, 80]"),
        ("COM_OBL_RC_ACT", 1, "COM_OBL_RC_ACT 1: Altitude unsupported"),
        ("COM_OBL_RC_ACT", 2, "COM_OBL_RC_ACT 2: Manual unsupported"),
        ("COM_OBL_RC_ACT", 6, "COM_OBL_RC_ACT 6: Terminate unsupported"),
        ("COM_OBL_RC_ACT", 8, "COM_OBL_RC_ACT 8: not one of 0, 3, 4, 5, 7"),
        ("NAV_DLL_ACT", 5, "NAV_DLL_ACT 5: Terminate unsupported"),
        ("NAV_DLL_ACT", 4, "NAV_DLL_ACT 4: not one of 0, 1, 2, 3, 6"),
        ("GF_ACTION", 4, "GF_ACTION 4: Terminate unsupported"),
        ("RTL_TYPE", 2, "RTL_TYPE 2: mission path unsupported"),
        ("ESO_OUT", "velocity", "not one of position, filtered_velocity"),
        ("NO_SUCH_PARAM", 1.0, "unknown parameter NO_SUCH_PARAM"),
        ("POS_KP_Z", "abc", "not a number"),
    ],
)
def test_set_refuses_and_keeps_the_old_value(name: str, value: Any, reason: str) -> None:
    store = ParamStore()
    before = store.values()
    ok, why = store.set(name, value)
    assert not ok and reason in why
    assert store.values() == before and store.version == 0
    if isinstance(value, float | int):  # what a PARAM_SET can carry: the reason fits one STATUSTEXT
        assert len(why) <= 50


def test_store_starts_from_a_given_config() -> None:
    cfg = load_config(overrides={"position": {"kd": [1.0, 2.0, 3.0]}, "observer": {"enabled": False}})
    store = ParamStore(cfg)
    assert (store.get("POS_KD_X"), store.get("POS_KD_Z"), store.get("ESO_EN")) == (1.0, 3.0, 0)
    assert store.definition("POS_KD_Z").default == 5.0
    assert store.to_config() == cfg


def test_a_leaf_without_a_parameter_keeps_the_given_config_value() -> None:
    cfg = load_config(overrides={"model": {"gravity_mps2": 9.81}})
    store = ParamStore(cfg, table=[d for d in ALL_PARAMS if d.name != "MDL_G"])
    assert store.set("POS_KP_X", 2.0) == (True, "")
    out = store.to_config()
    assert out.model.gravity_mps2 == 9.81 and out.position.kp == (2.0, 5.0, 5.0)


def test_yaml_round_trip_and_reset(tmp_path: Path) -> None:
    store = ParamStore()
    store.set("POS_KP_Z", 7.25)
    store.set("ESO_OUT", 1)
    store.set("COM_OF_LOSS_T", 2.5)
    path = tmp_path / "p.yaml"
    store.save_yaml(path)
    data = yaml.safe_load(path.read_text())
    assert list(data) == [d.name for d in ALL_PARAMS]
    assert data["POS_KP_Z"] == 7.25 and data["ESO_OUT"] == 1 and data["RATE_POS"] == 100
    fresh = ParamStore()
    assert sorted(fresh.load_yaml(path)) == ["COM_OF_LOSS_T", "ESO_OUT", "POS_KP_Z"]
    assert fresh.values() == store.values() and fresh.to_config() == store.to_config()
    assert sorted(fresh.reset()) == ["COM_OF_LOSS_T", "ESO_OUT", "POS_KP_Z"]
    assert fresh.values() == ParamStore().values()


def test_yaml_partial_file_and_labels(tmp_path: Path) -> None:
    path = tmp_path / "p.yaml"
    path.write_text("POS_KD_Y: 2\nESO_OUT: filtered_velocity\nESO_EN: false\n")
    store = ParamStore()
    store.load_yaml(path)
    assert store.get("POS_KD_Y") == 2.0 and isinstance(store.get("POS_KD_Y"), float)
    assert store.get("ESO_OUT") == 1 and store.get("ESO_EN") == 0
    assert store.get("POS_KD_X") == 5.0  # not in the file: unchanged


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("POS_KP_Q: 1.0\n", "unknown parameter 'POS_KP_Q'"),
        ("POS_KP_Z: 20000\n", "POS_KP_Z 20000: out of range [0, 10000]"),
        ("RATE_ESO: 300\n", "RATE_ESO 300: must divide 1000000"),
        ("- 1\n- 2\n", "top level must be a mapping"),
        ("POS_KP_Z: [1\n", "cannot read parameters"),
    ],
)
def test_yaml_errors_name_the_parameter_and_change_nothing(tmp_path: Path, text: str, message: str) -> None:
    path = tmp_path / "bad.yaml"
    path.write_text("POS_KP_X: 9.0\n" + text if text[0].isalpha() else text)
    store = ParamStore()
    with pytest.raises(ParamError, match=message.replace("[", r"\[").replace("(", r"\(")) as info:
        store.load_yaml(path)
    assert str(path) in str(info.value)
    assert store.values() == ParamStore().values()


# ---- wire encoding -------------------------------------------------------------------------------------------
@pytest.mark.parametrize("value", [0, 1, 100, 500, 100_000, -7])
def test_int32_travels_bytewise_in_the_float_field(value: int) -> None:
    d = ParamStore().definition("RATE_POS")
    wire = value_to_wire(d, value)
    assert struct.pack("<f", wire) == struct.pack("<i", value)  # PX4: the int32 bytes read as float32
    assert value_from_wire(wire, MAV_PARAM_TYPE_INT32) == value
    # ... and survives a pymavlink PARAM_VALUE encode/decode
    mav = mavlink.MAVLink(None, 1, 1)
    msg = mavlink.MAVLink(None, 255, 190).decode(bytearray(
        mav.param_value_encode(b"RATE_POS", wire, MAV_PARAM_TYPE_INT32, 57, 46).pack(mav)))
    assert value_from_wire(msg.param_value, msg.param_type) == value


def test_other_integer_types_and_real32_decoding() -> None:
    def as_float(fmt: str, v: int) -> float:
        return struct.unpack(">f", struct.pack(fmt, v))[0]  # how MAVProxy / pymavlink's mavparm encode them

    assert value_from_wire(as_float(">xxxB", 200), 1) == 200
    assert value_from_wire(as_float(">xxxb", -3), 2) == -3
    assert value_from_wire(as_float(">xxH", 40000), 3) == 40000
    assert value_from_wire(as_float(">xxh", -300), 4) == -300
    assert value_from_wire(as_float(">I", 123456), 5) == 123456
    assert value_from_wire(as_float(">i", 123456), MAV_PARAM_TYPE_INT32) == 123456
    f32 = struct.unpack("<f", struct.pack("<f", 0.255))[0]
    assert f32 != 0.255 and value_from_wire(f32, MAV_PARAM_TYPE_REAL32) == 0.255  # the decimal the user typed
    assert value_from_wire(5.0, MAV_PARAM_TYPE_REAL32) == 5.0
    assert value_from_wire(1.0, 11) is None  # REAL64 is not taken


# ---- the protocol --------------------------------------------------------------------------------------------
class FakeLink:
    def __init__(self) -> None:
        self.outbox = type("Outbox", (), {"encoder": Encoder(1, 1)})()
        self.sent: list[bytes] = []
        self.mav = mavlink.MAVLink(None, 255, 190)

    def send(self, data: bytes) -> None:
        self.sent.append(data)

    def messages(self) -> list[Any]:
        out = [self.mav.decode(bytearray(b)) for b in self.sent]
        self.sent.clear()
        return out


def test_list_is_paced_complete_and_consistent() -> None:
    store = ParamStore()
    server = ParamServer(store)
    link = FakeLink()
    server.request_list(link)
    assert server.streaming and not link.sent
    t = 0.0
    bursts = 0
    while server.streaming:
        wait = server.pump(t)
        bursts += 1
        assert len(link.sent) <= 10 * bursts
        t += wait if math.isfinite(wait) else 0.0
    msgs = link.messages()
    assert bursts > 1
    assert [m.param_index for m in msgs] == list(range(store.count))
    assert {m.param_count for m in msgs} == {store.count}
    assert [m.param_id for m in msgs] == [d.name for d in store.table]
    assert server.pump(t) == math.inf


def test_read_by_name_index_and_unknown() -> None:
    store = ParamStore()
    server = ParamServer(store)
    link = FakeLink()
    assert server.read(link, "ESO_DELTA", -1).text is None
    assert server.read(link, "", store.index_of("RATE_ATT")).text is None
    a, b = link.messages()
    assert (a.param_id, a.param_index, a.param_type) == ("ESO_DELTA", store.index_of("ESO_DELTA"), 9)
    assert a.param_value == pytest.approx(0.01)
    assert b.param_id == "RATE_ATT" and value_from_wire(b.param_value, b.param_type) == 500
    assert server.read(link, "NOPE", -1).text == "unknown param NOPE"
    assert server.read(link, "", store.count).text == f"unknown param index {store.count}"
    assert link.messages() == []  # unknown: no PARAM_VALUE


def test_rotor_count_and_geometry_are_refused_while_armed_with_the_old_value_echoed() -> None:
    """PARAM_SET CA_ROTOR_COUNT 4 and CA_ROTOR1_PX while armed: refused with the reason, the old value stays and
    goes back in the PARAM_VALUE; disarmed, the same set is taken; other parameters are taken while armed."""
    store = ParamStore()
    server = ParamServer(store)
    link = FakeLink()
    for name, value in (("CA_ROTOR_COUNT", 4), ("CA_ROTOR1_PX", 0.3)):
        d = store.definition(name)
        old = store.get(name)
        out = server.set([link], name, value_to_wire(d, value), d.type, armed=True)
        assert out.changed == () and out.text == f"{name}: only while disarmed"
        (echo,) = link.messages()
        assert echo.param_id == name
        assert value_from_wire(echo.param_value, echo.param_type) == pytest.approx(old, rel=1e-7)
        assert store.get(name) == old
    d = store.definition("CA_ROTOR_COUNT")
    assert server.set([link], "CA_ROTOR_COUNT", value_to_wire(d, 4), d.type).changed == ("CA_ROTOR_COUNT",)
    d = store.definition("ESO_DELTA")
    assert server.set([link], "ESO_DELTA", 0.02, d.type, armed=True).changed == ("ESO_DELTA",)


def _crc32_part_bitwise(data: bytes, crc: int) -> int:
    """NuttX's crc32part, bit by bit: reflected CRC-32 (0xEDB88320) with no initial or final inversion."""
    for byte in data:
        crc ^= byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0xEDB88320 if crc & 1 else crc >> 1
    return crc


def test_hash_check_is_pxs_crc_of_the_sorted_names_and_values_and_answers_a_read() -> None:
    store = ParamStore()
    server = ParamServer(store)
    link = FakeLink()
    expected = 0
    for d in sorted(store.table, key=lambda d: d.name):
        value = store.get(d.name)
        expected = _crc32_part_bitwise(d.name.encode(), expected)
        expected = _crc32_part_bitwise(struct.pack("<i", int(value)) if d.is_int else struct.pack("<f", value),
                                       expected)
    assert _crc32_part_bitwise(b"123456789", 0xFFFFFFFF) ^ 0xFFFFFFFF == 0xCBF43926  # CRC-32's check value
    assert hash_check(store) == expected
    assert server.read(link, HASH_CHECK, -1).text is None
    (m,) = link.messages()
    assert (m.param_id, m.param_type, m.param_index, m.param_count) == ("_HASH_CHECK", 5, 65535, store.count)
    assert struct.unpack("<I", struct.pack("<f", m.param_value))[0] == expected  # the hash's bytes as the value
    # Any value changed: another hash (QGC then downloads the list again).
    ok, _ = store.set("POS_KP_Z", 6.0)
    assert ok and hash_check(store) != expected
    assert server.read(link, "", -1).text == "unknown param "  # an empty name is no hash request


def test_set_echoes_on_every_link_new_or_old_value() -> None:
    store = ParamStore()
    server = ParamServer(store)
    a, b = FakeLink(), FakeLink()
    out = server.set((a, b), "POS_KP_Z", 6.0, MAV_PARAM_TYPE_REAL32)
    assert out.changed == ("POS_KP_Z",) and out.text is None
    for link in (a, b):
        (m,) = link.messages()
        assert m.param_id == "POS_KP_Z" and m.param_value == 6.0
    out = server.set((a,), "POS_KP_Z", 1e6, MAV_PARAM_TYPE_REAL32)
    assert out.changed == () and "out of range" in (out.text or "")
    (m,) = a.messages()
    assert m.param_value == 6.0  # the old value
    wire = value_to_wire(store.definition("ESO_EN"), 0)
    assert server.set((a,), "ESO_EN", wire, MAV_PARAM_TYPE_INT32).changed == ("ESO_EN",)
    (m,) = a.messages()
    assert m.param_type == MAV_PARAM_TYPE_INT32 and value_from_wire(m.param_value, m.param_type) == 0
    assert server.set((a,), "ESO_EN", 1.0, MAV_PARAM_TYPE_REAL32).changed == ("ESO_EN",)  # numeric REAL32: taken
    a.messages()
    assert server.set((a,), "NOPE", 1.0, MAV_PARAM_TYPE_REAL32).text == "unknown param NOPE"
    assert a.messages() == []
    assert server.set((a,), "POS_KP_Z", 6.0, MAV_PARAM_TYPE_REAL32).changed == ()  # same value: echoed only
    assert len(a.messages()) == 1


def test_storage_command(tmp_path: Path) -> None:
    store = ParamStore()
    save = tmp_path / "saved.yaml"
    assert storage_command(store, 1, load_path=None, save_path=None).result == mavlink.MAV_RESULT_DENIED
    assert storage_command(store, 0, load_path=None, save_path=None).result == mavlink.MAV_RESULT_DENIED
    store.set("POS_KP_Y", 3.0)
    assert storage_command(store, 1, load_path=None, save_path=save).result == mavlink.MAV_RESULT_ACCEPTED
    store.set("POS_KP_Y", 4.0)
    out = storage_command(store, 0, load_path=None, save_path=save)
    assert out.result == mavlink.MAV_RESULT_ACCEPTED and out.changed == ("POS_KP_Y",)
    assert store.get("POS_KP_Y") == 3.0
    out = storage_command(store, 2, load_path=None, save_path=save)
    assert out.changed == ("POS_KP_Y",) and store.get("POS_KP_Y") == 5.0
    save.write_text("POS_KP_Y: -1\n")
    out = storage_command(store, 0, load_path=None, save_path=save)
    assert out.result == mavlink.MAV_RESULT_FAILED and "POS_KP_Y" in (out.text or "")
    assert storage_command(store, 3, load_path=None, save_path=save).result == mavlink.MAV_RESULT_UNSUPPORTED


def test_storage_command_is_rejected_while_armed_and_changes_nothing(tmp_path: Path) -> None:
    """As PX4's Commander: MAV_CMD_PREFLIGHT_STORAGE while armed is TEMPORARILY_REJECTED for every param1 (a
    load or reset would change CA_ROTOR_COUNT, which a PARAM_SET may not while armed), nothing read or written."""
    store = ParamStore()
    save = tmp_path / "saved.yaml"
    save.write_text("CA_ROTOR_COUNT: 4\n")
    store.set("POS_KP_Y", 3.0)
    for action in (0, 1, 2, 4):
        out = storage_command(store, action, load_path=None, save_path=save, armed=True)
        assert out.result == mavlink.MAV_RESULT_TEMPORARILY_REJECTED and out.changed == () and out.text
    assert store.get("POS_KP_Y") == 3.0 and store.get("CA_ROTOR_COUNT") == 0.0
    assert save.read_text() == "CA_ROTOR_COUNT: 4\n"
