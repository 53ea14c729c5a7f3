"""MAVSDK's Failure plugin (``failure.inject``) on fc as on PX4 SITL (docs/faults.md): with SYS_FAILURE_EN = 0 the
injection is DENIED; enabled, GPS off in AUTO.LOITER after a takeoff
takes PX4's failsafe for a mode that needs the global position: it lands at once (LAND), and the land detector
disarms on the ground; the odometry fc flies on is untouched, so the landing is a controlled one. Then the
odometry's own failure (off: every sample flagged lost) is reported and clears."""

from __future__ import annotations

from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402
from test_mavsdk import _session  # noqa: E402

pytestmark = pytest.mark.sitl

ALT_M = 2.5


def test_failure_plugin_gps_off_in_hold_lands_and_is_denied_while_disabled(tmp_path: Path) -> None:
    with _session(tmp_path, "max", world="{gps: {enabled: true}}") as s:
        w = s.watch
        failure = Failure(s.system)
        with pytest.raises(FailureError) as refused:
            failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0)
        # MAVSDK 4 sends the command (its parameter check did not say 0 in time) and fc answers as PX4's mavlink
        # receiver does: DENIED.
        assert refused.value.result == FailureResult.DENIED
        failure.destroy()
        s.param.set_param_int("SYS_FAILURE_EN", 1)
        failure = Failure(s.system)  # a new plugin reads the parameter afresh
        s.action.set_takeoff_altitude(ALT_M)
        s.action.arm()
        s.action.takeoff()
        w.wait(lambda: w.mode == FlightMode.HOLD and w.near((0.0, 0.0, -ALT_M), 0.1)(), "hovering at 2.5 m")
        assert failure.inject(FailureUnit.SENSOR_GPS, FailureType.OFF, 0) == FailureResult.SUCCESS
        w.wait(lambda: w.mode == FlightMode.LAND, "the failsafe landing")
        w.wait(lambda: w.armed is False, "disarmed by the land detector")
        assert w.pos is not None and abs(w.pos[0]) < 0.1 and abs(w.pos[1]) < 0.1  # where it was: a controlled descent
        assert failure.inject(FailureUnit.SENSOR_GPS, FailureType.OK, 0) == FailureResult.SUCCESS
        w.wait(lambda: "GPS regained" in w.texts, "the GPS-regained STATUSTEXT")
        # The odometry off (flagged lost at every sample): after 1 s reported lost, back at the first good sample.
        assert failure.inject(FailureUnit.SENSOR_VIO, FailureType.OFF, 0) == FailureResult.SUCCESS
        w.wait(lambda: "Odometry lost: no local position" in w.texts, "the odometry-lost STATUSTEXT")
        assert failure.inject(FailureUnit.SENSOR_VIO, FailureType.OK, 0) == FailureResult.SUCCESS
        w.wait(lambda: "Odometry regained" in w.texts, "the odometry-regained STATUSTEXT")
