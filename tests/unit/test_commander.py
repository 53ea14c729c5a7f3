"""The commander's state machine: arming, modes (PX4 encoding), refusals, one result per command."""

from __future__ import annotations

import math

import pytest

from fc.commander import (
    ACTION_DISARM,
    ACTION_HOLD,
    ACTION_LAND,
    ACTION_POSITION,
    AIRBORNE,
    BOOT_MODE,
    FORCE_MAGIC,
    GROUND_CONTACT,
    LAND,
    LANDED,
    LOITER,
    MAV_CMD_COMPONENT_ARM_DISARM,
    MAV_CMD_DO_SET_MODE,
    MAV_CMD_NAV_LAND,
    MAV_CMD_NAV_TAKEOFF,
    MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_RESULT_ACCEPTED,
    MAV_RESULT_DENIED,
    MAV_RESULT_TEMPORARILY_REJECTED,
    MAV_RESULT_UNSUPPORTED,
    MAV_STATE_ACTIVE,
    MAV_STATE_STANDBY,
    OFFBOARD,
    POSCTL,
    TAKEOFF,
    AutoSubMode,
    Commander,
    LandDetector,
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
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and out.text and not out.changed and not c.armed
    out = c.command(MAV_CMD_COMPONENT_ARM_DISARM, (1.0,), Readiness(plant_ok=True, state_valid=False))
    assert out.result == MAV_RESULT_TEMPORARILY_REJECTED and "estimate" in (out.text or "") and not c.armed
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
    assert set_mode(c, MainMode.AUTO, AutoSubMode.TAKEOFF) == MAV_RESULT_ACCEPTED and c.mode == TAKEOFF
    assert set_mode(c, MainMode.AUTO, AutoSubMode.LOITER) == MAV_RESULT_ACCEPTED
    for main, sub in [(MainMode.MANUAL, 0), (MainMode.ALTCTL, 0), (MainMode.ACRO, 0), (MainMode.STABILIZED, 0),
                      (MainMode.AUTO, AutoSubMode.MISSION), (MainMode.AUTO, AutoSubMode.RTL), (MainMode.AUTO, 0),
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


@pytest.mark.parametrize("command", [16, 20, 176 + 1, 511, 512, 520, 31000])
def test_other_commands_are_unsupported(command: int) -> None:
    c = Commander()
    out = c.command(command, (1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0), READY)
    assert out.result == MAV_RESULT_UNSUPPORTED and not out.changed and not c.armed


def test_disarm_reason() -> None:
    c = Commander()
    arm(c)
    out = c.disarm(reason="plant restarted")
    assert out.changed and not c.armed and "plant restarted" in (out.text or "")


def test_takeoff_and_land_commands() -> None:
    c = Commander()
    assert c.command(MAV_CMD_NAV_LAND, (), READY).result == MAV_RESULT_DENIED  # not armed
    assert c.command(MAV_CMD_NAV_TAKEOFF, (), NO_PLANT).result == MAV_RESULT_TEMPORARILY_REJECTED
    nan = math.nan
    out = c.command(MAV_CMD_NAV_TAKEOFF, (nan, nan, nan, nan, nan, nan, 12.5), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and c.mode == TAKEOFF and c.takeoff_altitude == 12.5
    out = c.command(MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0, 0.0, 0.0, nan), READY)
    assert out.result == MAV_RESULT_ACCEPTED and c.takeoff_altitude is None  # NaN: MIS_TAKEOFF_ALT
    assert arm(c) == MAV_RESULT_ACCEPTED
    out = c.takeoff_complete()
    assert out.changed and c.mode == LOITER
    assert not c.takeoff_complete().changed
    out = c.command(MAV_CMD_NAV_LAND, (), READY)
    assert out.result == MAV_RESULT_ACCEPTED and out.changed and c.mode == LAND
    assert arm(Commander(LAND)) == MAV_RESULT_DENIED  # no arming into a landing
    out = c.disarm(reason="landed")
    assert out.changed and not c.armed and c.mode == LOITER  # a finished landing ends in the hold mode


def test_failsafe_holds_then_lands_and_clears_while_holding() -> None:
    c = Commander(OFFBOARD)
    assert arm(c) == MAV_RESULT_ACCEPTED
    out = c.trigger_failsafe("offboard setpoints lost", ACTION_LAND, 1_000_000)
    assert out.changed and c.mode == LOITER and "offboard setpoints lost" in (out.text or "")
    assert c.failsafe_step(1_000_000 + 4_999_999, 5_000_000) is None
    # The cause clears while holding: back to OFFBOARD.
    back = c.clear_failsafe("offboard setpoints lost")
    assert back is not None and back.changed and c.mode == OFFBOARD and c.failsafe is None
    # Again, and this time the hold runs out: land; then a returning stream does not undo the landing.
    c.trigger_failsafe("offboard setpoints lost", ACTION_LAND, 10_000_000)
    landing = c.failsafe_step(15_000_000, 5_000_000)
    assert landing is not None and landing.changed and c.mode == LAND
    assert c.clear_failsafe("offboard setpoints lost") is None and c.mode == LAND
    # A user mode change ends it.
    assert set_mode(c, MainMode.POSCTL) == MAV_RESULT_ACCEPTED and c.failsafe is None


def test_failsafe_hold_action_and_disarmed_vehicles() -> None:
    c = Commander()
    assert not c.trigger_failsafe("GCS link lost", ACTION_HOLD, 0).changed and c.failsafe is None  # disarmed
    arm(c)
    out = c.trigger_failsafe("GCS link lost", ACTION_HOLD, 0)  # already holding: announced, no mode change
    assert out.text and not out.changed and c.failsafe == "GCS link lost"
    assert c.failsafe_step(10**9, 5_000_000) is None and c.mode == LOITER  # hold means keep holding
    assert c.clear_failsafe("offboard setpoints lost") is None  # another cause
    c.disarm()
    assert c.failsafe is None


def test_failsafe_position_and_disarm_actions_after_the_hold() -> None:
    c = Commander(OFFBOARD)
    arm(c)
    out = c.trigger_failsafe("offboard setpoints lost", ACTION_POSITION, 0)
    assert out.changed and c.mode == LOITER and "then Position mode" in (out.text or "")
    assert c.failsafe_step(999_999, 1_000_000) is None and c.mode == LOITER
    step = c.failsafe_step(1_000_000, 1_000_000)
    assert step is not None and step.changed and c.mode == POSCTL and c.armed
    c2 = Commander(OFFBOARD)
    arm(c2)
    assert "then disarm" in (c2.trigger_failsafe("GCS link lost", ACTION_DISARM, 0).text or "")
    assert c2.armed and c2.mode == LOITER  # it holds first (COM_FAIL_ACT_T)
    step = c2.failsafe_step(1_000_000, 1_000_000)
    assert step is not None and step.changed and not c2.armed and c2.failsafe is None
    assert "GCS link lost" in (step.text or "")


def test_land_detector_sequence() -> None:
    d = LandDetector()
    g = 9.8
    assert d.state == LANDED
    assert d.update(0, g, g, (0.0, 0.0, 0.0)) == AIRBORNE  # hover thrust: airborne at once (a takeoff)
    t = 0
    # Descending: not a candidate even with low thrust.
    assert d.update(t, 0.1 * g, g, (0.0, 0.0, -0.7)) == AIRBORNE
    # Sitting still with low thrust: ground contact after 0.35 s, landed 1 s later.
    states = []
    for _ in range(200):
        t += 10_000
        states.append(d.update(t, 0.1 * g, g, (0.0, 0.0, 0.0)))
    assert states[0] == AIRBORNE and GROUND_CONTACT in states and states[-1] == LANDED
    first_contact = states.index(GROUND_CONTACT)
    first_landed = states.index(LANDED)
    assert 30 <= first_contact <= 40 and 130 <= first_landed <= 140
    # A thrust above the low threshold takes off again.
    assert d.update(t + 10_000, 0.5 * g, g, (0.0, 0.0, 0.0)) == AIRBORNE
    # Low thrust in free fall never becomes contact.
    for _ in range(100):
        t += 10_000
        assert d.update(t, 0.0, g, (0.0, 0.0, -1.0)) == AIRBORNE
