"""The mission server: the MAVLink mission protocol as PX4's ``mavlink_mission.cpp`` speaks it, beside the
parameter server. No I/O and no clock: requests come in with the wall time (s) they arrived at, answers go out
as :class:`Msg` records (message name + fields) that the process encodes and sends on the requesting link.

Upload: MISSION_COUNT starts it (count 0 clears the mission); the server asks for each item with
MISSION_REQUEST_INT and, when an answer does not come within :data:`RETRY_S`, asks again, until
:data:`TIMEOUT_S` without progress aborts the transfer (MISSION_ACK OPERATION_CANCELLED is not sent: PX4 only
reports the timeout in a STATUSTEXT). MISSION_ITEM_INT (and the deprecated MISSION_ITEM, degrees as floats)
answers; a duplicate of the previous item is ignored, any other sequence gets MISSION_ACK INVALID_SEQUENCE and
ends the transfer. Each item is checked as it arrives (:func:`check_item`): an unsupported command, frame, or a
bad parameter ends the transfer with the specific ``MAV_MISSION_RESULT``. The new mission replaces the current
one only when its last item arrived and every item was good: an interrupted or refused upload leaves the
previous mission intact. The final MISSION_ACK ACCEPTED is sent again if the client repeats the last item (its
ACK was lost).

Download: MISSION_REQUEST_LIST -> MISSION_COUNT; MISSION_REQUEST_INT / MISSION_REQUEST (seq) -> the item;
the client's MISSION_ACK ends it. MISSION_CLEAR_ALL clears (MISSION_ACK ACCEPTED). MISSION_SET_CURRENT -> the
navigator's new current item and MISSION_CURRENT (an out-of-range seq: STATUSTEXT, nothing changes).

Targets: an altitude (AMSL or above home) beyond :data:`TARGET_ALT_LIMIT_M` and a DO_CHANGE_SPEED outside
:data:`MIN_TARGET_SPEED_MPS` .. :data:`MAX_TARGET_SPEED_MPS` are refused (MAV_MISSION_INVALID_PARAM7 / PARAM2;
DO_REPOSITION and NAV_TAKEOFF refuse them too): no jerk-limited leg (``fc.navigator.trajectory``) reaches a target
that far or flies that slowly, and the fastest is ``MPC_XY_CRUISE``'s maximum.

Mission types: 0 (mission), 1 (fence) and 2 (rally), each stored on its own (uploading or clearing one leaves
the others alone) and each with its own item checks (:func:`check_item`, :func:`check_fence_item` and
:func:`check_fence`, :func:`check_rally_item`; fc.fence uses what they store). An item of another type in an
upload ends it with MISSION_ACK ``MAV_MISSION_ERROR`` (PX4's answer); so does a polygon of fewer than 3 vertices.
MISSION_CLEAR_ALL clears its ``mission_type`` (``MAV_MISSION_TYPE_ALL``: all three).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, NamedTuple

#: The largest altitude magnitude (m, AMSL or above home) a target may give: a mission item, DO_REPOSITION,
#: NAV_TAKEOFF. Beyond it the target is refused (100 km; Ruckig finds no trajectory for a leg above ~1e14 m).
TARGET_ALT_LIMIT_M = 100_000.0
#: The slowest horizontal speed (m/s) a DO_CHANGE_SPEED item or DO_REPOSITION may ask: MPC_XY_CRUISE's minimum
#: (fc.params); a slower one is refused (a leg at 1e-6 m/s would take years, and Ruckig gives up).
MIN_TARGET_SPEED_MPS = 0.5
#: The fastest (m/s): MPC_XY_CRUISE's maximum; faster is refused the same way.
MAX_TARGET_SPEED_MPS = 20.0

# MAV_MISSION_RESULT
MAV_MISSION_ACCEPTED = 0
MAV_MISSION_ERROR = 1
MAV_MISSION_UNSUPPORTED_FRAME = 2
MAV_MISSION_UNSUPPORTED = 3
MAV_MISSION_NO_SPACE = 4
MAV_MISSION_INVALID = 5
MAV_MISSION_INVALID_PARAM1 = 6
MAV_MISSION_INVALID_PARAM2 = 7
MAV_MISSION_INVALID_PARAM5_X = 10
MAV_MISSION_INVALID_PARAM6_Y = 11
MAV_MISSION_INVALID_PARAM7 = 12
MAV_MISSION_INVALID_SEQUENCE = 13
MAV_MISSION_DENIED = 14
MAV_MISSION_OPERATION_CANCELLED = 15

# MAV_MISSION_TYPE
MAV_MISSION_TYPE_MISSION = 0
MAV_MISSION_TYPE_FENCE = 1
MAV_MISSION_TYPE_RALLY = 2
MAV_MISSION_TYPE_ALL = 255

# MAV_FRAME
MAV_FRAME_GLOBAL = 0
MAV_FRAME_MISSION = 2
MAV_FRAME_GLOBAL_RELATIVE_ALT = 3
MAV_FRAME_GLOBAL_INT = 5
MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
GLOBAL_FRAMES = frozenset({MAV_FRAME_GLOBAL, MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_INT,
                           MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})
RELATIVE_FRAMES = frozenset({MAV_FRAME_GLOBAL_RELATIVE_ALT, MAV_FRAME_GLOBAL_RELATIVE_ALT_INT})

# MAV_CMD of the items flown (fc.navigator.mission)
MAV_CMD_NAV_WAYPOINT = 16
MAV_CMD_NAV_LOITER_TIME = 19
MAV_CMD_NAV_RETURN_TO_LAUNCH = 20
MAV_CMD_NAV_LAND = 21
MAV_CMD_NAV_TAKEOFF = 22
MAV_CMD_DO_JUMP = 177
MAV_CMD_DO_CHANGE_SPEED = 178
NAV_COMMANDS = frozenset({MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME, MAV_CMD_NAV_LAND, MAV_CMD_NAV_TAKEOFF})
SUPPORTED_COMMANDS = NAV_COMMANDS | {MAV_CMD_NAV_RETURN_TO_LAUNCH, MAV_CMD_DO_JUMP, MAV_CMD_DO_CHANGE_SPEED}

# MAV_CMD of the fence and rally items (fc.fence)
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION = 5003
MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION = 5004
MAV_CMD_NAV_RALLY_POINT = 5100
POLYGON_COMMANDS = frozenset({MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION})
CIRCLE_COMMANDS = frozenset({MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION})
INCLUSION_COMMANDS = frozenset({MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION})
#: Most items of each type PX4's dataman holds (DM_KEY_FENCE_POINTS_MAX, DM_KEY_SAFE_POINTS_MAX).
MAX_FENCE_ITEMS = 64
MAX_RALLY_ITEMS = 8

# MAV_MISSION_STATE (MISSION_CURRENT.mission_state)
MISSION_STATE_NO_MISSION = 1
MISSION_STATE_NOT_STARTED = 2
MISSION_STATE_ACTIVE = 3
MISSION_STATE_COMPLETE = 5

#: Largest mission (PX4's dataman holds 500 on small boards).
MAX_ITEMS = 500
#: Re-request an item not answered within this (wall s); abort an upload without progress for TIMEOUT_S.
RETRY_S = 0.25
TIMEOUT_S = 5.0


class Msg(NamedTuple):
    """One message to send on the link the request came from: its name and fields (by name)."""

    name: str
    fields: dict[str, Any]


@dataclass(frozen=True)
class MissionItem:
    """One stored item (MISSION_ITEM_INT's fields; x/y as degrees for global frames)."""

    seq: int
    frame: int
    command: int
    params: tuple[float, float, float, float]
    lat_deg: float
    lon_deg: float
    alt_m: float
    autocontinue: int = 1

    @property
    def relative_alt(self) -> bool:
        return self.frame in RELATIVE_FRAMES

    def wire(self, mission_type: int = MAV_MISSION_TYPE_MISSION, *, as_int: bool = True) -> dict[str, Any]:
        """MISSION_ITEM_INT (or MISSION_ITEM) fields, current = 0 (the server says which is current)."""
        p = self.params
        glob = self.frame in GLOBAL_FRAMES
        x: float | int = self.lat_deg
        y: float | int = self.lon_deg
        if as_int:
            x = round(self.lat_deg * 1e7) if glob else round(self.lat_deg)
            y = round(self.lon_deg * 1e7) if glob else round(self.lon_deg)
        return {"seq": self.seq, "frame": self.frame, "command": self.command, "current": 0,
                "autocontinue": self.autocontinue, "param1": p[0], "param2": p[1], "param3": p[2], "param4": p[3],
                "x": x, "y": y, "z": self.alt_m, "mission_type": mission_type}


def item_from_wire(msg: Any, *, as_int: bool) -> MissionItem:
    """A MISSION_ITEM_INT (``as_int``: x/y are degrees * 1e7 in global frames) or MISSION_ITEM record."""
    frame = int(msg.frame)
    x, y = float(msg.x), float(msg.y)
    if as_int and frame in GLOBAL_FRAMES:
        x, y = x * 1e-7, y * 1e-7
    return MissionItem(int(msg.seq), frame, int(msg.command),
                       (float(msg.param1), float(msg.param2), float(msg.param3), float(msg.param4)),
                       x, y, float(msg.z), int(msg.autocontinue))


def check_item(item: MissionItem, count: int) -> tuple[int, str] | None:
    """PX4's checks of one item of a ``count``-item mission: None if good, else (MAV_MISSION_RESULT, text)."""
    cmd = item.command
    if cmd not in SUPPORTED_COMMANDS:
        return MAV_MISSION_UNSUPPORTED, f"item {item.seq}: command {cmd} not supported"
    p = item.params
    if cmd in NAV_COMMANDS:
        if item.frame not in GLOBAL_FRAMES:
            return MAV_MISSION_UNSUPPORTED_FRAME, f"item {item.seq}: frame {item.frame} not supported"
        # A NaN (or 0, 0 for land/takeoff) position means "here" to PX4 only for takeoff and land.
        here_ok = cmd in (MAV_CMD_NAV_TAKEOFF, MAV_CMD_NAV_LAND)
        if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0) and not (
                here_ok and math.isnan(item.lat_deg)):
            return MAV_MISSION_INVALID_PARAM5_X, f"item {item.seq}: latitude {item.lat_deg!r} out of range"
        if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0) and not (
                here_ok and math.isnan(item.lon_deg)):
            return MAV_MISSION_INVALID_PARAM6_Y, f"item {item.seq}: longitude {item.lon_deg!r} out of range"
        if not math.isfinite(item.alt_m) and cmd != MAV_CMD_NAV_LAND:
            return MAV_MISSION_INVALID_PARAM7, f"item {item.seq}: altitude {item.alt_m!r} not a number"
        if abs(item.alt_m) > TARGET_ALT_LIMIT_M:
            return MAV_MISSION_INVALID_PARAM7, (f"item {item.seq}: altitude {item.alt_m:.3g} m beyond "
                                                f"+-{TARGET_ALT_LIMIT_M / 1e3:.0f} km")
        if cmd in (MAV_CMD_NAV_WAYPOINT, MAV_CMD_NAV_LOITER_TIME) and p[0] < 0.0:
            return MAV_MISSION_INVALID_PARAM1, f"item {item.seq}: hold time {p[0]!r} is negative"
        if cmd == MAV_CMD_NAV_WAYPOINT and p[1] < 0.0:
            return MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: acceptance radius {p[1]!r} is negative"
    elif cmd == MAV_CMD_DO_JUMP:
        target = p[0]
        if not (math.isfinite(target) and target == int(target) and 0 <= target < count and target != item.seq):
            return MAV_MISSION_INVALID_PARAM1, f"item {item.seq}: DO_JUMP target {target!r} not an item"
        if not (math.isfinite(p[1]) and p[1] >= -1.0):
            return MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: DO_JUMP repeat {p[1]!r} invalid"
    elif cmd == MAV_CMD_DO_CHANGE_SPEED and math.isfinite(p[1]) and p[1] > MAX_TARGET_SPEED_MPS:
        return MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: speed {p[1]!r} m/s above {MAX_TARGET_SPEED_MPS:.0f}"
    elif cmd == MAV_CMD_DO_CHANGE_SPEED and 0.0 < p[1] < MIN_TARGET_SPEED_MPS:
        return MAV_MISSION_INVALID_PARAM2, f"item {item.seq}: speed {p[1]:.3g} m/s below {MIN_TARGET_SPEED_MPS}"
    return None


