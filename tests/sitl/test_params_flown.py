"""Parameters changed and flown through the real stack (simlink + fc, pymavlink stations), measured from the
vehicle's telemetry and from fc's onboard log (fc.mcap).

One short flight (module fixture, --speed max) serves every test here; each test reads what it needs from it:
takeoff at MPC_TKO_SPEED, OFFBOARD position steps before and after a PARAM_SET of POS_KP_Z, a PARAM_SET of RATE_POS
in flight, a landing at MPC_LAND_SPEED with COM_DISARM_LAND = -1 (never), then COM_DISARM_LAND = 0.5 set on the
ground.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
from mcap.reader import make_reader
from mcap_protobuf.decoder import DecoderFactory
from pymavlink.dialects.v20 import common as mavlink
from stack_helpers import (
    ARM,
    CUSTOM,
    LOITER,
    SET_MODE,
    after_ms,
    disarmed,
    param_set,
    stream_until,
    vehicle,
)

from fc.log import EVENT_TOPIC, STATUS_TOPIC, TICK_TOPIC
from gcs_scripts.station.zygote import Zygote
from sitl_common.mcaplog import read_messages

# One xdist worker for the module: its module-scoped flight is then flown once.
pytestmark = [pytest.mark.sitl, pytest.mark.xdist_group("params_flown")]

TKO_SPEED = 2.5  # m/s (default 1.5)
# m/s (default 0.7). Fast enough that AUTO.LAND's reference (a 1 m leash below the vehicle, descending at this
# speed) asks the position loop for a downward u1z on the ground (g - kp - kd v < 0 with kp = kd = 5): the
# inversion gives no thrust then (fc.control.position), the land detector's low thrust, and it lands.
LAND_SPEED = 1.2
TAKEOFF_ALT = 4.0  # m above home
# m/s^3 (default 4): the takeoff and the landing are jerk-limited legs; at 10 the takeoff's climb reaches
# MPC_TKO_SPEED after ~1.3 m and cruises to ~2.6 m, the landing reaches MPC_LAND_SPEED after ~0.4 m.
JERK = 10.0
KP_Z_AFTER = 8.0  # POS_KP_Z default 5
RATE_POS_AFTER = 50  # Hz (default 100)
STEP_M = 0.5


@dataclass
class Flight:
    ticks: list[dict[str, Any]]  # /fc/tick, armed records
    events: list[dict[str, Any]]
    still_armed_after_landing_s: float  # vehicle time it stayed armed on the ground with COM_DISARM_LAND = -1
    landed_armed: bool
    disarm_set_ms: int  # vehicle time of the PARAM_SET COM_DISARM_LAND = 0.5
    disarmed_ms: int  # first vehicle time the station saw the disarmed HEARTBEAT
    echoes: dict[str, float]
    status: list[dict[str, Any]]  # /fc/status
    status_log: list[tuple[int, str]]  # /fc/status_log (foxglove.Log): log time ns, line


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory, sitl_zygote: Zygote | None) -> Iterator[Flight]:
    tmp = tmp_path_factory.mktemp("params_flown")
    params = {"MPC_TKO_SPEED": TKO_SPEED, "MPC_LAND_SPEED": LAND_SPEED, "MIS_TAKEOFF_ALT": TAKEOFF_ALT,
              "COM_DISARM_LAND": -1.0, "MPC_JERK_AUTO": JERK,
              # The stations stop streaming during each PARAM_SET's round trip: on a loaded machine that can
              # outlast the default 1 s (on both clocks), and the offboard failsafe would change the flight.
              "COM_OF_LOSS_T": 60.0}
    echoes: dict[str, float] = {}
    with vehicle(tmp, params=params, zygote=sitl_zygote) as v:
        gcs, api = v.gcs, v.api
        nan = math.nan
        assert gcs.ack_result(ARM, 1.0) == mavlink.MAV_RESULT_ACCEPTED
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_TAKEOFF, nan, nan, nan, nan, nan, nan, nan) == \
            mavlink.MAV_RESULT_ACCEPTED
        gcs.wait(lambda: gcs.mode_is(LOITER, armed=True)() and gcs.altitude() > TAKEOFF_ALT - 0.1, "the takeoff")
        # OFFBOARD: hold 2 m, step up 0.5 m with POS_KP_Z = 5, set POS_KP_Z = 8, step back down.
        z = -TAKEOFF_ALT
        stream_until(api, (0.0, 0.0, z), after_ms(api, 0.3), "a pre-OFFBOARD stream", heartbeats=(gcs,))
        assert api.ack_result(SET_MODE, CUSTOM, 6, 0) == mavlink.MAV_RESULT_ACCEPTED
        stream_until(api, (0.0, 0.0, z), after_ms(api, 0.5), "hover in OFFBOARD", heartbeats=(gcs,))
        stream_until(api, (0.0, 0.0, z - STEP_M), after_ms(api, 1.5), "the first step", heartbeats=(gcs,))
        echoes["POS_KP_Z"] = param_set(gcs, "POS_KP_Z", KP_Z_AFTER)
        stream_until(api, (0.0, 0.0, z - STEP_M), after_ms(api, 0.3), "hover after the gain change")
        stream_until(api, (0.0, 0.0, z), after_ms(api, 1.5), "the second step", heartbeats=(gcs,))
        # The position loop rate, changed in flight.
        echoes["RATE_POS"] = param_set(gcs, "RATE_POS", RATE_POS_AFTER)
        stream_until(api, (0.0, 0.0, z), after_ms(api, 1.0), "hover at the new rate", heartbeats=(gcs,))
        # Land (POS_KP_Z back to its default); COM_DISARM_LAND = -1 keeps it armed on the ground.
        echoes["POS_KP_Z_back"] = param_set(gcs, "POS_KP_Z", 5.0)
        assert gcs.ack_result(mavlink.MAV_CMD_NAV_LAND) == mavlink.MAV_RESULT_ACCEPTED
        landed = mavlink.MAV_LANDED_STATE_ON_GROUND
        api.wait(lambda: (m := api.last("EXTENDED_SYS_STATE")) is not None and m.landed_state == landed
                 and api.altitude() < 0.05, "landed")
        on_ground_ms = api.ms
        api.run_for(4.0)
        still = (api.ms - on_ground_ms) / 1000.0
        hb = api.last("HEARTBEAT")
        landed_armed = bool(hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        set_ms = api.ms
        echoes["COM_DISARM_LAND"] = param_set(gcs, "COM_DISARM_LAND", 0.5)
        api.wait(disarmed(api), "the automatic disarm")
        disarmed_ms = api.ms
    ticks = [r for _, _, r in read_messages(tmp / "fc.mcap", [TICK_TOPIC]) if r["armed"] == 1]
    events = [r for _, _, r in read_messages(tmp / "fc.mcap", [EVENT_TOPIC])]
    status = [r for _, _, r in read_messages(tmp / "fc.mcap", [STATUS_TOPIC])]
    with open(tmp / "fc.mcap", "rb") as f:
        status_log = [(m.log_time, d.message) for _, _, m, d in
                      make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages(
                          topics=["/fc/status_log"])]
    yield Flight(ticks, events, still, landed_armed, set_ms, disarmed_ms, echoes, status, status_log)


def _series(ticks: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    return {
        "t": np.array([r["t_us"] for r in ticks], dtype=float) * 1e-6,
        "z": np.array([r["meas"][2] for r in ticks]),
        "vz": np.array([r["meas"][5] for r in ticks]),
        "sp_z": np.array([r["sp"][2] for r in ticks]),
        "sp_vz": np.array([r["sp"][5] for r in ticks]),
        "sp_az": np.array([r["sp"][8] for r in ticks]),
        "u1": np.array([r["u_raw"][0] for r in ticks]),
    }


def _event_t(flight: Flight, event: str, **match: Any) -> float:
    for e in flight.events:
        if e["event"] == event and all(e.get(k) == v for k, v in match.items()):
            return e["t_us"] * 1e-6
    raise AssertionError(f"no {event} event {match} in fc.mcap")


def _param_t(flight: Flight, name: str) -> float:
    for e in flight.events:
        if e["event"] == "param" and name in e.get("names", []):
            return e["t_us"] * 1e-6
    raise AssertionError(f"no param event for {name}")


def _ramp(s: dict[str, np.ndarray], sel: np.ndarray) -> tuple[float, float]:
    """(slope of the logged z reference, median measured vertical speed) over ``sel``."""
    slope = float(np.polyfit(s["t"][sel], s["sp_z"][sel], 1)[0])
    return slope, float(np.median(s["vz"][sel]))


# The reference moves at exactly the parameter's speed; the vehicle follows it with the position loop's lag
# (kp = kd = 5: closed-loop poles at -1.4 and -3.6 1/s), catching up the initial lag: over a 2 m climb or descent
# its speed runs up to ~10% above the reference's. 12% still tells every value apart from the default (1.5 and
# 0.7 m/s: 40% and 22% away).
VEHICLE_REL = 0.12


def test_takeoff_climbs_at_mpc_tko_speed(flight: Flight) -> None:
    s = _series(flight.ticks)
    t_done = _event_t(flight, "mode", mode="AUTO.LOITER", text="Takeoff complete: AUTO.LOITER")
    sel = (s["z"] > 1.5) & (s["z"] < 2.5) & (s["t"] < t_done)  # the middle of the climb, after the ramp-up
    assert sel.sum() > 50
    slope, vz = _ramp(s, sel)
    assert slope == pytest.approx(TKO_SPEED, rel=1e-3)
    assert vz == pytest.approx(TKO_SPEED, rel=VEHICLE_REL)


def test_land_descends_at_mpc_land_speed(flight: Flight) -> None:
    s = _series(flight.ticks)
    t_land = _event_t(flight, "mode", mode="AUTO.LAND")
    sel = (s["z"] > 0.5) & (s["z"] < 1.5) & (s["t"] > t_land)
    assert sel.sum() > 50
    slope, vz = _ramp(s, sel)
    assert slope == pytest.approx(-LAND_SPEED, rel=1e-3)
    assert vz == pytest.approx(-LAND_SPEED, rel=VEHICLE_REL)


def test_com_disarm_land_negative_never_disarms_then_a_positive_value_does(flight: Flight) -> None:
    assert flight.landed_armed and flight.still_armed_after_landing_s >= 4.0  # -1: no disarm after 4 s landed
    assert flight.echoes["COM_DISARM_LAND"] == 0.5
    # Landed for longer than 0.5 s already: the next failsafe check (50 Hz) disarms, as logged on the vehicle.
    t_set = _param_t(flight, "COM_DISARM_LAND")
    disarm = next(e for e in flight.events if e["event"] == "disarm")
    assert "landed" in disarm["text"] and 0.0 <= disarm["t_us"] * 1e-6 - t_set <= 0.02 + 1e-9
    assert flight.disarmed_ms >= flight.disarm_set_ms


def _kp_at_step(s: dict[str, np.ndarray], t_from: float, t_to: float) -> float:
    """The thrust response to a setpoint step: the jump of U1 at the first position tick after the step, over the
    jump of the position error there (velocity still ~0, the disturbance estimate unchanged in 10 ms)."""
    sel = np.flatnonzero((s["t"] >= t_from) & (s["t"] < t_to))
    sp = s["sp_z"][sel]
    i = sel[int(np.flatnonzero(np.abs(np.diff(sp)) > 0.3)[0]) + 1]  # first tick flying the new setpoint
    changes = np.flatnonzero(np.diff(s["u1"]) != 0.0) + 1  # ticks where the position loop ran
    j = int(changes[changes >= i][0])
    k = int(changes[changes < i][-1])
    e_j = s["z"][j] - s["sp_z"][j]
    e_k = s["z"][k] - s["sp_z"][k]
    return -(s["u1"][j] - s["u1"][k]) / (e_j - e_k)


def test_pos_kp_z_set_in_flight_changes_the_thrust_response(flight: Flight) -> None:
    s = _series(flight.ticks)
    t_gain = _param_t(flight, "POS_KP_Z")
    t_rate = _param_t(flight, "RATE_POS")
    assert flight.echoes["POS_KP_Z"] == KP_Z_AFTER
    t_offboard = _event_t(flight, "mode", mode="OFFBOARD")
    assert _kp_at_step(s, t_offboard, t_gain) == pytest.approx(5.0, rel=0.05)
    assert _kp_at_step(s, t_gain, t_rate) == pytest.approx(KP_Z_AFTER, rel=0.05)


def test_rate_pos_set_in_flight_changes_the_position_loop_rate(flight: Flight) -> None:
    """The position loop's period, measured as the spacing of U1 updates in fc.mcap (U1 is held between position
    ticks), before and after the PARAM_SET."""
    s = _series(flight.ticks)
    t_rate = _param_t(flight, "RATE_POS")
    t_land = _event_t(flight, "mode", mode="AUTO.LAND")
    assert flight.echoes["RATE_POS"] == RATE_POS_AFTER
    t_changes = s["t"][np.flatnonzero(np.diff(s["u1"]) != 0.0) + 1]
    before = np.diff(t_changes[(t_changes > t_rate - 1.0) & (t_changes < t_rate)])
    after = np.diff(t_changes[(t_changes > t_rate + 0.1) & (t_changes < t_land)])
    assert len(before) > 50 and len(after) > 30
    assert float(np.median(before)) == pytest.approx(1.0 / 100, abs=1e-6)
    assert float(np.median(after)) == pytest.approx(1.0 / RATE_POS_AFTER, abs=1e-6)
    # And the tick records themselves (the attitude loop and the observers, 500 Hz) keep their 2 ms spacing.
    assert float(np.median(np.diff(s["t"][s["t"] > t_rate]))) == pytest.approx(0.002, abs=1e-6)


def test_status_records_follow_the_flights_modes_in_order_and_foxglove_shows_each_change(flight: Flight) -> None:
    st = flight.status
    changes = [r for r in st if r["changed"]]
    modes = [r["mode"] for r in changes]
    seq = [m for i, m in enumerate(modes) if i == 0 or m != modes[i - 1]]
    # On the ground in AUTO.LOITER (fc's start), the takeoff, its hold, OFFBOARD, the landing; disarmed in LOITER.
    assert seq == ["AUTO.LOITER", "AUTO.TAKEOFF", "AUTO.LOITER", "OFFBOARD", "AUTO.LAND", "AUTO.LOITER"], seq
    armed = [r["armed"] for r in changes]
    assert armed[0] is False and armed[-1] is False and True in armed  # disarmed, flown, disarmed by the detector
    # The landed state moves TAKEOFF -> IN_AIR -> LANDING -> ON_GROUND, each record at its own time.
    landed = [r["landed_state"] for r in changes]
    dedup = [x for i, x in enumerate(landed) if i == 0 or x != landed[i - 1]]
    assert dedup[-5:] == ["ON_GROUND", "TAKEOFF", "IN_AIR", "LANDING", "ON_GROUND"] or \
        dedup[-4:] == ["TAKEOFF", "IN_AIR", "LANDING", "ON_GROUND"], dedup
    assert [r["t_us"] for r in st] == sorted(r["t_us"] for r in st)
    # Each mode change is in the log within a failsafe-check period (20 ms) of its /fc/event.
    for e in flight.events:
        if e["event"] == "mode":
            first = next(r for r in changes if r["t_us"] >= e["t_us"] and r["mode"] == e["mode"])
            assert first["t_us"] - e["t_us"] <= 20_000 + 2_000
    # The periodic records keep coming between changes (1 s), the battery draining while armed.
    assert max(b["t_us"] - a["t_us"] for a, b in itertools.pairwise(st)) <= 1_000_000 + 20_000
    flown = [r["battery_remaining"] for r in st if r["armed"]]
    assert flown[-1] < flown[0] <= 1.0
    # Foxglove's Log panel: one line per change record, at its time.
    assert [t for t, _ in flight.status_log] == [r["t_us"] * 1000 for r in changes]
    assert any(line.startswith("OFFBOARD armed IN_AIR task OffboardTask") for _, line in flight.status_log)


def _reference_within(s: dict[str, np.ndarray], sel: np.ndarray, *, v_max: float, a_up: float, a_down: float) -> None:
    """The logged reference (the setpoint the cascade flew at each tick) over ``sel``: speed, acceleration and
    jerk within their limits, its velocity continuous (no step: each change at most a_max times the tick)."""
    t, vz, az = s["t"][sel], s["sp_vz"][sel], s["sp_az"][sel]
    dt = np.diff(t)
    assert np.max(np.abs(vz)) <= v_max * (1 + 1e-6)
    assert np.max(az) <= a_up * (1 + 1e-6) and -np.min(az) <= a_down * (1 + 1e-6)
    moved = dt > 0
    assert np.max(np.abs(np.diff(vz))[moved] / dt[moved]) <= max(a_up, a_down) * (1 + 1e-6)
    assert np.max(np.abs(np.diff(az))[moved] / dt[moved]) <= JERK * (1 + 1e-6)


def test_takeoff_and_land_references_are_jerk_limited_through_the_stack(flight: Flight) -> None:
    s = _series(flight.ticks)
    t_tko = _event_t(flight, "arm_tick")
    t_done = _event_t(flight, "mode", mode="AUTO.LOITER", text="Takeoff complete: AUTO.LOITER")
    climb = (s["t"] >= t_tko) & (s["t"] < t_done)
    _reference_within(s, climb, v_max=TKO_SPEED, a_up=4.0, a_down=3.0)  # MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX
    assert s["sp_vz"][climb][0] < 0.05 and np.max(s["sp_vz"][climb]) == pytest.approx(TKO_SPEED, abs=1e-6)
    assert s["z"][climb][-1] == pytest.approx(TAKEOFF_ALT, abs=0.1)  # MIS_TAKEOFF_ALT reached
    t_land = _event_t(flight, "mode", mode="AUTO.LAND")
    landing = (s["t"] >= t_land) & (s["z"] > 0.05)
    _reference_within(s, landing, v_max=LAND_SPEED, a_up=3.0, a_down=3.0)
    vz = s["sp_vz"][landing]
    assert vz[0] > -0.05 and vz[-1] == pytest.approx(-LAND_SPEED, abs=1e-9)  # from rest; still descending at touchdown
