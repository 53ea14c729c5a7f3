"""fc driven by MAVSDK 4.x's Geofence and MissionRaw plugins, as a user drives PX4 SITL: a polygon and a circle
uploaded, downloaded as sent and cleared (Geofence); rally points uploaded and downloaded (MissionRaw); and
Action.return_to_launch landing at the rally point closer than home (RTL_TYPE 0).

One session (a module fixture), asserted on by the tests below.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import pytest

mavsdk = pytest.importorskip("mavsdk")
import pymap3d  # noqa: E402
from mavsdk.plugins.geofence import Circle, FenceType, Geofence, GeofenceData, Point, Polygon  # noqa: E402
from mavsdk.plugins.mission_raw import MissionItem, MissionRaw  # noqa: E402
from mavsdk.plugins.telemetry import FlightMode, LandedState  # noqa: E402
from test_mavsdk import _session  # noqa: E402

from gcs_scripts.station.zygote import Zygote  # noqa: E402

# One xdist worker for the module: its module-scoped session is then run once.
pytestmark = [pytest.mark.sitl, pytest.mark.xdist_group("mavsdk_fence")]

HOME = (47.397742, 8.545594, 488.0)
SQUARE_ENU = [(-30.0, -30.0), (30.0, -30.0), (30.0, 30.0), (-30.0, 30.0)]
HOLE_ENU = (20.0, 20.0)  # an exclusion circle's centre, radius 4 m
RALLY_ENU = [(7.0, 0.0), (-40.0, 10.0)]
GOTO_ENU = (4.0, 0.0, 2.5)  # from here the first rally point (3 m) is closer than home (4 m)
MAV_CMD_NAV_RALLY_POINT = 5100
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
MAV_MISSION_TYPE_RALLY = 2


def _geo(e: float, n: float, u: float = 0.0) -> tuple[float, float, float]:
    lat, lon, alt = pymap3d.enu2geodetic(e, n, u, *HOME)
    return float(lat), float(lon), float(alt)


def _rally_item(seq: int, e: float, n: float) -> MissionItem:
    lat, lon, _ = _geo(e, n)
    return MissionItem(seq, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_RALLY_POINT, 0, 1, 0.0, 0.0, 0.0, 0.0,
                       round(lat * 1e7), round(lon * 1e7), 0.0, MAV_MISSION_TYPE_RALLY)


@dataclass
class Session:
    fence_down: Any = None
    fence_after_clear: Any = None
    rally_sent: list[MissionItem] = field(default_factory=list)
    rally_down: list[MissionItem] = field(default_factory=list)
    rtl_mode: bool = False
    landed: bool = False
    disarmed: bool = False
    landed_pos: tuple[float, float, float] | None = None  # NED


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory, sitl_zygote: Zygote | None) -> Session:
    out = Session()
    with _session(tmp_path_factory.mktemp("mavsdk_fence"), speed="max", zygote=sitl_zygote) as s:
        w = s.watch
        geofence = Geofence(s.system)
        square = Polygon([Point(*_geo(e, n)[:2]) for e, n in SQUARE_ENU], FenceType.INCLUSION)
        hole = Circle(Point(*_geo(*HOLE_ENU)[:2]), 4.0, FenceType.EXCLUSION)
        geofence.upload_geofence(GeofenceData([square], [hole]))
        out.fence_down = geofence.download_geofence()
        geofence.clear_geofence()
        out.fence_after_clear = geofence.download_geofence()
        raw = MissionRaw(s.system)
        out.rally_sent = [_rally_item(i, e, n) for i, (e, n) in enumerate(RALLY_ENU)]
        raw.upload_rally_points(out.rally_sent)
        out.rally_down = raw.download_rallypoints()
        s.param.set_param_float("RTL_RETURN_ALT", 3.0)
        s.param.set_param_float("RTL_DESCEND_ALT", 2.0)
        s.action.arm()
        s.action.takeoff()
        w.wait(lambda: w.landed == LandedState.IN_AIR, "in the air")
        lat, lon, alt = _geo(*GOTO_ENU)
        s.action.goto_location(lat, lon, alt, 0.0)
        w.wait(w.near((GOTO_ENU[1], GOTO_ENU[0], -GOTO_ENU[2]), 0.2), "at the goto target", 60.0)
        s.action.return_to_launch()
        out.rtl_mode = w.within(lambda: w.mode == FlightMode.RETURN_TO_LAUNCH)
        out.landed = w.within(lambda: w.landed == LandedState.ON_GROUND, 60.0)
        out.disarmed = w.within(lambda: w.armed is False, 30.0)
        out.landed_pos = w.pos
    return out


def test_geofence_polygon_and_circle_upload_download_and_clear(session: Session) -> None:
    down = session.fence_down
    assert len(down.polygons) == 1 and len(down.circles) == 1
    poly = down.polygons[0]
    assert poly.fence_type == FenceType.INCLUSION and len(poly.points) == 4
    for p, (e, n) in zip(poly.points, SQUARE_ENU, strict=True):
        lat, lon, _ = _geo(e, n)
        assert (p.latitude_deg, p.longitude_deg) == pytest.approx((lat, lon), abs=2e-7)
    c = down.circles[0]
    assert c.fence_type == FenceType.EXCLUSION and c.radius == pytest.approx(4.0)
    assert (c.point.latitude_deg, c.point.longitude_deg) == pytest.approx(_geo(*HOLE_ENU)[:2], abs=2e-7)
    after = session.fence_after_clear
    assert list(after.polygons) == [] and list(after.circles) == []


def test_rally_points_upload_and_download_as_sent(session: Session) -> None:
    sent, down = session.rally_sent, session.rally_down
    assert len(down) == len(sent) == 2
    for a, b in zip(sent, down, strict=True):
        assert (b.seq, b.frame, b.command, b.x, b.y, b.z, b.mission_type) == (
            a.seq, a.frame, a.command, a.x, a.y, a.z, MAV_MISSION_TYPE_RALLY)


def test_return_to_launch_lands_at_the_rally_point_closer_than_home(session: Session) -> None:
    assert session.rtl_mode and session.landed and session.disarmed
    assert session.landed_pos is not None
    n, e, d = session.landed_pos
    assert (e, n) == pytest.approx(RALLY_ENU[0], abs=0.3)  # the rally point 3 m away, not home 4 m away
    assert d == pytest.approx(0.0, abs=0.05)
