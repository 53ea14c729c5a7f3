"""The parameter protocol of the real ``python -m fc`` process: a pymavlink GCS, the fake plant of
test_fc_process. Every wait is on a message with a timeout; nothing asserts on timing."""

from __future__ import annotations

import struct
import subprocess
import sys
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink.dialects.v20 import common as mavlink
from test_fc_process import GRAVITY, Gcs, Stack, start_fc, stop_fc

from fc.params import ALL_PARAMS, MAV_PARAM_TYPE_INT32, MAV_PARAM_TYPE_REAL32, value_from_wire

pytestmark = pytest.mark.sitl

COUNT = len(ALL_PARAMS)
INDEX = {d.name: i for i, d in enumerate(ALL_PARAMS)}
STORAGE = mavlink.MAV_CMD_PREFLIGHT_STORAGE


@pytest.fixture
def stack(tmp_path: Path) -> Iterator[Stack]:
    s = start_fc(tmp_path)
    try:
        yield s
    finally:
        stop_fc(s)


def _value(msg: Any) -> float | int:
    return value_from_wire(msg.param_value, msg.param_type)  # type: ignore[return-value]


def _read(gcs: Gcs, name: str = "", index: int = -1) -> None:
    gcs.send(gcs.mav.param_request_read_encode(1, 1, name.encode(), index))


def _set(gcs: Gcs, name: str, value: float | int, ptype: int = MAV_PARAM_TYPE_REAL32, target: int = 1) -> None:
    raw = struct.unpack("<f", struct.pack("<i", value))[0] if ptype == MAV_PARAM_TYPE_INT32 else float(value)
    gcs.send(gcs.mav.param_set_encode(target, 1, name.encode(), raw, ptype))


def _param(gcs: Gcs, name: str) -> Any:
    return gcs.expect_type("PARAM_VALUE", lambda m: m.param_id == name)


def test_list_is_complete_with_constant_count_and_indexes(stack: Stack) -> None:
    gcs = stack.gcs
    gcs.send(gcs.mav.param_request_list_encode(1, 0))  # component 0 = all
    got: dict[int, Any] = {}
    while len(got) < COUNT:
        m = gcs.expect_type("PARAM_VALUE")
        assert m.param_count == COUNT and 0 <= m.param_index < COUNT
        assert m.get_srcSystem() == 1 and m.get_srcComponent() == 1
        assert m.param_index not in got, f"index {m.param_index} sent twice"
        got[m.param_index] = m
    assert [got[i].param_id for i in range(COUNT)] == [d.name for d in ALL_PARAMS]
    for i, d in enumerate(ALL_PARAMS):
        assert got[i].param_type == d.type
        assert _value(got[i]) == pytest.approx(d.default, rel=1e-6), d.name  # started on the defaults
    assert _value(got[INDEX["RATE_POS"]]) == 100  # INT32 bytewise
    assert struct.pack("<f", got[INDEX["RATE_POS"]].param_value) == struct.pack("<i", 100)


def test_read_by_name_and_index_unknown_gets_no_value(stack: Stack) -> None:
    gcs = stack.gcs
    _read(gcs, "POS_KP_Z")
    m = _param(gcs, "POS_KP_Z")
    assert (m.param_index, m.param_count, m.param_value) == (INDEX["POS_KP_Z"], COUNT, 5.0)
    _read(gcs, index=INDEX["ESO_OUT"])
    m = gcs.expect_type("PARAM_VALUE")
    assert (m.param_id, m.param_type, _value(m)) == ("ESO_OUT", MAV_PARAM_TYPE_INT32, 0)
    _read(gcs, "NO_SUCH_PARAM")
    assert "NO_SUCH_PARAM" in gcs.statustext("unknown param").text
    _read(gcs, index=COUNT)
    gcs.statustext(f"unknown param index {COUNT}")
    _read(gcs, "MDL_MASS")  # answered after the unknown ones: they got nothing
    assert _param(gcs, "MDL_MASS").param_value == pytest.approx(1.06)
    seen = [m for m in gcs.seen if m.get_type() == "PARAM_VALUE"]
    assert [m.param_id for m in seen] == ["POS_KP_Z", "ESO_OUT", "MDL_MASS"]
    gcs.send(gcs.mav.param_request_read_encode(7, 1, b"MDL_MASS", -1))  # another system's: ignored
    _read(gcs, "MDL_G")
    _param(gcs, "MDL_G")
    assert [m.param_id for m in gcs.seen if m.get_type() == "PARAM_VALUE"][-2:] == ["MDL_MASS", "MDL_G"]


