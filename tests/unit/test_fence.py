"""Geofence and rally: the geometry (fc.geofence) against hand-computed cases, the fence and rally stores of the
mission server (fc.mission) beside the mission, the breach monitor's every GF_ACTION (fc.fence) and RTL_TYPE 0's
destination."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest

from fc.commander import LAND, LOITER, POSCTL, RTL, Commander, Readiness
from fc.fence import BREACH_TEXT, FenceMonitor, build_geofence, rtl_destination
from fc.geo import GeoFrame
from fc.geofence import Circle, Geofence, Polygon, inside_circle, inside_polygon
from fc.mission import (
    MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
    MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    MAV_CMD_NAV_RALLY_POINT,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_INT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_ERROR,
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_TYPE_ALL,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MissionItem,
    MissionServer,
    Msg,
)
from fc.setpoint import Fence

GCS = (255, 190)
GEO = GeoFrame()
SQUARE = np.array([(0.0, 0.0), (10.0, 0.0), (10.0, 10.0), (0.0, 10.0)])
# An L: the square with its north-east quarter (4..10, 4..10) cut away.
ELL = np.array([(0.0, 0.0), (10.0, 0.0), (10.0, 4.0), (4.0, 4.0), (4.0, 10.0), (0.0, 10.0)])


# ---- geometry ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize(("vertices", "e", "n", "inside"), [
    (SQUARE, 5.0, 5.0, True), (SQUARE, 9.99, 0.01, True), (SQUARE, 15.0, 5.0, False), (SQUARE, -1.0, 5.0, False),
    (SQUARE, 5.0, 10.5, False), (SQUARE, 5.0, -0.5, False),
    (ELL, 2.0, 8.0, True), (ELL, 8.0, 2.0, True), (ELL, 8.0, 8.0, False), (ELL, 4.5, 4.5, False),
    (ELL[::-1], 2.0, 8.0, True), (ELL[::-1], 8.0, 8.0, False),  # the winding direction does not matter
])
def test_point_in_polygon(vertices: np.ndarray, e: float, n: float, inside: bool) -> None:
    assert inside_polygon(vertices, e, n) is inside


def test_point_in_circle_boundary_inside() -> None:
    assert inside_circle((3.0, 4.0), 5.0, 0.0, 0.0)  # 3-4-5: on the boundary
    assert not inside_circle((3.0, 4.0), 5.0, 6.1, 8.0)  # 5.06 m from the centre
    assert inside_circle((3.0, 4.0), 5.0, 3.0, 8.9)


def test_inside_any_inclusion_and_no_exclusion() -> None:
    square = Polygon(SQUARE, inclusion=True)
    hole = Circle((5.0, 5.0), 2.0, inclusion=False)
    far = Circle((100.0, 0.0), 5.0, inclusion=True)
    fence = Geofence((square, hole, far))
    assert fence.inside(1.0, 1.0)  # in the square, out of the hole
    assert not fence.inside(5.5, 5.5)  # in the hole
    assert fence.inside(102.0, 0.0)  # in the other inclusion only
    assert not fence.inside(50.0, 0.0)  # in no inclusion
    only_exclusion = Geofence((hole,))
    assert only_exclusion.inside(50.0, 0.0) and not only_exclusion.inside(5.0, 5.0)
    assert Geofence().inside(1e6, 1e6) and Geofence().empty


# ---- the stores -------------------------------------------------------------------------------------------
def geodetic(e: float, n: float) -> tuple[float, float]:
    lat, lon, _ = GEO.to_geodetic((e, n, 0.0))
    return lat, lon


def vertex(seq: int, e: float, n: float, count: int = 4, *,
           command: int = MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION) -> MissionItem:
    lat, lon = geodetic(e, n)
    return MissionItem(seq, MAV_FRAME_GLOBAL_INT, command, (float(count), 0.0, 0.0, 0.0), lat, lon, 0.0)


def circle(seq: int, e: float, n: float, radius: float, *,
           command: int = MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION) -> MissionItem:
    lat, lon = geodetic(e, n)
    return MissionItem(seq, MAV_FRAME_GLOBAL_INT, command, (radius, 0.0, 0.0, 0.0), lat, lon, 0.0)


def rally(seq: int, e: float, n: float, alt: float = 0.0, *, command: int = MAV_CMD_NAV_RALLY_POINT) -> MissionItem:
    lat, lon = geodetic(e, n)
    return MissionItem(seq, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command, (0.0, 0.0, 0.0, 0.0), lat, lon, alt)


FENCE = [vertex(0, -20.0, -20.0), vertex(1, 20.0, -20.0), vertex(2, 20.0, 20.0), vertex(3, -20.0, 20.0),
         circle(4, 10.0, 10.0, 3.0)]


def upload(s: MissionServer, items: list[MissionItem], mtype: int) -> Msg:
    """Upload ``items`` as a client would: each as requested, until the server's MISSION_ACK."""
    out = s.count(GCS, len(items), mtype, 0.0)
    for it in items:
        req = out[0]
        if req.name == "MISSION_ACK":
            break
        assert req.name == "MISSION_REQUEST_INT", out
        assert (req.fields["seq"], req.fields["mission_type"]) == (it.seq, mtype)
        out = s.item(GCS, it, mtype, 0.0)
    assert out[0].name == "MISSION_ACK"
    return out[0]


