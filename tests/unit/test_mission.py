"""The mission server (fc.mission) on a fake clock: upload with retransmission and timeout, refusals with the
specific MAV_MISSION_RESULT, an interrupted upload keeping the previous mission, download, clear, set-current
(fence and rally: tests/unit/test_fence.py)."""

from __future__ import annotations

import math

import pytest

from fc.mission import (
    MAV_CMD_DO_CHANGE_SPEED,
    MAV_CMD_DO_JUMP,
    MAV_CMD_NAV_TAKEOFF,
    MAV_CMD_NAV_WAYPOINT,
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
    MAV_FRAME_MISSION,
    MAV_MISSION_ACCEPTED,
    MAV_MISSION_INVALID_PARAM1,
    MAV_MISSION_INVALID_PARAM2,
    MAV_MISSION_INVALID_PARAM5_X,
    MAV_MISSION_INVALID_PARAM6_Y,
    MAV_MISSION_INVALID_PARAM7,
    MAV_MISSION_INVALID_SEQUENCE,
    MAV_MISSION_NO_SPACE,
    MAV_MISSION_TYPE_FENCE,
    MAV_MISSION_TYPE_MISSION,
    MAV_MISSION_TYPE_RALLY,
    MAV_MISSION_UNSUPPORTED,
    MAV_MISSION_UNSUPPORTED_FRAME,
    MAX_ITEMS,
    MISSION_STATE_NO_MISSION,
    MISSION_STATE_NOT_STARTED,
    RETRY_S,
    TIMEOUT_S,
    MissionItem,
    MissionServer,
    Msg,
)

GCS = (255, 190)
M = MAV_MISSION_TYPE_MISSION


def wp(seq: int, lat: float = 47.4, lon: float = 8.5, alt: float = 3.0, *, command: int = MAV_CMD_NAV_WAYPOINT,
       frame: int = MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, params: tuple[float, float, float, float] = (0, 0, 0, 0)
       ) -> MissionItem:
    return MissionItem(seq, frame, command, params, lat, lon, alt)


def only(msgs: list[Msg], name: str) -> Msg:
    assert [m.name for m in msgs] == [name] or msgs[0].name == name, msgs
    return msgs[0]


def upload(server: MissionServer, items: list[MissionItem], t: float = 0.0) -> list[Msg]:
    out = server.count(GCS, len(items), M, t)
    for it in items:
        assert out[0].name == "MISSION_REQUEST_INT" and out[0].fields["seq"] == it.seq
        out = server.item(GCS, it, M, t)
    return out


def test_upload_requests_each_item_then_acks_and_replaces_the_mission() -> None:
    s = MissionServer()
    assert s.mission_current().fields["mission_state"] == MISSION_STATE_NO_MISSION
    out = upload(s, [wp(0), wp(1), wp(2)])
    assert out[0] == Msg("MISSION_ACK", {"target_system": 255, "target_component": 190, "type": MAV_MISSION_ACCEPTED,
                                         "mission_type": M})
    assert out[1].name == "MISSION_CURRENT" and out[1].fields["total"] == 3
    assert out[1].fields["mission_state"] == MISSION_STATE_NOT_STARTED
    assert [i.seq for i in s.items] == [0, 1, 2] and s.version == 1 and s.current == 0


def test_a_lost_request_is_sent_again_then_the_upload_times_out_keeping_the_old_mission() -> None:
    s = MissionServer()
    upload(s, [wp(0), wp(1)])
    old = list(s.items)
    s.count(GCS, 3, M, 100.0)
    s.item(GCS, wp(0, alt=9.0), M, 100.0)
    assert s.pump(100.0 + RETRY_S / 2) == []  # not yet
    again = s.pump(100.0 + RETRY_S)
    assert only(again, "MISSION_REQUEST_INT").fields["seq"] == 1
    assert s.pump(100.0 + TIMEOUT_S) == [] and not s.uploading and s.timeouts == 1
    assert s.items == old and s.version == 1  # interrupted half-way: the previous mission intact
    assert "timed out" in s.texts[-1]


def test_a_duplicate_item_is_ignored_and_a_lost_final_ack_is_repeated() -> None:
    s = MissionServer()
    s.count(GCS, 2, M, 0.0)
    assert only(s.item(GCS, wp(0), M, 0.0), "MISSION_REQUEST_INT").fields["seq"] == 1
    assert s.item(GCS, wp(0), M, 0.1) == []  # the client sent it again: our request is on its way
    assert only(s.item(GCS, wp(1), M, 0.2), "MISSION_ACK").fields["type"] == MAV_MISSION_ACCEPTED
    assert only(s.item(GCS, wp(1), M, 0.3), "MISSION_ACK").fields["type"] == MAV_MISSION_ACCEPTED
    assert s.version == 1  # stored once


def test_an_item_out_of_sequence_ends_the_upload_and_keeps_the_old_mission() -> None:
    s = MissionServer()
    upload(s, [wp(0)])
    s.count(GCS, 3, M, 0.0)
    s.item(GCS, wp(0), M, 0.0)
    out = s.item(GCS, wp(2), M, 0.0)
    assert only(out, "MISSION_ACK").fields["type"] == MAV_MISSION_INVALID_SEQUENCE
    assert len(s.items) == 1 and not s.uploading