def test_set_takes_effect_in_flight_and_refusals_keep_the_old_value(stack: Stack) -> None:
    gcs, api, plant = stack.gcs, stack.api, stack.plant
    plant.start()
    plant.wait_replies(len, "exchanges")  # the plant is up: arming is allowed
    first = stack.arm()
    assert first.controls[0] == pytest.approx(GRAVITY / 39.2, abs=1e-6)  # hovering: U1 = g, normalised by u_M
    # In range: echoed with the new value on both links, and flown from the next tick on (U1 / new u_M).
    _set(gcs, "LIM_THR_MAX", 19.6)
    assert _param(gcs, "LIM_THR_MAX").param_value == pytest.approx(19.6)
    assert _param(api, "LIM_THR_MAX").param_value == pytest.approx(19.6)
    n = len(plant.replies)
    plant.wait_replies(lambda rs: [r for r in rs[n:] if r.controls[0] == pytest.approx(0.5, abs=1e-4)],
                       "thrust normalised by the new u_M")
    assert all(r.armed for r in plant.replies[n:])
    # Out of range: the old value echoed, a STATUSTEXT says why; nothing changes.
    _set(gcs, "POS_KP_Z", 1e5)
    assert _param(gcs, "POS_KP_Z").param_value == 5.0
    text = gcs.statustext("POS_KP_Z").text
    assert "out of range [0, 10000]" in text
    _set(gcs, "POS_KP_Z", float("nan"))
    assert _param(gcs, "POS_KP_Z").param_value == 5.0
    # INT32 bytewise, both ways: a rate that does not divide 1e6 is refused, one that does is taken.
    _set(gcs, "RATE_POS", 300, MAV_PARAM_TYPE_INT32)
    assert _value(_param(gcs, "RATE_POS")) == 100
    assert "must divide" in gcs.statustext("RATE_POS").text
    _set(gcs, "RATE_POS", 200, MAV_PARAM_TYPE_INT32, target=0)  # target system 0 = any
    m = _param(gcs, "RATE_POS")
    assert (m.param_type, _value(m)) == (MAV_PARAM_TYPE_INT32, 200)
    _read(gcs, "LIM_THR_MAX")  # still the accepted value
    assert _param(gcs, "LIM_THR_MAX").param_value == pytest.approx(19.6)
    # Unknown: no PARAM_VALUE, a STATUSTEXT.
    _set(gcs, "NO_SUCH_PARAM", 1.0)
    gcs.statustext("unknown param NO_SUCH_PARAM")
    n = len(plant.replies)
    plant.wait_replies(lambda rs: len(rs) > n + 50, "more exchanges")
    assert all(r.armed and r.controls[0] == pytest.approx(0.5, abs=1e-4) for r in plant.replies[n:])


def test_ftp_open_gets_a_nak_echoing_seq_and_session(stack: Stack) -> None:
    gcs = stack.gcs
    name = b"@PARAM/param.pck?withdefaults=1"
    header = struct.pack("<HBBBBBBI", 7, 2, 4, len(name), 0, 0, 0, 0)  # seq 7, session 2, OpenFileRO
    payload = list((header + name).ljust(251, b"\0"))
    gcs.send(gcs.mav.file_transfer_protocol_encode(0, 1, 1, payload))
    m = gcs.expect_type("FILE_TRANSFER_PROTOCOL")
    assert (m.target_system, m.target_component) == (255, 190)  # addressed to the requester
    seq, session, opcode, size, req_opcode = struct.unpack_from("<HBBBB", bytes(m.payload))
    assert (seq, session, opcode, size, req_opcode) == (8, 2, 129, 1, 4)
    assert m.payload[12] == 10  # FileNotFound


def test_param_file_storage_command_save_and_reload(tmp_path: Path) -> None:
    params = tmp_path / "start.yaml"
    params.write_text("POS_KD_Z: 4.5\nRATE_ATT: 1000\nCOM_OF_LOSS_T: 3.0\n")
    saved = tmp_path / "saved.yaml"
    s = start_fc(tmp_path, "--params", str(params), "--params-save", str(saved))
    try:
        gcs = s.gcs
        for name, value in (("POS_KD_Z", 4.5), ("RATE_ATT", 1000), ("COM_OF_LOSS_T", 3.0)):
            _read(gcs, name)
            assert _value(_param(gcs, name)) == value
        gcs.command(STORAGE, 1.0)  # write
        assert gcs.ack(STORAGE).result == mavlink.MAV_RESULT_ACCEPTED
        assert yaml.safe_load(saved.read_text())["POS_KD_Z"] == 4.5
        _set(gcs, "POS_KD_Z", 2.0)
        assert _param(gcs, "POS_KD_Z").param_value == 2.0
        gcs.command(STORAGE, 0.0)  # read back: the saved value again, announced
        assert gcs.ack(STORAGE).result == mavlink.MAV_RESULT_ACCEPTED
        assert _param(gcs, "POS_KD_Z").param_value == 4.5
        gcs.command(STORAGE, 2.0)  # reset to defaults
        assert gcs.ack(STORAGE).result == mavlink.MAV_RESULT_ACCEPTED
        assert _param(gcs, "POS_KD_Z").param_value == 5.0
    finally:
        stop_fc(s)


def test_storage_without_a_file_is_denied(stack: Stack) -> None:
    gcs = stack.gcs
    gcs.command(STORAGE, 1.0)
    assert gcs.ack(STORAGE).result == mavlink.MAV_RESULT_DENIED
    gcs.statustext("no --params-save file")
    gcs.command(STORAGE, 0.0)
    assert gcs.ack(STORAGE).result == mavlink.MAV_RESULT_DENIED


def test_bad_param_file_exits_2(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("POS_KP_Z: 20000\nNOPE: 1\n")
    proc = subprocess.run([sys.executable, "-m", "fc", "--params", str(bad), "--sim", "127.0.0.1:9",
                           "--gcs-bind", "0", "--api-bind", "0"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "POS_KP_Z 20000: out of range [0, 10000]" in proc.stderr
    assert "unknown parameter 'NOPE'" in proc.stderr