def test_each_type_is_stored_downloaded_and_cleared_on_its_own() -> None:
    s = MissionServer()
    wp = MissionItem(0, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, MAV_CMD_NAV_WAYPOINT, (0, 0, 0, 0), 47.4, 8.5, 3.0)
    assert upload(s, [wp], MAV_MISSION_TYPE_MISSION).fields["type"] == MAV_MISSION_ACCEPTED
    ack = upload(s, FENCE, MAV_MISSION_TYPE_FENCE)
    assert ack.fields == {"target_system": 255, "target_component": 190, "type": MAV_MISSION_ACCEPTED,
                          "mission_type": MAV_MISSION_TYPE_FENCE}
    assert upload(s, [rally(0, 30.0, 0.0), rally(1, -5.0, 3.0, 4.0)], MAV_MISSION_TYPE_RALLY).fields["type"] == 0
    assert (len(s.items), len(s.fence), len(s.rally)) == (1, 5, 2)
    assert s.version == 1 and s.versions[MAV_MISSION_TYPE_FENCE] == 1  # the fence left the mission alone
    count = s.request_list(GCS, MAV_MISSION_TYPE_FENCE)[0].fields
    assert (count["count"], count["mission_type"]) == (5, MAV_MISSION_TYPE_FENCE)
    got = s.request_item(GCS, 2, MAV_MISSION_TYPE_FENCE, as_int=True)[0].fields
    assert (got["command"], got["param1"], got["mission_type"], got["current"]) == (
        MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, 4.0, MAV_MISSION_TYPE_FENCE, 0)
    assert (got["x"], got["y"]) == (round(FENCE[2].lat_deg * 1e7), round(FENCE[2].lon_deg * 1e7))
    got = s.request_item(GCS, 1, MAV_MISSION_TYPE_RALLY, as_int=True)[0].fields
    assert (got["command"], got["z"], got["frame"]) == (MAV_CMD_NAV_RALLY_POINT, 4.0, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT)
    out = s.clear(GCS, MAV_MISSION_TYPE_FENCE)
    assert [m.name for m in out] == ["MISSION_ACK"] and out[0].fields["mission_type"] == MAV_MISSION_TYPE_FENCE
    assert (len(s.items), len(s.fence), len(s.rally)) == (1, 0, 2)
    s.clear(GCS, MAV_MISSION_TYPE_ALL)
    assert (len(s.items), len(s.fence), len(s.rally)) == (0, 0, 0)


@pytest.mark.parametrize(("items", "mtype", "result"), [
    ([vertex(0, 0, 0, 2), vertex(1, 5, 0, 2)], MAV_MISSION_TYPE_FENCE, MAV_MISSION_ERROR),  # fewer than 3
    ([vertex(0, 0, 0), vertex(1, 5, 0), vertex(2, 5, 5), circle(3, 0, 0, 2)], MAV_MISSION_TYPE_FENCE,
     MAV_MISSION_ERROR),  # a 4-vertex polygon of 3 items
    ([circle(0, 0, 0, 0.0)], MAV_MISSION_TYPE_FENCE, MAV_MISSION_INVALID_PARAM1),  # no radius
    ([rally(0, 0, 0)], MAV_MISSION_TYPE_FENCE, MAV_MISSION_UNSUPPORTED),  # a rally point in a fence
    ([MissionItem(0, 1, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, (5.0, 0, 0, 0), 0.0, 0.0, 0.0)],
     MAV_MISSION_TYPE_FENCE, MAV_MISSION_UNSUPPORTED_FRAME),  # LOCAL_NED
    ([rally(0, 0, 0, command=MAV_CMD_NAV_WAYPOINT)], MAV_MISSION_TYPE_RALLY, MAV_MISSION_UNSUPPORTED),
])
def test_a_bad_fence_or_rally_upload_is_refused_and_keeps_the_old_one(items: list[MissionItem], mtype: int,
                                                                       result: int) -> None:
    s = MissionServer()
    upload(s, FENCE, MAV_MISSION_TYPE_FENCE)
    upload(s, [rally(0, 1.0, 1.0)], MAV_MISSION_TYPE_RALLY)
    assert upload(s, items, mtype).fields == {"target_system": 255, "target_component": 190, "type": result,
                                              "mission_type": mtype}
    assert len(s.fence) == 5 and len(s.rally) == 1 and s.texts and not s.uploading


