"""MAVSDK's ``Action.do_orbit`` on fc as on PX4 (MAV_CMD_DO_ORBIT): take off to 4 m, orbit a centre 3 m north
of the vehicle at radius 2 m, 1.5 m/s, facing the centre; the vehicle goes round it clockwise at that radius and
height, in PX4's orbit mode (POSCTL.ORBIT in HEARTBEAT, which MAVSDK reports as POSCTL)."""

from __future__ import annotations

import itertools
import math
from pathlib import Path
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
from mavsdk.plugins.action import OrbitYawBehavior  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode  # noqa: E402
from test_mavsdk import FLY_SPEED, _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402

pytestmark = pytest.mark.sitl

ALT_M = 4.0
RADIUS_M = 2.0
SPEED_MPS = 1.5
CENTRE_NORTH_M = 3.0


def test_do_orbit_goes_round_the_centre_at_the_radius_speed_and_height(tmp_path: Path,
                                                                       sitl_zygote: Zygote | None) -> None:
    with _session(tmp_path, FLY_SPEED, zygote=sitl_zygote) as s:
        w = s.watch
        s.action.set_takeoff_altitude(ALT_M)
        s.action.arm()
        s.action.takeoff()
        w.wait(lambda: w.mode == FlightMode.HOLD and w.near((0.0, 0.0, -ALT_M), 0.1)(), "hovering at 4 m")
        pos: Any = s.watch.telemetry.position()
        home_amsl = pos.absolute_altitude_m - pos.relative_altitude_m
        # The centre 3 m north of the vehicle (a degree of latitude is ~111.2 km here).
        lat = pos.latitude_deg + CENTRE_NORTH_M / 111_194.9
        s.action.do_orbit(RADIUS_M, SPEED_MPS, OrbitYawBehavior.HOLD_FRONT_TO_CIRCLE_CENTER, lat,
                          pos.longitude_deg, home_amsl + ALT_M)
        w.wait(lambda: w.mode == FlightMode.POSCTL, "the orbit mode (MAVSDK: POSCTL)")
        t0 = w.t_us
        w.wait(lambda: w.t_us >= t0 + 8_000_000, "8 s of vehicle time: the approach and the speed-up")
        t1 = w.t_us
        w.wait(lambda: w.t_us >= t1 + 6_000_000, "6 s of vehicle time on the circle")
        with w.cond:
            track = [(n, e, d) for t, n, e, d in w.track if t1 <= t]
        assert len(track) > 50
        radial = [math.hypot(n - CENTRE_NORTH_M, e) for n, e, _ in track]
        assert max(abs(r - RADIUS_M) for r in radial) < 0.15, (min(radial), max(radial))
        assert max(abs(d + ALT_M) for _, _, d in track) < 0.1
        # Clockwise seen from above: the angle from north towards east grows.
        angles = [math.atan2(e, n - CENTRE_NORTH_M) for n, e, _ in track]
        swept = sum((b - a + math.pi) % (2 * math.pi) - math.pi for a, b in itertools.pairwise(angles))
        assert swept == pytest.approx(SPEED_MPS / RADIUS_M * 6.0, rel=0.1)
        assert w.armed and w.mode == FlightMode.POSCTL
