"""fc driven by MAVSDK 4.x's Mission, Action and Telemetry plugins, as a user drives PX4 SITL: upload a 6-item
mission, start it, follow its progress to the end; return_to_launch, landed and disarmed; goto_location; the
geodetic position (telemetry.position) against the local one.

One flight (a module fixture), asserted on by the tests below.
"""

from __future__ import annotations

import math
import threading
from dataclasses import dataclass, field
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
import pymap3d  # noqa: E402
from mavsdk.plugins.mission import Mission, MissionItem, MissionPlan  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402
from test_mavsdk import FLY_SPEED, _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402

# One xdist worker for the module: its module-scoped flight is then flown once.
pytestmark = [pytest.mark.sitl, pytest.mark.xdist_group("mavsdk_mission")]

HOME = (47.397742, 8.545594, 488.0)
#: The mission (ENU metres from home, height above home): a 4 m square at 2.5 m, corners and back.
LEGS_ENU = [(0.0, 4.0, 2.5), (4.0, 4.0, 2.5), (4.0, 0.0, 3.0), (4.0, -3.0, 3.0), (0.0, -3.0, 2.5), (0.0, 0.0, 2.5)]
GOTO_ENU = (2.0, 1.0, 2.0)


def _geo(e: float, n: float, u: float = 0.0) -> tuple[float, float, float]:
    lat, lon, alt = pymap3d.enu2geodetic(e, n, u, *HOME)
    return float(lat), float(lon), float(alt)


@dataclass
class Flight:
    progress: list[tuple[int, int]] = field(default_factory=list)
    finished: bool = False
    track: list[tuple[float, float, float]] = field(default_factory=list)  # NED
    geo_vs_local: list[float] = field(default_factory=list)  # m: position() (3D) vs position_velocity_ned
    rtl_mode: bool = False
    landed: bool = False
    disarmed: bool = False
    landed_pos: tuple[float, float, float] | None = None
    goto_pos: tuple[float, float, float] | None = None
    home: Any = None


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory, sitl_zygote: Zygote | None) -> Flight:
    out = Flight()
    with _session(tmp_path_factory.mktemp("mavsdk_mission"), speed=FLY_SPEED, zygote=sitl_zygote) as s:
        w = s.watch
        s.param.set_param_float("RTL_RETURN_ALT", 3.5)
        s.param.set_param_float("RTL_DESCEND_ALT", 2.0)
        s.param.set_param_int("RTL_CONE_ANG", 0)  # no cone: RTL climbs to RTL_RETURN_ALT however near home
        mission = Mission(s.system)
        lock = threading.Lock()
        positions: list[Any] = []

        def on_progress(p: Any, _ud: Any) -> None:
            with lock:
                out.progress.append((int(p.current), int(p.total)))

        def on_position(p: Any, _ud: Any) -> None:
            with lock:
                positions.append(p)

        mission.subscribe_mission_progress(on_progress)
        s.watch.telemetry.subscribe_position(on_position)
        s.watch.telemetry.subscribe_home(lambda h, _ud: setattr(out, "home", h))
        items = [MissionItem(*_geo(e, n)[:2], u, 5.0, False, math.nan, math.nan, MissionItem.CameraAction.NONE,
                             math.nan, math.nan, math.nan, math.nan, math.nan, MissionItem.VehicleAction.NONE)
                 for e, n, u in LEGS_ENU]
        mission.upload_mission(MissionPlan(items))
        s.action.arm()
        mission.start_mission()
        w.wait(lambda: w.mode == FlightMode.MISSION, "MISSION in the heartbeat")
        w.wait(lambda: mission.is_mission_finished(), "the mission finished", 120.0)
        out.finished = True
        with w.cond:
            out.track = [(n, e, d) for _, n, e, d in w.track]
        # Geodetic telemetry vs the local position, while hovering at the last waypoint.
        t = w.t_us
        w.wait(lambda: w.t_us > t + 1_000_000, "1 s of hover")
        with lock:
            p = positions[-1]
        n, e, d = w.pos
        ge, gn, gu = pymap3d.geodetic2enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, *HOME)
        out.geo_vs_local.append(math.dist((ge, gn, gu), (e, n, -d)))
        # goto_location: absolute altitude (AMSL), yaw in degrees.
        lat, lon, alt = _geo(*GOTO_ENU)
        s.action.goto_location(lat, lon, alt, 0.0)
        target_ned = (GOTO_ENU[1], GOTO_ENU[0], -GOTO_ENU[2])
        w.wait(w.near(target_ned, 0.15), f"goto_location within 0.15 m of {target_ned}", 60.0)
        out.goto_pos = w.pos
        with lock:
            p = positions[-1]
        n, e, d = w.pos
        ge, gn, gu = pymap3d.geodetic2enu(p.latitude_deg, p.longitude_deg, p.absolute_altitude_m, *HOME)
        out.geo_vs_local.append(math.dist((ge, gn, gu), (e, n, -d)))
        # Return to launch: AUTO.RTL, climb to RTL_RETURN_ALT, home, land, disarm.
        s.action.return_to_launch()
        out.rtl_mode = w.within(lambda: w.mode == FlightMode.RETURN_TO_LAUNCH)
        out.landed = w.within(lambda: w.landed == LandedState.ON_GROUND, 60.0)
        out.disarmed = w.within(lambda: w.armed is False, 30.0)
        out.landed_pos = w.pos
        with w.cond:
            out.track = [(n, e, d) for _, n, e, d in w.track]
    return out


def test_mission_upload_start_progress_and_finish(flight: Flight) -> None:
    assert flight.finished
    totals = {t for _, t in flight.progress}
    assert totals == {6}, flight.progress
    currents = [c for c, _ in flight.progress]
    assert currents == sorted(currents) and currents[-1] == 6 and {1, 2, 3, 4, 5} <= set(currents)
    # Each waypoint passed within NAV_ACC_RAD (2 m) horizontally; the square flown at its height.
    for e, n, u in LEGS_ENU:
        best = min(math.hypot(p[0] - n, p[1] - e) + abs(-p[2] - u) for p in flight.track)
        assert best < 0.5, ((e, n, u), best)


def test_telemetry_position_matches_the_local_position(flight: Flight) -> None:
    assert flight.geo_vs_local and max(flight.geo_vs_local) < 0.5, flight.geo_vs_local
    h = flight.home
    assert h is not None and h.latitude_deg == pytest.approx(HOME[0], abs=1e-6)
    assert h.longitude_deg == pytest.approx(HOME[1], abs=1e-6)
    assert h.absolute_altitude_m == pytest.approx(488.0, abs=0.05)


def test_goto_location_reaches_its_target(flight: Flight) -> None:
    assert flight.goto_pos is not None
    assert flight.goto_pos == pytest.approx((GOTO_ENU[1], GOTO_ENU[0], -GOTO_ENU[2]), abs=0.15)


def test_return_to_launch_lands_at_home_and_disarms(flight: Flight) -> None:
    assert flight.rtl_mode and flight.landed and flight.disarmed
    assert flight.landed_pos is not None
    n, e, d = flight.landed_pos
    assert math.hypot(n, e) < 0.3 and abs(d) < 0.05
    assert min(p[2] for p in flight.track) == pytest.approx(-3.5, abs=0.3)  # RTL_RETURN_ALT above home
