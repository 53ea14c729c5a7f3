"""The battery model and COM_LOW_BAT_ACT through the real stack: a small pack (BAT1_CAPACITY 20 mAh, about 8 s
of hover at the model's ~9.5 A) with wide thresholds (low 50 %, critical 25 %, emergency 3 %) so each level comes
within seconds of vehicle time. 0 Warning: reported, nothing else; 2 Land: at critical, hold COM_FAIL_ACT_T, land;
3 Return: at critical, hold, AUTO.RTL; at emergency, land at once."""

from __future__ import annotations

import math
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import ARM, LAND, LOITER, RTL, disarmed, vehicle

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

PARAMS = {"BAT1_CAPACITY": 20.0, "BAT_LOW_THR": 0.5, "BAT_CRIT_THR": 0.25, "BAT_EMERGEN_THR": 0.03,
          "COM_FAIL_ACT_T": 0.5, "RTL_RETURN_ALT": 3.0, "RTL_DESCEND_ALT": 2.0, "MPC_LAND_SPEED": 1.5}


def _fly(tmp_path: Path, action: int, *, zygote: Zygote | None = None):
    ctx = vehicle(tmp_path, params={**PARAMS, "COM_LOW_BAT_ACT": action}, zygote=zygote)
    v = ctx.__enter__()
    api = v.api
    assert api.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
    nan = math.nan
    assert api.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 490.0) == 0  # 2 m
    api.wait(api.has_text("battery low"), "the low-battery warning")
    st = api.wait(lambda: (m := api.last("SYS_STATUS")) and m.battery_remaining <= 50 and m, "SYS_STATUS at 50 %")
    assert st.voltage_battery < 4 * 4200 - 400  # drained (linear OCV) and sagging (9.5 A * 0.02 Ohm)
    bat = api.wait(lambda: (m := api.last("BATTERY_STATUS")) and m.battery_remaining <= 50 and m, "BATTERY_STATUS")
    assert bat.current_battery > 800 and bat.current_consumed >= 9  # ~9.5 A at hover, half of 20 mAh used
    return ctx, v


def test_low_battery_warning_only(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    ctx, v = _fly(tmp_path, 0, zygote=sitl_zygote)
    try:
        api = v.api
        api.wait(api.has_text("battery critical"), "the critical-battery warning")
        api.wait(api.has_text("battery emergency"), "the emergency-battery warning")
        assert api.mode_is(LOITER, armed=True)()  # warnings, no action
        assert not api.has_text("Failsafe")()
    finally:
        ctx.__exit__(None, None, None)


def test_low_battery_land(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    ctx, v = _fly(tmp_path, 2, zygote=sitl_zygote)
    try:
        api = v.api
        api.wait(api.has_text("Failsafe: battery critical"), "the failsafe")
        api.wait(api.mode_is(LAND, armed=True), "AUTO.LAND after COM_FAIL_ACT_T")
        api.wait(disarmed(api), "landed and disarmed")
    finally:
        ctx.__exit__(None, None, None)


def test_low_battery_return_then_land_at_emergency(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    ctx, v = _fly(tmp_path, 3, zygote=sitl_zygote)
    try:
        api = v.api
        api.wait(api.has_text("battery critical"), "the failsafe")
        api.wait(api.mode_is(RTL, armed=True), "AUTO.RTL after COM_FAIL_ACT_T")
        api.wait(api.has_text("battery emergency"), "the emergency level")
        api.wait(api.mode_is(LAND, armed=True), "AUTO.LAND at once")
        api.wait(disarmed(api), "landed and disarmed")
    finally:
        ctx.__exit__(None, None, None)