Bad = tuple[int, str] | None


def _check_position(item: MissionItem, what: str) -> Bad:
    if item.frame not in GLOBAL_FRAMES:
        return MAV_MISSION_UNSUPPORTED_FRAME, f"{what} {item.seq}: frame {item.frame} not supported"
    if not (math.isfinite(item.lat_deg) and -90.0 <= item.lat_deg <= 90.0):
        return MAV_MISSION_INVALID_PARAM5_X, f"{what} {item.seq}: latitude {item.lat_deg!r} out of range"
    if not (math.isfinite(item.lon_deg) and -180.0 <= item.lon_deg <= 180.0):
        return MAV_MISSION_INVALID_PARAM6_Y, f"{what} {item.seq}: longitude {item.lon_deg!r} out of range"
    return None


def check_fence_item(item: MissionItem) -> Bad:
    """One fence item: None if good, else (MAV_MISSION_RESULT, text). A polygon of fewer than 3 vertices is
    MAV_MISSION_ERROR, as PX4 answers it."""
    cmd = item.command
    if cmd not in POLYGON_COMMANDS and cmd not in CIRCLE_COMMANDS:
        return MAV_MISSION_UNSUPPORTED, f"fence item {item.seq}: command {cmd} not supported"
    bad = _check_position(item, "fence item")
    if bad is not None:
        return bad
    p1 = item.params[0]
    if cmd in POLYGON_COMMANDS and not (math.isfinite(p1) and round(p1) >= 3):
        return MAV_MISSION_ERROR, f"fence item {item.seq}: polygon of {p1!r} vertices (at least 3)"
    if cmd in CIRCLE_COMMANDS and not (math.isfinite(p1) and p1 > 0.0):
        return MAV_MISSION_INVALID_PARAM1, f"fence item {item.seq}: circle radius {p1!r} m not positive"
    return None


