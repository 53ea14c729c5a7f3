"""The commander's state machine: arming, modes (PX4 encoding), refusals, one result per command."""

from __future__ import annotations

import math

import pytest

from fc.commander import (
    BOOT_MODE,
    FORCE_MAGIC,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    AutoSubMode,
    Commander,
    MainMode,
    Readiness,
    decode_custom_mode,
    mode_name,
    px4_custom_mode,
)

READY = Readiness(plant_ok=True, setpoint_fresh=True, has_setpoint=True)
NO_PLANT = Readiness(plant_ok=False)
CUSTOM = MAV_MODE_FLAG_CUSTOM_MODE_ENABLED


def arm(c: Commander, ready: Readiness = READY, force: bool = False) -> int:
    return c.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0, float(FORCE_MAGIC) if force else 0.0), ready).result


def set_mode(c: Commander, main: int, sub: int = 0, ready: Readiness = READY, base: int = CUSTOM) -> int:
    return c.command(MAV_CMD_DO_SET_MODE, (float(base), float(main), float(sub)), ready).result


def test_px4_custom_mode_encoding() -> None:
    assert px4_custom_mode(MainMode.AUTO, AutoSubMode.LOITER) == (4 << 16) | (3 << 24) == 0x03040000
    assert px4_custom_mode(MainMode.OFFBOARD) == 6 << 16
    assert px4_custom_mode(MainMode.POSCTL) == 0x00030000
    for main in MainMode:
        for sub in (0, *AutoSubMode):
            assert decode_custom_mode(px4_custom_mode(main, sub)) == (main, sub)
    assert mode_name(4, 3) == "AUTO.LOITER" and mode_name(6, 0) == "OFFBOARD" and mode_name(42, 1) == "MODE(42.1)"


def test_boot_state_and_heartbeat_views() -> None:
    c = Commander()
    assert (c.main_mode, c.sub_mode) == BOOT_MODE == (MainMode.AUTO, AutoSubMode.LOITER)
    assert not c.armed and not c.offboard
    assert c.base_mode == CUSTOM and c.system_status == MAV_STATE_STANDBY
    assert arm(c) == MAV_RESULT_ACCEPTED
    assert c.base_mode == CUSTOM | MAV_MODE_FLAG_SAFETY_ARMED and c.system_status == MAV_STATE_ACTIVE


def test_arm_disarm_transitions() -> None:
    c = Commander()
    out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and c.armed
    again = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), READY)  # a second copy: accepted, no change
    assert again.result == MAV_RESULT_ACCEPTED and not again.changed and again.text is None
    out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and not c.armed
    assert not c.command(MAV_CMD_COMPONENT_ARM_DISARM, (0.0,), READY).changed
    out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (0.0, float(FORCE_MAGIC)), READY)
    assert out.result == MAV_RESULT_ACCEPTED


def test_arming_checks_and_force() -> None:
    c = Commander()
    out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), NO_PLANT)
    assert out.result == MAV_RESULT_DENIED and out.text and not out.changed and not c.armed
    assert arm(c, NO_PLANT, force=True) == MAV_RESULT_ACCEPTED and c.armed
    # OFFBOARD needs a stored setpoint to arm in.
    c = Commander()
    assert set_mode(c, MainMode.OFFBOARD) == MAV_RESULT_ACCEPTED
    assert arm(c, Readiness(plant_ok=True, has_setpoint=False)) == MAV_RESULT_DENIED
    assert arm(c, Readiness(plant_ok=True, has_setpoint=True)) == MAV_RESULT_ACCEPTED


def test_bad_arm_parameters_are_denied() -> None:
    c = Commander()
    for p1 in (0.5 + 1.0, 2.0, math.nan, math.inf, -1.0):
        out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (p1,), READY)
        assert out.result == MAV_RESULT_DENIED and out.text
    assert not c.armed


def test_offboard_needs_a_fresh_setpoint() -> None:
    c = Commander()
    out = c.command(MAV_CMD_DO_SET_MODE, (float(CUSTOM), 6.0, 0.0), Readiness(setpoint_fresh=False))
    assert out.result == MAV_RESULT_DENIED and "OFFBOARD" in (out.text or "") and c.main_mode == MainMode.AUTO
    out = c.command(MAV_CMD_DO_SET_MODE, (float(CUSTOM), 6.0, 0.0), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and c.offboard
    assert c.custom_mode == 6 << 16
    # Same mode again: accepted, no change, even with a stale setpoint.
    out = c.command(MAV_CMD_DO_SET_MODE, (float(CUSTOM), 6.0, 0.0), Readiness(setpoint_fresh=False))
    assert out.result == MAV_RESULT_ACCEPTED and not out.changed


def test_hold_modes_accepted_others_denied() -> None:
    c = Commander()
    assert set_mode(c, MainMode.POSCTL) == MAV_RESULT_ACCEPTED and c.custom_mode == px4_custom_mode(3)
    assert set_mode(c, MainMode.AUTO, AutoSubMode.LOITER) == MAV_RESULT_ACCEPTED
    assert c.custom_mode == px4_custom_mode(4, 3)
    for main, sub in [(MainMode.MANUAL, 0), (MainMode.ALTCTL, 0), (MainMode.ACRO, 0), (MainMode.STABILIZED, 0),
                      (MainMode.AUTO, AutoSubMode.MISSION), (MainMode.AUTO, AutoSubMode.RTL),
                      (MainMode.AUTO, AutoSubMode.LAND), (MainMode.AUTO, AutoSubMode.TAKEOFF), (MainMode.AUTO, 0),
                      (MainMode.POSCTL, 1), (99, 0)]:
        out = c.command(MAV_CMD_DO_SET_MODE, (float(CUSTOM), float(main), float(sub)), READY)
        assert out.result == MAV_RESULT_DENIED and out.text, (main, sub)
    assert c.custom_mode == px4_custom_mode(4, 3)
    # Mode changes while armed are changes too (the process re-captures its hold point).
    assert arm(c) == MAV_RESULT_ACCEPTED
    out = c.command(MAV_CMD_DO_SET_MODE, (float(CUSTOM | MAV_MODE_FLAG_SAFETY_ARMED), 3.0, 0.0), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and c.armed


def test_set_mode_without_custom_flag_and_bad_params() -> None:
    c = Commander()
    assert set_mode(c, MainMode.POSCTL, base=0) == MAV_RESULT_UNSUPPORTED
    out = c.command(MAV_CMD_DO_SET_MODE, (math.nan, 3.0, 0.0), READY)
    assert out.result == MAV_RESULT_DENIED
    out = c.command(MAV_CMD_DO_SET_MODE, (1.0,), READY)  # missing params read as 0: main mode 0 is no mode
    assert out.result == MAV_RESULT_DENIED
    assert c.set_mode(CUSTOM, MainMode.POSCTL, 0, READY).result == MAV_RESULT_ACCEPTED


@pytest.mark.parametrize("command", [16, 20, 21, 22, 176 + 1, 511, 512, 520, 31000])
def test_other_commands_are_unsupported(command: int) -> None:
    c = Commander()
    out = c.command(command, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0), READY)
    assert out.result == MAV_RESULT_UNSUPPORTED and not out.changed and not c.armed


def test_disarm_reason() -> None:
    c = Commander()
    arm(c)
    out = c.disarm(reason="plant restarted")
    assert out.changed and not c.armed and "plant restarted" in (out.text or "")
