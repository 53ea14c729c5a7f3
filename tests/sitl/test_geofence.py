"""The geofence through the real stack: GF_MAX_HOR_DIST / GF_MAX_VER_DIST around home (where the vehicle armed,
away from the origin here), setpoints outside refused, the vehicle staying at the last good one; each refusal
counted, its STATUSTEXT at most once per REFUSAL_REPEAT_S (wall) per text and the rest counted as suppressed.

One flight (module fixture) serves both tests.
"""

from __future__ import annotations

import re
import time
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import ARM, CUSTOM, OFFBOARD, POS_MASK, SET_MODE, Station, after_ms, stream_until, vehicle

from fc.log import EVENT_TOPIC
from fc.outputs import REFUSAL_REPEAT_S
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import read_messages

# One xdist worker for the module: its module-scoped flight is then flown once.
pytestmark = [pytest.mark.sitl, pytest.mark.xdist_group("geofence")]

HOME_ENU = (4.0, 0.0, 0.0)  # the vehicle starts (and arms) 4 m east of the origin
INSIDE_NED = (0.0, 6.0, -1.5)  # 2 m from home (6 m from the origin: outside a fence around the origin)
OUTSIDE_HOR_NED = (0.0, 8.0, -1.5)  # 4 m from home > 3
OUTSIDE_VER_NED = (0.0, 6.0, -2.5)  # 2.5 m above home > 2
BURST = 20  # refused setpoints sent at once
HOR_TEXT = "outside geofence: 4.0 m from home > 3 m"
VER_TEXT = "outside geofence: 2.5 m vertical > 2 m"


@dataclass
class Fenced:
    positions: list[tuple[float, float, float]]  # LOCAL_POSITION_NED while refused setpoints came in
    texts: list[str]  # every STATUSTEXT the API station received
    counters: dict[str, int]  # fc's exit line
    events: list[dict[str, Any]]  # fc.mcap /fc/event


def _send(station: Station, ned: tuple[float, float, float]) -> None:
    station.send(station.mav.set_position_target_local_ned_encode(
        station.ms, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, POS_MASK, *ned, 0, 0, 0, 0, 0, 0, 0.0, 0.0))


def _burst(station: Station, outside: tuple[float, float, float], n: int) -> None:
    """``n`` setpoints outside the fence back to back, each after an inside one (the offboard stream goes on): in
    one go, so they reach fc well within one REFUSAL_REPEAT_S however loaded the machine is."""
    for _ in range(n):
        _send(station, INSIDE_NED)
        _send(station, outside)


def _paced(station: Station, n: int, positions: list[tuple[float, float, float]]) -> None:
    """``n`` rounds at least 5 ms apart (wall): the inside setpoint, and the vehicle's position recorded."""
    for _ in range(n):
        _send(station, INSIDE_NED)
        until = time.monotonic() + 0.005
        while time.monotonic() < until:
            station._pump(until)
        lpos = station.last("LOCAL_POSITION_NED")
        positions.append((lpos.x, lpos.y, lpos.z))


@pytest.fixture(scope="module")
def fenced(tmp_path_factory: pytest.TempPathFactory, sitl_zygote: Zygote | None) -> Iterator[Fenced]:
    tmp = tmp_path_factory.mktemp("geofence")
    params = {"GF_MAX_HOR_DIST": 3.0, "GF_MAX_VER_DIST": 2.0}
    positions: list[tuple[float, float, float]] = []
    with vehicle(tmp, initial=HOME_ENU, params=params, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        stream_until(api, INSIDE_NED, after_ms(api, 0.3), "a pre-OFFBOARD stream", heartbeats=(gcs,))
        assert api.ack_result(SET_MODE, CUSTOM, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
        assert api.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        # The setpoint inside the fence around home is flown (it is outside one around the origin).
        def there() -> bool:
            p = api.last("LOCAL_POSITION_NED")
            return abs(p.y - INSIDE_NED[1]) < 0.05 and abs(p.z - INSIDE_NED[2]) < 0.05 and abs(p.vy) < 0.05

        stream_until(api, INSIDE_NED, there, "the setpoint 2 m from home", heartbeats=(gcs,))
        # A burst outside (horizontal), a pause longer than REFUSAL_REPEAT_S, one more; a burst above.
        _burst(api, OUTSIDE_HOR_NED, BURST)
        _paced(api, round(1.2 * REFUSAL_REPEAT_S / 0.005), positions)
        _burst(api, OUTSIDE_HOR_NED, 1)
        _paced(api, 20, positions)
        _burst(api, OUTSIDE_VER_NED, BURST)
        _paced(api, 20, positions)
        assert api.mode_is(OFFBOARD, armed=True)()
        texts = [m.text for m in api.seen if m.get_type() == "STATUSTEXT"]
        v.stack.stop()
        line = next(x for x in v.fc_stderr().splitlines() if x.startswith("fc: stopped;"))
    counters = {k: int(val) for k, val in re.findall(r"(\w+)=(-?\d+)", line)}
    events = [r for _, _, r in read_messages(tmp / "fc.mcap", [EVENT_TOPIC])]
    yield Fenced(positions, texts, counters, events)


def test_geofence_around_home_refuses_outside_setpoints_and_the_vehicle_stays(fenced: Fenced) -> None:
    assert HOR_TEXT in fenced.texts and VER_TEXT in fenced.texts
    # While the refused setpoints came in the vehicle stayed at the last good one (2 m from home).
    for x, y, z in fenced.positions:
        assert abs(x - INSIDE_NED[0]) < 0.05 and abs(y - INSIDE_NED[1]) < 0.05 and abs(z - INSIDE_NED[2]) < 0.05
    # Every refusal counted: what was sent outside the fence, no more.
    assert fenced.counters["setpoints_refused"] == 2 * BURST + 1
    refused = [e for e in fenced.events if e["event"] == "refused"]
    assert {e["text"] for e in refused} == {HOR_TEXT, VER_TEXT}


def test_refusal_statustext_is_rate_limited_and_the_rest_counted(fenced: Fenced) -> None:
    # Horizontal: once for the burst, once more after the pause; vertical: once for its burst.
    assert fenced.texts.count(HOR_TEXT) == 2 and fenced.texts.count(VER_TEXT) == 1
    assert fenced.counters["setpoint_refusals_suppressed"] == 2 * (BURST - 1)
    assert [e["text"] for e in fenced.events if e["event"] == "refused"] == [HOR_TEXT, HOR_TEXT, VER_TEXT]