def check_fence(items: Sequence[MissionItem]) -> Bad:
    """The whole fence: each polygon is its vertex count of consecutive items of one command and count."""
    i = 0
    while i < len(items):
        it = items[i]
        if it.command in POLYGON_COMMANDS:
            count = round(it.params[0])
            group = items[i:i + count]
            if len(group) < count or any(g.command != it.command or round(g.params[0]) != count for g in group):
                return MAV_MISSION_ERROR, f"fence item {it.seq}: polygon of {count} vertices is incomplete"
            i += count
        else:
            i += 1
    return None


def check_rally_item(item: MissionItem) -> Bad:
    cmd = item.command
    if cmd != MAV_CMD_NAV_RALLY_POINT:
        return MAV_MISSION_UNSUPPORTED, f"rally item {item.seq}: command {cmd} not supported"
    bad = _check_position(item, "rally item")
    if bad is not None:
        return bad
    if not (math.isfinite(item.alt_m) and abs(item.alt_m) <= TARGET_ALT_LIMIT_M):
        return MAV_MISSION_INVALID_PARAM7, f"rally item {item.seq}: altitude {item.alt_m!r} out of range"
    return None


@dataclass
class _Upload:
    partner: tuple[int, int]
    count: int
    mission_type: int = MAV_MISSION_TYPE_MISSION
    items: list[MissionItem] = field(default_factory=list)
    last_request_s: float = 0.0
    last_progress_s: float = 0.0