@pytest.mark.parametrize(("item", "result"), [
    (wp(1, command=31000), MAV_MISSION_UNSUPPORTED),
    (wp(1, frame=1), MAV_MISSION_UNSUPPORTED_FRAME),  # LOCAL_NED
    (wp(1, lat=91.0), MAV_MISSION_INVALID_PARAM5_X),
    (wp(1, lon=-181.0), MAV_MISSION_INVALID_PARAM6_Y),
    (wp(1, alt=math.nan), MAV_MISSION_INVALID_PARAM7),
    (wp(1, params=(-1.0, 0, 0, 0)), MAV_MISSION_INVALID_PARAM1),  # negative hold time
    (wp(1, command=MAV_CMD_DO_JUMP, frame=MAV_FRAME_MISSION, params=(5.0, 1.0, 0, 0)), MAV_MISSION_INVALID_PARAM1),
    (wp(1, alt=1e15), MAV_MISSION_INVALID_PARAM7),  # beyond TARGET_ALT_LIMIT_M: no trajectory reaches it
    (wp(1, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, params=(1.0, 1e-6, -1.0, 0)),
     MAV_MISSION_INVALID_PARAM2),  # below MIN_TARGET_SPEED_MPS
    (wp(1, command=MAV_CMD_DO_CHANGE_SPEED, frame=MAV_FRAME_MISSION, params=(1.0, 25.0, -1.0, 0)),
     MAV_MISSION_INVALID_PARAM2),  # above MPC_XY_CRUISE's 20 m/s
])
def test_a_bad_item_is_refused_with_its_specific_result(item: MissionItem, result: int) -> None:
    s = MissionServer()
    upload(s, [wp(0), wp(1)])
    s.count(GCS, 3, M, 0.0)
    s.item(GCS, wp(0), M, 0.0)
    out = s.item(GCS, item, M, 0.0)
    assert only(out, "MISSION_ACK").fields["type"] == result
    assert len(s.items) == 2 and s.version == 1 and s.texts  # the old mission stays; the reason is told


def test_takeoff_here_and_do_jump_are_accepted() -> None:
    s = MissionServer()
    items = [wp(0, lat=math.nan, lon=math.nan, command=MAV_CMD_NAV_TAKEOFF), wp(1),
             wp(2, command=MAV_CMD_DO_JUMP, frame=MAV_FRAME_MISSION, params=(1.0, 2.0, 0, 0))]
    assert upload(s, items)[0].fields["type"] == MAV_MISSION_ACCEPTED


def test_fence_and_rally_start_empty_an_unknown_type_is_refused_and_a_long_mission_has_no_space() -> None:
    s = MissionServer()
    for mtype in (MAV_MISSION_TYPE_FENCE, MAV_MISSION_TYPE_RALLY):
        assert only(s.request_list(GCS, mtype), "MISSION_COUNT").fields["count"] == 0
    ack = only(s.count(GCS, 2, 3, 0.0), "MISSION_ACK")
    assert ack.fields["type"] == MAV_MISSION_UNSUPPORTED and ack.fields["mission_type"] == 3
    assert only(s.count(GCS, MAX_ITEMS + 1, M, 0.0), "MISSION_ACK").fields["type"] == MAV_MISSION_NO_SPACE


def test_download_clear_and_set_current() -> None:
    s = MissionServer()
    upload(s, [wp(0, lat=47.3977420, lon=8.5455940), wp(1)])
    assert only(s.request_list(GCS, M), "MISSION_COUNT").fields["count"] == 2
    item = only(s.request_item(GCS, 0, M, as_int=True), "MISSION_ITEM_INT").fields
    assert (item["x"], item["y"], item["z"], item["current"]) == (473977420, 85455940, 3.0, 1)
    legacy = only(s.request_item(GCS, 1, M, as_int=False), "MISSION_ITEM").fields
    assert legacy["x"] == pytest.approx(47.4) and legacy["current"] == 0
    assert only(s.request_item(GCS, 2, M, as_int=True), "MISSION_ACK").fields["type"] == MAV_MISSION_INVALID_SEQUENCE
    cur = only(s.set_current_request(1), "MISSION_CURRENT")
    assert cur.fields["seq"] == 1 and s.take_requested_current() == 1 and s.take_requested_current() is None
    assert s.set_current_request(7)[0].fields["seq"] == 1 and "no such item" in s.texts[-1]
    out = s.clear(GCS, M)
    assert out[0].fields["type"] == MAV_MISSION_ACCEPTED and s.items == [] and s.version == 2
    assert out[1].fields["mission_state"] == MISSION_STATE_NO_MISSION
    # An upload of 0 items clears too.
    upload(s, [wp(0)])
    assert s.count(GCS, 0, M, 0.0)[0].fields["type"] == MAV_MISSION_ACCEPTED and s.items == []
