"""MAVSDK's Failure plugin (``failure.inject``) on fc as on PX4 SITL (docs/faults.md), on the rotor-level vehicle
(CA_ROTOR_COUNT = 4) with a GPS receiver: with SYS_FAILURE_EN = 0 the injection is DENIED; enabled, motor 2 wrong
(25 % of its thrust lost) in the hover is held by the observer within 3 cm; GPS off in AUTO.LOITER after a takeoff
takes PX4's failsafe for a mode that needs the global position: it lands at once (LAND), and the land detector
disarms on the ground; the odometry fc flies on is untouched, so the landing is a controlled one. Then the
odometry's own failure (off: every sample flagged lost) is reported and clears."""

from __future__ import annotations

import math
from pathlib import Path

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.failure import Failure, FailureError, FailureResult, FailureType, FailureUnit  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402
from test_mavsdk import _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402

pytestmark = pytest.mark.sitl

ALT_M = 2.5


def test_failure_plugin_motor_wrong_is_held_gps_off_lands_and_denied_while_disabled(tmp_path: Path,
                                                                                    sitl_zygote: Zygote | None) -> None:
    with _session(tmp_path, "max", world="{gps: {enabled: true}, rotors: {enabled: true}}",
                  params="CA_ROTOR_COUNT: 4\n", zygote=sitl_zygote) as s:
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
        w.wait(lambda: w.mode == FlightMode.HOLD and w.near((0.0, 0.0, -ALT_M), 0.02)(), "hovering at 2.5 m")
        # Motor 2 (rotor 1) wrong: SIM_MOT_LOSS = 25 % of its thrust lost; PD+ESO (fc's default) holds the point.
        t0 = w.t_us
        w.wait(lambda: w.t_us >= t0 + 500_000, "0.5 s of hover")
        hold = w.pos
        assert failure.inject(FailureUnit.SYSTEM_MOTOR, FailureType.WRONG, 2) == FailureResult.SUCCESS
        t1 = w.t_us
        w.wait(lambda: w.t_us >= t1 + 2_000_000, "2 s of vehicle time with the failed motor")
        with w.cond:
            track = [(n, e, d) for t, n, e, d in w.track if t >= t1]
        assert len(track) > 50
        peak = max(math.dist(p, hold) for p in track)
        assert 0.002 < peak < 0.03, peak  # the failure acted (6 mm), and the observer held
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