#: Per mission type: its name in texts, the most items it holds, the check of one item (and of the whole list).
TYPE_NAMES = {MAV_MISSION_TYPE_MISSION: "mission", MAV_MISSION_TYPE_FENCE: "fence", MAV_MISSION_TYPE_RALLY: "rally"}
TYPE_MAX_ITEMS = {MAV_MISSION_TYPE_MISSION: MAX_ITEMS, MAV_MISSION_TYPE_FENCE: MAX_FENCE_ITEMS,
                  MAV_MISSION_TYPE_RALLY: MAX_RALLY_ITEMS}


def _check_typed(item: MissionItem, mission_type: int, count: int) -> Bad:
    if mission_type == MAV_MISSION_TYPE_FENCE:
        return check_fence_item(item)
    if mission_type == MAV_MISSION_TYPE_RALLY:
        return check_rally_item(item)
    return check_item(item, count)


class MissionServer:
    """The stores of the three mission types and the transfer state (one transfer at a time, as PX4).

    ``items`` is the current mission, ``fence`` and ``rally`` the other two types' items (each replaced only by
    an upload or a clear of its own type); ``versions`` counts each type's replacements (``version``: the
    mission's; the navigator restarts on a new one), ``current`` the current item (the navigator reports
    progress with :meth:`set_current`). ``texts`` collects STATUSTEXTs for the process to send.
    """

    def __init__(self) -> None:
        self.stored: dict[int, list[MissionItem]] = {t: [] for t in TYPE_NAMES}
        self.versions: dict[int, int] = {t: 0 for t in TYPE_NAMES}
        self.current = 0
        self.state = MISSION_STATE_NO_MISSION
        self.in_mission_mode = False
        self.uploads = 0
        self.uploads_refused = 0
        self.timeouts = 0
        self.texts: list[str] = []
        self._up: _Upload | None = None
        self._up_done: tuple[tuple[int, int], int, int] | None = None  # (partner, last seq, type) of the last upload
        self._current_on_request: int | None = None

    # ---- views -----------------------------------------------------------------------------------------
    @property
    def items(self) -> list[MissionItem]:
        return self.stored[MAV_MISSION_TYPE_MISSION]

    @property
    def fence(self) -> list[MissionItem]:
        return self.stored[MAV_MISSION_TYPE_FENCE]

    @property
    def rally(self) -> list[MissionItem]:
        return self.stored[MAV_MISSION_TYPE_RALLY]

    @property
    def version(self) -> int:
        return self.versions[MAV_MISSION_TYPE_MISSION]

    @property
    def uploading(self) -> bool:
        return self._up is not None

    def mission_current(self) -> Msg:
        state = MISSION_STATE_NO_MISSION if not self.items else self.state
        return Msg("MISSION_CURRENT", {"seq": self.current, "total": len(self.items), "mission_state": state,
                                       "mission_mode": 1 if self.in_mission_mode else 0})

    # ---- the navigator's side ----------------------------------------------------------------------------
    def set_current(self, seq: int) -> list[Msg]:
        """The navigator moved to item ``seq``: MISSION_CURRENT at once (PX4 sends it on every change)."""
        if seq == self.current:
            return []
        self.current = seq
        return [self.mission_current()]

    def item_reached(self, seq: int) -> list[Msg]:
        return [Msg("MISSION_ITEM_REACHED", {"seq": seq})]

    # ---- requests -----------------------------------------------------------------------------------------
    def _ack(self, partner: tuple[int, int], result: int, mission_type: int = MAV_MISSION_TYPE_MISSION) -> Msg:
        return Msg("MISSION_ACK", {"target_system": partner[0], "target_component": partner[1], "type": result,
                                   "mission_type": mission_type})

    def _request(self, partner: tuple[int, int], seq: int, mission_type: int) -> Msg:
        return Msg("MISSION_REQUEST_INT", {"target_system": partner[0], "target_component": partner[1],
                                           "seq": seq, "mission_type": mission_type})

    def _done(self, partner: tuple[int, int], mission_type: int) -> list[Msg]:
        """An upload or a clear of ``mission_type`` replaced its store: the ACK (and the mission's state)."""
        out = [self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)]
        if mission_type == MAV_MISSION_TYPE_MISSION:
            out.append(self.mission_current())
        return out

    def count(self, partner: tuple[int, int], count: int, mission_type: int, now_s: float) -> list[Msg]:
        """MISSION_COUNT: start an upload of ``mission_type`` (a new one replaces one under way, as PX4)."""
        if mission_type not in TYPE_NAMES:
            self.uploads_refused += 1
            self.texts.append(f"mission type {mission_type} not supported")
            return [self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)]
        self._up = None
        most = TYPE_MAX_ITEMS[mission_type]
        if count > most:
            self.uploads_refused += 1
            self.texts.append(f"{TYPE_NAMES[mission_type]} of {count} items: at most {most}")
            return [self._ack(partner, MAV_MISSION_NO_SPACE, mission_type)]
        if count <= 0:
            self._replace([], mission_type)
            return self._done(partner, mission_type)
        self._up = _Upload(partner, count, mission_type, last_request_s=now_s, last_progress_s=now_s)
        self._up_done = None
        return [self._request(partner, 0, mission_type)]

    def item(self, partner: tuple[int, int], item: MissionItem, mission_type: int, now_s: float) -> list[Msg]:
        """MISSION_ITEM_INT / MISSION_ITEM of an upload."""
        up = self._up
        if up is None or up.partner != partner:
            done = self._up_done
            if done is not None and done == (partner, item.seq, mission_type):
                return [self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)]  # our final ACK was lost
            return []  # no upload under way (PX4 ignores it)
        mtype = up.mission_type
        name = TYPE_NAMES[mtype]
        if mission_type != mtype:  # PX4: "Unexpected mission type", MAV_MISSION_ERROR, the transfer ends
            self._up = None
            self.uploads_refused += 1
            self.texts.append(f"{name} upload: item of mission type {mission_type} received")
            return [self._ack(partner, MAV_MISSION_ERROR, mtype)]
        expected = len(up.items)
        if item.seq == expected - 1:
            return []  # a duplicate of the previous item: our next request is on its way
        if item.seq != expected:
            self._up = None
            self.uploads_refused += 1
            self.texts.append(f"{name} upload: item {item.seq} received, {expected} expected")
            return [self._ack(partner, MAV_MISSION_INVALID_SEQUENCE, mtype)]
        bad = _check_typed(item, mtype, up.count)
        if bad is None and len(up.items) + 1 == up.count and mtype == MAV_MISSION_TYPE_FENCE:
            bad = check_fence([*up.items, item])
        if bad is not None:
            self._up = None
            self.uploads_refused += 1
            self.texts.append(f"{name} refused: " + bad[1])
            return [self._ack(partner, bad[0], mtype)]
        up.items.append(item)
        up.last_progress_s = up.last_request_s = now_s
        if len(up.items) < up.count:
            return [self._request(partner, len(up.items), mtype)]
        self._up = None
        self._up_done = (partner, item.seq, mtype)
        self.uploads += 1
        self._replace(up.items, mtype)
        return self._done(partner, mtype)

    def pump(self, now_s: float) -> list[Msg]:
        """Retransmit the pending request, or abort a stalled upload (the previous items stay)."""
        up = self._up
        if up is None:
            return []
        if now_s - up.last_progress_s >= TIMEOUT_S:
            self._up = None
            self.timeouts += 1
            self.texts.append(f"{TYPE_NAMES[up.mission_type]} upload timed out: previous {TYPE_NAMES[up.mission_type]} "
                              "kept")
            return []
        if now_s - up.last_request_s >= RETRY_S:
            up.last_request_s = now_s
            return [self._request(up.partner, len(up.items), up.mission_type)]
        return []

    def next_pump_s(self) -> float | None:
        up = self._up
        return None if up is None else up.last_request_s + RETRY_S

    def request_list(self, partner: tuple[int, int], mission_type: int) -> list[Msg]:
        n = len(self.stored.get(mission_type, ()))
        return [Msg("MISSION_COUNT", {"target_system": partner[0], "target_component": partner[1], "count": n,
                                      "mission_type": mission_type})]

    def request_item(self, partner: tuple[int, int], seq: int, mission_type: int, *, as_int: bool) -> list[Msg]:
        """MISSION_REQUEST_INT / MISSION_REQUEST of a download."""
        if self._up is not None and self._up.partner == partner:
            return []
        items = self.stored.get(mission_type, [])
        if not 0 <= seq < len(items):
            return [self._ack(partner, MAV_MISSION_INVALID_SEQUENCE, mission_type)]
        fields = items[seq].wire(mission_type, as_int=as_int)
        fields["current"] = 1 if mission_type == MAV_MISSION_TYPE_MISSION and seq == self.current else 0
        fields.update(target_system=partner[0], target_component=partner[1])
        return [Msg("MISSION_ITEM_INT" if as_int else "MISSION_ITEM", fields)]

    def clear(self, partner: tuple[int, int], mission_type: int) -> list[Msg]:
        """MISSION_CLEAR_ALL of one type (MAV_MISSION_TYPE_ALL: of each)."""
        if mission_type == MAV_MISSION_TYPE_ALL:
            types = list(TYPE_NAMES)
        elif mission_type in TYPE_NAMES:
            types = [mission_type]
        else:
            return [self._ack(partner, MAV_MISSION_UNSUPPORTED, mission_type)]
        if self._up is not None and self._up.mission_type in types:
            self._up = None
        for t in types:
            self._replace([], t)
        out = [self._ack(partner, MAV_MISSION_ACCEPTED, mission_type)]
        if MAV_MISSION_TYPE_MISSION in types:
            out.append(self.mission_current())
        return out

    def set_current_request(self, seq: int) -> list[Msg]:
        """MISSION_SET_CURRENT (or DO_SET_MISSION_CURRENT): the navigator picks it up from ``requested``."""
        if not 0 <= seq < len(self.items):
            self.texts.append(f"MISSION_SET_CURRENT {seq}: no such item ({len(self.items)} items)")
            return [self.mission_current()]
        self._current_on_request = seq
        self.current = seq
        if self.state == MISSION_STATE_COMPLETE:
            self.state = MISSION_STATE_NOT_STARTED
        return [self.mission_current()]

    def take_requested_current(self) -> int | None:
        seq, self._current_on_request = self._current_on_request, None
        return seq

    def _replace(self, items: list[MissionItem], mission_type: int = MAV_MISSION_TYPE_MISSION) -> None:
        self.stored[mission_type] = list(items)
        self.versions[mission_type] += 1
        if mission_type == MAV_MISSION_TYPE_MISSION:
            self.current = 0
            self.state = MISSION_STATE_NOT_STARTED if items else MISSION_STATE_NO_MISSION