def test_an_item_of_another_type_ends_the_upload_and_too_many_rally_points_have_no_space() -> None:
    s = MissionServer()
    s.count(GCS, 2, MAV_MISSION_TYPE_FENCE, 0.0)
    out = s.item(GCS, FENCE[4], MAV_MISSION_TYPE_MISSION, 0.0)
    assert out[0].fields["type"] == MAV_MISSION_ERROR and not s.uploading  # PX4: "Unexpected mission type"
    out = s.count(GCS, 9, MAV_MISSION_TYPE_RALLY, 0.0)
    assert out[0].fields["type"] == MAV_MISSION_NO_SPACE and out[0].fields["mission_type"] == MAV_MISSION_TYPE_RALLY


def test_build_geofence_places_the_vertices_in_the_local_frame() -> None:
    fence = build_geofence(FENCE, GEO)
    poly, hole = fence.areas
    assert isinstance(poly, Polygon) and poly.inclusion
    np.testing.assert_allclose(poly.vertices_en, [(-20, -20), (20, -20), (20, 20), (-20, 20)], atol=1e-6)
    assert isinstance(hole, Circle) and not hole.inclusion and hole.radius_m == 3.0
    np.testing.assert_allclose(hole.centre_en, (10.0, 10.0), atol=1e-6)
    assert fence.inside(0.0, 0.0) and not fence.inside(10.0, 12.0) and not fence.inside(25.0, 0.0)


# ---- RTL_TYPE 0 -------------------------------------------------------------------------------------------
def test_rtl_goes_to_the_closest_rally_point_only_if_it_is_closer_than_home() -> None:
    home = (0.0, 0.0, 0.5)
    points = [rally(0, 30.0, 0.0, 2.0), rally(1, -100.0, 0.0)]
    dest = rtl_destination((25.0, 5.0, 10.0), home, points, GEO)
    assert dest == pytest.approx((30.0, 0.0, 2.5), abs=1e-6)  # relative altitude: above home
    assert rtl_destination((-5.0, 0.0, 10.0), home, points, GEO) == home
    assert rtl_destination((-90.0, 0.0, 10.0), home, points, GEO) == pytest.approx((-100.0, 0.0, 0.5), abs=1e-6)
    assert rtl_destination((25.0, 5.0, 10.0), home, [], GEO) == home


# ---- GF_ACTION --------------------------------------------------------------------------------------------
class Recorder:
    def __init__(self, cmd: Commander) -> None:
        self.cmd = cmd
        self.applied: list[Any] = []
        self.texts: list[tuple[int, str, str, dict[str, Any]]] = []
        self.holds = 0

    def apply(self, out: Any, *, command: int, event: str | None = None) -> None:
        self.applied.append(out)

    def notify(self, severity: int, text: str, event: str, **detail: Any) -> None:
        self.texts.append((severity, text, event, detail))

    def hold(self) -> None:
        self.holds += 1


def monitor(action: int, mode: tuple[int, int] = POSCTL) -> tuple[FenceMonitor, Commander, Recorder,
                                                                   dict[str, float]]:
    cmd = Commander(mode)
    assert cmd.arm(Readiness(plant_ok=True)).result == 0
    params = {"GF_ACTION": float(action)}
    rec = Recorder(cmd)
    mon = FenceMonitor(cmd, params, apply=rec.apply, notify=rec.notify, hold=rec.hold)
    mon.load(build_geofence(FENCE, GEO))
    return mon, cmd, rec, params


OUT = (25.0, 0.0, 3.0)  # outside the 40 m square
IN = (0.0, 0.0, 3.0)


@pytest.mark.parametrize(("action", "mode_after", "mode_later"), [
    (1, POSCTL, POSCTL), (2, LOITER, LOITER), (3, LOITER, RTL), (5, LOITER, LAND),
])
def test_each_gf_action_on_a_breach(action: int, mode_after: tuple[int, int], mode_later: tuple[int, int]) -> None:
    mon, cmd, rec, _ = monitor(action)
    mon.check(0, IN, None)
    assert rec.texts == [] and cmd.mode == POSCTL
    mon.check(20_000, OUT, None)
    assert [(t[0], t[1], t[2]) for t in rec.texts] == [(2, BREACH_TEXT, "geofence_breach")]
    assert rec.texts[0][3]["reason"] == "outside the geofence" and mon.breaches == 1
    assert cmd.mode == mode_after
    assert cmd.failsafe == (None if action == 1 else "geofence violation")
    mon.check(40_000, OUT, None)  # still outside: told once
    assert len(rec.texts) == 1
    step = cmd.failsafe_step(20_000 + 5_000_000, 5_000_000)  # COM_FAIL_ACT_T's hold, then the action
    assert step is None or step.changed
    assert cmd.mode == mode_later


