"""Each failsafe through the real stack (simlink with its ground plane + fc, pymavlink ground stations).

Offboard setpoint loss, GCS link loss and plant link loss: each is reported (STATUSTEXT), the vehicle holds
(AUTO.LOITER in the HEARTBEAT), then lands (AUTO.LAND) and the land detector disarms it. Waits are conditions with
timeouts; the loss timeouts need the time to pass on the vehicle's clock and on the wall clock (fc/app.py).
"""

from __future__ import annotations

import math
import signal
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import ARM, CUSTOM, LAND, LOITER, OFFBOARD, SET_MODE, Station, disarmed, stream_until, vehicle

from gcs_scripts.station.zygote import Zygote

pytestmark = pytest.mark.sitl

TIMEOUT_S = 90.0


def _stream_until(station: Station, target_ned: tuple[float, float, float], done: Callable[[], Any],
                  what: str, *, heartbeats: tuple[Station, ...] = ()) -> Any:
    return stream_until(station, target_ned, done, what, heartbeats=heartbeats, timeout=TIMEOUT_S)


def test_offboard_setpoint_loss_holds_resumes_then_holds_and_lands(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, ground=True, zygote=sitl_zygote) as v:
        api, gcs = v.api, v.gcs
        target = (0.0, 0.0, -3.0)
        _stream_until(api, target, lambda: api.ms > 500, "a pre-arm stream", heartbeats=(gcs,))
        assert api.ack_result(SET_MODE, CUSTOM, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert api.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        _stream_until(api, target, lambda: abs(api.altitude() - 3.0) < 0.05, "3 m up", heartbeats=(gcs,))
        # The stream stops: fc leaves OFFBOARD for the failsafe hold and says why.
        api.wait(api.mode_is(LOITER, armed=True), "the failsafe hold", TIMEOUT_S)
        api.wait(api.has_text("offboard setpoints lost"), "the failsafe STATUSTEXT")
        # It comes back while the failsafe still holds (COM_FAIL_ACT_T = 5 s): back to OFFBOARD.
        _stream_until(api, target, api.mode_is(OFFBOARD, armed=True), "OFFBOARD again", heartbeats=(gcs,))
        api.wait(api.has_text("failsafe cleared"), "the all-clear STATUSTEXT")
        # Lost for good: hold, then land after COM_FAIL_ACT_T, then the land detector disarms.
        api.wait(api.mode_is(LOITER, armed=True), "the failsafe hold", TIMEOUT_S)
        api.wait(api.mode_is(LAND, armed=True), "the failsafe landing", TIMEOUT_S)
        api.wait(api.has_text("landing"), "the landing STATUSTEXT")
        api.wait(disarmed(api), "disarmed by the land detector", TIMEOUT_S)
        assert api.altitude() == pytest.approx(0.0, abs=0.01)


def test_gcs_link_loss_is_reported_and_lands(tmp_path: Path, sitl_zygote: Zygote | None) -> None:
    params = {"NAV_DLL_ACT": 3, "COM_DL_LOSS_T": 5}  # land (PX4's default is 0: disabled); the shortest timeout
    with vehicle(tmp_path, ground=True, params=params, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        nan = math.nan
        assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 491.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        deadline = time.monotonic() + TIMEOUT_S
        while not gcs.mode_is(LOITER, armed=True)() or gcs.altitude() < 2.9:  # heartbeats while taking off
            assert time.monotonic() < deadline, "no takeoff"
            gcs.heartbeat()
            gcs._pump(time.monotonic() + 0.3)
        assert not gcs.has_text("connection to ground station lost")()
        # The ground station goes silent (no HEARTBEAT from any GCS): reported, hold, land, disarmed.
        api.wait(api.has_text("Connection to ground station lost"), "the GCS-loss STATUSTEXT", TIMEOUT_S)
        api.wait(api.mode_is(LAND, armed=True), "the failsafe landing", TIMEOUT_S)
        api.wait(disarmed(api), "disarmed by the land detector", TIMEOUT_S)
        # It comes back, heartbeating as a ground station does: regained, reported. It reads what queued up while
        # it was silent first, or the kernel would drop the report on its full socket buffer.
        gcs.drain()
        deadline = time.monotonic() + TIMEOUT_S
        while not gcs.has_text("GCS connection regained")():
            assert time.monotonic() < deadline, "timed out waiting for the GCS-regained STATUSTEXT"
            gcs.heartbeat()
            gcs._pump(time.monotonic() + 0.3)


def test_plant_link_loss_is_reported_and_on_restore_the_vehicle_lands_and_disarms(tmp_path: Path,
                                                                                  sitl_zygote: Zygote | None) -> None:
    with vehicle(tmp_path, ground=True, zygote=sitl_zygote) as v:
        gcs = v.gcs
        sim = v.stack.sim
        assert sim is not None
        nan = math.nan
        assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, 490.0) == \
            mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(gcs.mode_is(LOITER, armed=True), "the takeoff", TIMEOUT_S)
        sim.proc.send_signal(signal.SIGSTOP)  # the plant stops answering
        try:
            gcs.wait(gcs.has_text("plant link lost: armed"), "the plant-loss STATUSTEXT", TIMEOUT_S)
            gcs.expect_type("HEARTBEAT", timeout=TIMEOUT_S)  # fc goes on talking to the ground
        finally:
            sim.proc.send_signal(signal.SIGCONT)
        gcs.wait(gcs.has_text("plant link restored"), "the plant-restored STATUSTEXT", TIMEOUT_S)
        gcs.wait(gcs.has_text("plant link was lost"), "the failsafe STATUSTEXT", TIMEOUT_S)
        gcs.wait(gcs.mode_is(LAND, armed=True), "the failsafe landing", TIMEOUT_S)
        gcs.wait(disarmed(gcs), "disarmed by the land detector", TIMEOUT_S)
        assert gcs.altitude() == pytest.approx(0.0, abs=0.01)
