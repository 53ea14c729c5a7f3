"""Every supported value of COM_OBL_RC_ACT and NAV_DLL_ACT flown through the real stack, and the documented
values fc does not fly refused at PARAM_SET (COM_OBL_RC_ACT 4 Land and NAV_DLL_ACT 3 Land are flown in
test_failsafes.py).

COM_FAIL_ACT_T is 0.5 s here (5 s default) to keep the flights short.
"""

from __future__ import annotations

import math
import subprocess
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import (
    ARM,
    CUSTOM,
    LOITER,
    OFFBOARD,
    POSCTL,
    RTL,
    SET_MODE,
    Station,
    after_ms,
    disarmed,
    param_set,
    stream_until,
    vehicle,
)

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

ALT_M = 1.5
TARGET = (0.0, 0.0, -ALT_M)
AWAY_NED = (2.0, -2.2, -ALT_M)  # ~3 m from home horizontally
ACT_S = 0.5
LEAD_MS = 200  # the GCS-loss streams' samples, ahead of the vehicle's clock


def _offboard_up(api: Station, gcs: Station, *, lead_ms: int = 0,
                 target: tuple[float, float, float] = TARGET) -> None:
    """Stream ``target`` (NED, at ALT_M; samples ``lead_ms`` ahead), OFFBOARD, (arm,) fly there; GCS heartbeats
    meanwhile."""
    stream_until(api, target, after_ms(api, 0.3), "a pre-OFFBOARD stream", heartbeats=(gcs,), lead_ms=lead_ms)
    assert api.ack_result(SET_MODE, CUSTOM, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
    if not api.mode_is(OFFBOARD, armed=True)():
        assert api.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED

    def there() -> bool:
        p = api.last("LOCAL_POSITION_NED")
        return (math.dist((p.x, p.y, p.z), target) < 0.05 and math.hypot(p.vx, p.vy, p.vz) < 0.1
                and api.mode_is(OFFBOARD, armed=True)())

    stream_until(api, target, there, f"{target} in OFFBOARD", heartbeats=(gcs,), lead_ms=lead_ms)


def _holds(station: Station, mode: int, seconds: float) -> None:
    """For ``seconds`` of vehicle time the vehicle stays armed in ``mode`` at ALT_M."""
    end = station.ms + seconds * 1000.0
    while station.ms < end:
        assert station.mode_is(mode, armed=True)(), station.last("HEARTBEAT")
        assert station.altitude() == pytest.approx(ALT_M, abs=0.1)
        station._pump(time.monotonic() + 0.05)


def test_offboard_loss_actions_position_hold_disarm_and_return(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    # RTL_CONE_ANG 0: the Return climbs to RTL_RETURN_ALT (near home PX4's cone would keep it lower).
    params = {"COM_FAIL_ACT_T": ACT_S, "COM_OF_LOSS_T": 0.5, "RTL_RETURN_ALT": 2.5, "RTL_DESCEND_ALT": 1.0,
              "RTL_CONE_ANG": 0}
    with vehicle(tmp_path, params=params, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        # 5 Hold: hold, and after COM_FAIL_ACT_T keep holding in AUTO.LOITER.
        assert param_set(gcs, "COM_OBL_RC_ACT", 5) == 5
        _offboard_up(api, gcs)
        api.wait(api.mode_is(LOITER, armed=True), "the failsafe hold")
        api.wait(api.has_text("offboard setpoints lost, holding"), "the hold STATUSTEXT")
        _holds(api, LOITER, ACT_S + 1.0)
        # 0 Position: hold, then POSCTL (no sticks: it holds the position).
        assert param_set(gcs, "COM_OBL_RC_ACT", 0) == 0
        _offboard_up(api, gcs)
        api.wait(api.mode_is(LOITER, armed=True), "the failsafe hold")
        api.wait(api.mode_is(POSCTL, armed=True), "Position mode after COM_FAIL_ACT_T")
        api.wait(api.has_text("offboard setpoints lost: Position mode"), "the Position-mode STATUSTEXT")
        _holds(api, POSCTL, 1.0)
        # 7 Disarm: hold, then motors off in the air; the vehicle falls onto the ground plane, both processes live.
        assert param_set(gcs, "COM_OBL_RC_ACT", 7) == 7
        _offboard_up(api, gcs)
        api.wait(api.has_text("offboard setpoints lost, then disarm"), "the failsafe STATUSTEXT")
        api.wait(disarmed(api), "the failsafe disarm")
        api.wait(api.has_text("Disarmed: failsafe: offboard setpoints lost"), "the disarm STATUSTEXT")
        assert api.altitude() > 1.0  # disarmed in the air ...
        api.wait(lambda: api.altitude() < 0.01, "on the ground")  # ... and fell
        assert v.stack.alive()
        # 3 Return: hold AWAY_NED (3 m from home, where it armed), then AUTO.RTL: up to RTL_RETURN_ALT above
        # home, home, down, landed and disarmed there.
        assert param_set(gcs, "COM_OBL_RC_ACT", 3) == 3
        _offboard_up(api, gcs, target=AWAY_NED)
        api.wait(api.mode_is(RTL, armed=True), "AUTO.RTL after COM_FAIL_ACT_T")
        api.wait(api.has_text("offboard setpoints lost: returning"), "the return STATUSTEXT")
        api.wait(lambda: api.altitude() > 2.4, "the climb to RTL_RETURN_ALT")
        api.wait(disarmed(api), "landed and disarmed by the land detector", 60.0)
        p = api.last("LOCAL_POSITION_NED")
        assert math.hypot(p.x, p.y) < 0.1, p  # home (the origin), from 3 m away
        assert api.altitude() == pytest.approx(0.0, abs=0.02)
        api.wait(lambda: (e := api.last("EXTENDED_SYS_STATE")) is not None
                 and e.landed_state == mavlink.MAV_LANDED_STATE_ON_GROUND, "landed state ON_GROUND")


def test_unsupported_failsafe_actions_are_refused_at_param_set(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    """PX4's documented values fc does not fly: STATUSTEXT with the reason, PARAM_VALUE echoes the old value."""
    with vehicle(tmp_path, zygote=sitl_zygote) as v:
        gcs = v.gcs
        for name, value, old, reason in (("COM_OBL_RC_ACT", 1, 4, "Altitude unsupported"),
                                         ("COM_OBL_RC_ACT", 2, 4, "Manual unsupported"),
                                         ("COM_OBL_RC_ACT", 6, 4, "Terminate unsupported"),
                                         ("NAV_DLL_ACT", 5, 0, "Terminate unsupported")):
            assert param_set(gcs, name, value) == old
            gcs.wait(gcs.has_text(f"{name} {value}: {reason}"), f"the refusal of {name} {value}")


def test_unsupported_failsafe_action_in_a_params_file_stops_fc_at_start(tmp_path: Path) -> None:
    pfile = tmp_path / "params.yaml"
    pfile.write_text("NAV_DLL_ACT: 5\n", encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "fc", "--params", str(pfile), "--sim", "127.0.0.1:9",
                           "--gcs-bind", "127.0.0.1:0", "--api-bind", "127.0.0.1:0"],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert "NAV_DLL_ACT 5: Terminate unsupported" in proc.stderr and "params.yaml" in proc.stderr


def _gcs_loss(tmp_path: Path, action: int, *, zygote: Zygote | None = None) -> dict[str, object]:
    """One vehicle in OFFBOARD at ALT_M; the ground station goes silent (the API keeps streaming setpoints)."""
    # The GCS loss takes COM_DL_LOSS_T of both vehicle and wall time. Four vehicles' streams share one Python
    # process here, and on a loaded machine one falls behind its vehicle: SIM_OF_WAIT holds each vehicle in
    # OFFBOARD to its stream (samples LEAD_MS ahead), so the vehicle's time never outruns it, and COM_OF_LOSS_T
    # 10 s leaves a stall of the streams 10 s of wall time before the offboard-loss failsafe (not what this test
    # is about) could act.
    params = {"COM_FAIL_ACT_T": ACT_S, "COM_DL_LOSS_T": 5, "NAV_DLL_ACT": action, "RTL_RETURN_ALT": 3.0,
              "COM_OF_LOSS_T": 10.0, "SIM_OF_WAIT": 1, "RTL_CONE_ANG": 0}  # no cone: Return climbs to RTL_RETURN_ALT
    with vehicle(tmp_path, params=params, speed="4", zygote=zygote) as v:
        gcs, api = v.gcs, v.api
        _offboard_up(api, gcs, lead_ms=LEAD_MS)
        stream_until(api, TARGET, api.has_text("Connection to ground station lost"), "the GCS-loss STATUSTEXT",
                     lead_ms=LEAD_MS)
        if action == 6:
            stream_until(api, TARGET, disarmed(api), "the failsafe disarm", lead_ms=LEAD_MS)
            stream_until(api, TARGET, lambda: api.altitude() < 0.01, "on the ground", lead_ms=LEAD_MS)
            return {"texts": [m.text for m in api.seen if m.get_type() == "STATUSTEXT"]}
        stream_until(api, TARGET, after_ms(api, ACT_S + 1.0), "past COM_FAIL_ACT_T", lead_ms=LEAD_MS)
        return {"texts": [m.text for m in api.seen if m.get_type() == "STATUSTEXT"],
                "heartbeat": api.last("HEARTBEAT"), "altitude": api.altitude()}


@pytest.mark.serial  # four vehicles at once
def test_gcs_loss_actions_disabled_hold_return_and_disarm(tmp_path: Path) -> None:
    """NAV_DLL_ACT 0, 1, 2 and 6, four vehicles at once at 4x real time (the loss takes COM_DL_LOSS_T = 5 s of wall
    time: flown side by side, they share it)."""
    with ThreadPoolExecutor(4) as pool:
        runs = {a: pool.submit(_gcs_loss, tmp_path / f"dll{a}", a) for a in (0, 1, 2, 6)}
        out = {a: f.result() for a, f in runs.items()}
    # 0 Disabled: reported, no failsafe: still OFFBOARD at the altitude.
    hb = out[0]["heartbeat"]
    assert hb.custom_mode == OFFBOARD and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert out[0]["altitude"] == pytest.approx(ALT_M, abs=0.1)
    assert not any("Failsafe" in t for t in out[0]["texts"]), out[0]["texts"]  # type: ignore[union-attr]
    assert all("Connection to ground station lost" in out[a]["texts"] for a in (0, 1, 2, 6))  # type: ignore[operator]
    # 1 Hold: AUTO.LOITER, still there after COM_FAIL_ACT_T.
    hb = out[1]["heartbeat"]
    assert hb.custom_mode == LOITER and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert out[1]["altitude"] == pytest.approx(ALT_M, abs=0.1)
    assert "Failsafe: GCS link lost, holding" in out[1]["texts"]  # type: ignore[operator]
    # 2 Return: hold, then AUTO.RTL, climbing toward RTL_RETURN_ALT (3 m) above home.
    hb = out[2]["heartbeat"]
    assert hb.custom_mode == RTL and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert out[2]["altitude"] > ALT_M + 0.2  # type: ignore[operator]
    assert "Failsafe: GCS link lost, then return" in out[2]["texts"]  # type: ignore[operator]
    assert "Failsafe: GCS link lost: returning" in out[2]["texts"]  # type: ignore[operator]
    # 6 Disarm: hold, then disarmed in the air; on the ground.
    assert "Failsafe: GCS link lost, then disarm" in out[6]["texts"]  # type: ignore[operator]
    assert "Disarmed: failsafe: GCS link lost" in out[6]["texts"]  # type: ignore[operator]