def test_gf_action_none_checks_nothing_and_a_new_breach_is_told_again() -> None:
    mon, cmd, rec, params = monitor(0)
    mon.check(0, OUT, None)
    assert rec.texts == [] and mon.breaches == 0 and cmd.mode == POSCTL
    params["GF_ACTION"] = 1.0
    mon.check(20_000, OUT, None)
    mon.check(40_000, IN, None)
    mon.check(60_000, OUT, None)
    assert mon.breaches == 2 and len(rec.texts) == 2


def test_a_breach_in_auto_loiter_holds_where_the_vehicle_is() -> None:
    mon, cmd, rec, _ = monitor(2, LOITER)  # e.g. flying to a goto's target
    mon.check(0, OUT, None)
    assert cmd.mode == LOITER and cmd.failsafe == "geofence violation" and rec.holds == 1


def test_the_max_distance_limits_breach_beside_the_stored_fence() -> None:
    mon, cmd, rec, _ = monitor(2)
    mon.load(Geofence())
    limits = Fence((0.0, 0.0, 0.0), 10.0, 5.0)
    mon.check(0, (0.0, 8.0, 3.0), limits)
    assert rec.texts == []
    mon.check(20_000, (0.0, 8.0, 6.0), limits)
    assert rec.texts[0][3]["reason"] == "outside geofence: 6.0 m vertical > 5 m" and cmd.mode == LOITER


# ---- the glue, over a host that is only fc.mission_link.MissionHost -------------------------------------------
class Host:
    """The members of MissionHost and nothing else, over real stores and deciders."""

    def __init__(self) -> None:
        from fc.navigator.modes import Navigator
        from fc.params import FAILSAFE_PARAMS
        from fc.setpoint import SetpointStore

        self.params = {d.name: float(d.default) for d in FAILSAFE_PARAMS}
        self.replies: list[Any] = []
        self.missions = MissionServer()
        self.commander = Commander(POSCTL)
        self.navigator = Navigator(self.params, SetpointStore())
        self.geo = GEO
        self.home: tuple[float, float, float] | None = (0.0, 0.0, 0.0)
        self.wall_s = 0.0
        self.st: Any = None
        self.events: list[str] = []
        self.geofence = FenceMonitor(self.commander, self.params, apply=self.apply, notify=self.notify,
                                     hold=lambda: None)

    def notify(self, severity: int, text: str, event: str, **detail: Any) -> None:
        self.events.append(event)

    def log_event(self, event: str, **detail: Any) -> None:
        self.events.append(event)

    def refusal(self, text: str, **detail: Any) -> None:
        self.events.append("refusal")

    def apply(self, out: Any, *, command: int, event: str | None = None) -> None:
        self.events.append("apply")

    def readiness(self) -> Readiness:
        return Readiness(plant_ok=True)

    def submit_setpoint(self, fields: dict[str, Any]) -> None:
        self.events.append("setpoint")

    def takeoff_target(self, z_now: float) -> float:
        return z_now + 2.5


def _send(link: Any, msg_id: int, mtype: int, **fields: Any) -> None:
    from types import SimpleNamespace

    from fc.mavlink.gcs import MissionRequest

    link.on_request("gcs", MissionRequest(msg_id, SimpleNamespace(**{"mission_type": mtype, **fields}), 255, 190,
                                          ("127.0.0.1", 14550)))


def test_mission_link_loads_an_uploaded_fence_and_returns_to_the_closest_rally_point() -> None:
    from types import SimpleNamespace

    from fc.mission_link import MissionLink
    from fc.navigator.tasks import RtlTask

    host = Host()
    link = MissionLink(host)
    ids = {"count": 44, "item_int": 73}  # MISSION_COUNT, MISSION_ITEM_INT (wire(): the item's fields)
    for mtype, items in ((MAV_MISSION_TYPE_FENCE, FENCE), (MAV_MISSION_TYPE_RALLY, [rally(0, 30.0, 0.0, 2.0)])):
        _send(link, ids["count"], mtype, count=len(items))
        for it in items:
            _send(link, ids["item_int"], mtype, **it.wire(mtype))
    assert len(host.geofence.geofence.areas) == 2 and "fence" in host.events and "rally" in host.events
    assert host.geofence.violation((25.0, 0.0, 3.0), None) == "outside the geofence"
    assert host.commander.arm(host.readiness()).changed
    host.st = SimpleNamespace(pos=(25.0, 5.0, 10.0))
    host.commander.main_mode, host.commander.sub_mode = RTL
    link.mode_changed()
    task = host.navigator.task
    assert isinstance(task, RtlTask)
    assert task.home == pytest.approx((30.0, 0.0, 2.0), abs=0.01)  # degE7 on the wire: ~1 cm
    assert task.ground_z == 0.0  # the landing profile's heights still count from home's ground
