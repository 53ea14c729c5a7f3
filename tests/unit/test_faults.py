"""Failure injection (docs/faults.md): the one table of what is implemented (sitl_common.failures), each failure
type's effect on what fc receives (the GPS receiver's fixes, the odometry's samples: values, time stamps, delays,
the lost flag, what a lost sample keeps), a scheduled failure and a commanded one giving the same samples, fc's
MAV_CMD_INJECT_FAILURE service (its answers, forwarding and relaying simlink's, the battery's and the links'
failures, commanded or scheduled in the scenario)."""

from __future__ import annotations

import math
from types import SimpleNamespace

import pymap3d
import pytest
import yaml
from pydantic import TypeAdapter, ValidationError

from fc.battery import BATTERY_DEFAULTS, CRITICAL, UNHEALTHY, Battery
from fc.failure_injection import PLANT_ANSWER_S, FailureInjection
from fc.replies import Ack, Text
from mavlean import Encoder, Parser
from simlink.plant import VehicleParams
from simlink.world.config import GpsConfig, SensorsConfig, WorldConfig
from simlink.world.faults import (
    GARBAGE_SCALE,
    GPS_DELAY_S,
    GPS_WRONG_OFFSET_ENU_M,
    VIO_DELAY_S,
    VIO_DRIFT_ENU_MPS,
    Faults,
)
from simlink.world.gps import GpsModel
from simlink.world.pipeline import World
from sitl_common import failures as fl

HOME = (47.397742, 8.545594, 488.0)
GPS, VIO, BATTERY, LINK = fl.UNIT_GPS, fl.UNIT_VIO, fl.UNIT_BATTERY, fl.UNIT_MAVLINK_SIGNAL
OK, OFF, STUCK, GARBAGE, WRONG, DELAYED, INTERMITTENT = (fl.TYPE_OK, fl.TYPE_OFF, fl.TYPE_STUCK, fl.TYPE_GARBAGE,
                                                         fl.TYPE_WRONG, fl.TYPE_DELAYED, fl.TYPE_INTERMITTENT)
G = 9.80665
HORIZONTAL = (0, 1, 6, 7)  # x, y, vx, vy: what a lost odometry sample holds


def last_good(samples: list, t: float) -> tuple[float, ...]:
    """The last measurement not flagged lost before case time ``t``."""
    return next(m for u, m, lost, _ in reversed(samples) if u < t - 1e-9 and not lost)


# ---- the table --------------------------------------------------------------------------------------------------
def test_the_table_accepts_what_is_implemented_and_refuses_the_rest_as_px4() -> None:
    assert fl.check(GPS, OFF, 0) == (fl.ACCEPTED, "", fl.Failure(GPS, OFF, 0))
    assert fl.check(4.2, 0.6, 0.4)[2] == fl.Failure(GPS, OFF, 0)  # PX4 rounds: (int)(x + 0.5)
    for params, result in (((55, OFF, 0), fl.UNSUPPORTED), ((GPS, 99, 0), fl.UNSUPPORTED),
                           ((GPS, OFF, 7), fl.UNSUPPORTED), ((GPS, fl.TYPE_SLOW, 0), fl.UNSUPPORTED),
                           ((fl.UNIT_MOTOR, OFF, 5), fl.UNSUPPORTED),
                           ((BATTERY, STUCK, 0), fl.UNSUPPORTED),
                           ((LINK, OFF, 3), fl.UNSUPPORTED), ((math.nan, OFF, 0), fl.DENIED),
                           ((GPS, math.inf, 0), fl.DENIED), ((GPS, OFF, 1e9), fl.DENIED)):
        result_got, reason, failure = fl.check(*params)
        assert (result_got, failure) == (result, None), params
        assert reason.startswith("Failure injection") and len(reason) <= 50  # one STATUSTEXT
    assert fl.check(LINK, OFF, 2)[0] == fl.check(BATTERY, WRONG, 1)[0] == fl.check(VIO, INTERMITTENT, 0)[0] == 0


def test_plant_link_command_and_ack_round_trip() -> None:
    enc = Encoder(1, 1)
    data = fl.encode_command(enc, fl.Failure(VIO, DELAYED, 1), request_id=77, loss=0.5) + fl.encode_ack(
        enc, command=fl.MAV_CMD_INJECT_FAILURE, result=fl.UNSUPPORTED, request_id=77)
    frames = Parser(hot_ids=(fl.ID_COMMAND_LONG, fl.ID_COMMAND_ACK)).feed(data)
    assert [fl.decode_fields(f) for f in frames] == [(420, 6.0, 6.0, 1.0, 77.0, 0.5), (420, 3, 77)]


def test_a_scenario_schedules_only_implemented_failures_one_window_per_unit() -> None:
    world = TypeAdapter(WorldConfig)
    assert world.validate_python({"faults": [{"unit": "gps", "type": "off", "start_s": 1.0}]}).faults[0].end_s == 1e6
    unquoted = yaml.safe_load("faults: [{unit: vio, type: off, start_s: 1.0}]")  # YAML 1.1: off is false
    assert world.validate_python(unquoted).faults[0].type == "off"
    for bad, words in (([{"unit": "gps", "type": "slow", "start_s": 1.0}], "slow"),
                       ([{"unit": "motor", "type": "off", "start_s": 1.0}], "unit"),
                       ([{"unit": "gps", "type": "off", "start_s": 2.0, "end_s": 1.0}], "after start_s"),
                       ([{"unit": "vio", "type": "off", "start_s": 1.0}, {"unit": "vio", "type": "stuck",
                                                                          "start_s": 3.0}], "one per unit")):
        with pytest.raises(ValidationError, match=words):
            world.validate_python({"faults": bad})


# ---- the GPS receiver ------------------------------------------------------------------------------------------
def _gps(faults: Faults) -> GpsModel:
    # the ideal world's sensors: no noise, so each fix is the truth placed from home
    return GpsModel(GpsConfig(enabled=True), sensors=SensorsConfig(), home=HOME, seed=1, exchange_hz=500,
                    faults=faults)


def _fly(model: GpsModel, until_s: float, *, command: tuple[float, int] | None = None) -> list:
    """Fixes at 10 Hz of the truth moving east at 1 m/s: [(t, fix or None)]; ``command``: (at s, type)."""
    out = []
    for k in range(round(until_s * 10) + 1):
        t = round(k * 0.1, 1)
        if command is not None and abs(t - command[0]) < 1e-9:
            model.faults.faults.command(fl.Failure(GPS, command[1], 0), t)
        out.append((t, model.sample(t, (t, 0.0, 10.0), (1.0, 0.0, 0.0))))
    return out


def _east(fix) -> float:
    return pymap3d.geodetic2enu(fix.lat_deg, fix.lon_deg, fix.alt_m, *HOME)[0]


def test_each_gps_failure_type_changes_the_fixes_as_documented() -> None:
    before = dict(_fly(_gps(Faults()), 3.0))
    for ftype in (OFF, STUCK, WRONG, GARBAGE, DELAYED, INTERMITTENT):
        got = dict(_fly(_gps(Faults()), 3.0, command=(1.0, ftype)))
        assert all(got[t] == before[t] for t in got if t < 1.0 - 1e-9), ftype  # nothing before the onset
        after = [(t, f) for t, f in got.items() if t >= 1.0 - 1e-9]
        if ftype == OFF:
            assert all(f is None for _, f in after)  # no HIL_GPS at all
        elif ftype == STUCK:  # the last fix before the onset, again
            assert all(f == before[0.9] for _, f in after)
        elif ftype == WRONG:
            for t, f in after:
                e, n, _ = pymap3d.geodetic2enu(f.lat_deg, f.lon_deg, f.alt_m, *HOME)
                assert (e, n) == pytest.approx((t, GPS_WRONG_OFFSET_ENU_M[1]), abs=1e-6)
        elif ftype == GARBAGE:  # a 3D fix anywhere, at any speed: nothing near the truth
            assert all(f.fix_type == 3 and -90 <= f.lat_deg <= 90 and abs(f.lat_deg - HOME[0]) > 1e-3
                       for _, f in after)
        elif ftype == DELAYED:  # the fix of 0.5 s before
            for t, f in after:
                assert f == before[round(max(0.0, t - GPS_DELAY_S), 1)], t
        else:  # intermittent: none in [1, 1.5), the fixes in [1.5, 2), none in [2, 2.5), ...
            for t, f in after:
                assert (f is None) == (int((t - 1.0 + 1e-9) / 0.5) % 2 == 0), t
                assert f is None or f == before[t]
    assert _east(before[2.0]) == pytest.approx(2.0, abs=1e-6)


def test_a_scheduled_gps_failure_and_a_commanded_one_give_the_same_fixes() -> None:
    windowed = Faults(TypeAdapter(WorldConfig).validate_python(
        {"faults": [{"unit": "gps", "type": "intermittent", "start_s": 1.0, "end_s": 2.2}]}).faults)
    scheduled = _fly(_gps(windowed), 3.0)
    model = _gps(Faults())
    commanded = _fly(model, 2.1, command=(1.0, INTERMITTENT))
    model.faults.faults.command(fl.Failure(GPS, OK, 0), 2.2)  # type OK clears it
    commanded += [(t, model.sample(t, (t, 0.0, 10.0), (1.0, 0.0, 0.0))) for t in (2.2, 2.3, 2.4, 2.5, 2.6)]
    assert commanded == scheduled[:len(commanded)]
    assert [f is None for _, f in scheduled[10:26]] == [True] * 5 + [False] * 5 + [True] * 2 + [False] * 4


# ---- the odometry fc flies on (the world's compiled sensor step) -----------------------------------------------
def _world(faults: list | None = None) -> World:
    config = TypeAdapter(WorldConfig).validate_python({"faults": faults or []})
    return World(params=VehicleParams(), world=config, initial_state=(0.0, 0.0, 100.0, *(0.0,) * 9))


def _fall(world: World, until_s: float, *, command: tuple[float, int] | None = None) -> list:
    """Free fall (zero thrust) from 100 m: [(case t of the sample, measurement, lost flag, true state)]."""
    out = []
    while world.t_us < round(until_s * 1e6):
        t_s = (world.t_us + world.period_us) * 1e-6
        if command is not None and abs(t_s - command[0]) < 1e-9:
            world.faults.command(fl.Failure(VIO, command[1], 0), world.t_us * 1e-6)
        world.exchange((0.0, 0.0, 0.0, 0.0), True)
        out.append((round(world.t_us * 1e-6, 6), world.measurement, world.dropped, world.state))
    return out


def test_each_odometry_failure_type_changes_the_samples_as_documented() -> None:
    base = _fall(_world(), 1.6)
    by_t = {t: s for t, _, _, s in base}
    assert all(m == s and not lost for _, m, lost, s in base)  # the ideal world: the truth, never lost
    assert base[-1][3][2] < 100.0 - 0.5 * 0.9 * G * 1.6 ** 2  # falling (the plant's linear drag slows it a little)
    onset = 0.5
    for ftype in (OFF, STUCK, WRONG, GARBAGE, DELAYED, INTERMITTENT):
        got = _fall(_world(), 1.6, command=(onset, ftype))
        last = next(m for t, m, _, _ in reversed(got) if t < onset - 1e-9)
        assert got[:len(got)][0][1] == base[0][1]
        for t, m, lost, s in got:
            assert s == pytest.approx(by_t[t], abs=1e-12)  # the vehicle falls alike: only fc's view changes
            if t < onset - 1e-9:
                assert (m, lost) == (s, False)
                continue
            dt = t - (onset - 0.002)  # the onset is the case time of the exchange it arrived in
            if ftype == STUCK:
                assert (m, lost) == (last, False)
            elif ftype == OFF:  # the horizontal position and velocity held, the rest (the falling height...) fresh
                assert lost and [m[i] for i in HORIZONTAL] == [last[i] for i in HORIZONTAL]
                assert [m[i] for i in range(12) if i not in HORIZONTAL] == [s[i] for i in range(12)
                                                                           if i not in HORIZONTAL]
            elif ftype == WRONG:
                assert m[0] - s[0] == pytest.approx(VIO_DRIFT_ENU_MPS[0] * dt, abs=1e-9) and not lost
                assert m[1:] == pytest.approx(s[1:], abs=1e-12)
            elif ftype == GARBAGE:
                assert m[2] == pytest.approx(GARBAGE_SCALE * math.sin((1.7 + 1.8) * dt + 2), abs=1e-9)
            elif ftype == DELAYED:  # the state 0.1 s older
                assert m == pytest.approx(by_t[round(t - VIO_DELAY_S, 6)], abs=1e-12) and not lost
            else:
                assert lost == (int(dt / 0.5) % 2 == 0), t
                if not lost:
                    assert m == s
                else:
                    assert m[2] == s[2] and m[0] == last_good(got, t)[0]


def test_a_scheduled_odometry_failure_and_a_commanded_one_give_the_same_samples() -> None:
    scheduled = _fall(_world([{"unit": "vio", "type": "wrong", "start_s": 0.498}]), 1.0)
    commanded = _fall(_world(), 1.0, command=(0.5, WRONG))
    assert commanded == scheduled


def test_a_motor_failure_sets_the_rotors_effectiveness_and_a_world_without_rotors_refuses_it() -> None:
    rotors = _world_config({"rotors": {"enabled": True}})
    world = World(params=VehicleParams(), world=rotors, initial_state=(0.0, 0.0, 10.0, *(0.0,) * 9))
    motor = fl.UNIT_MOTOR
    assert world.faults.answer((420, motor, WRONG, 2, 1, 0.25), 0.0)[0] == fl.ACCEPTED  # rotor 1 (PX4's motor 2)
    assert world.rotor_effectiveness == (1.0, 0.75, 1.0, 1.0)
    assert world.faults.answer((420, motor, OFF, 4, 2, 0.25), 0.0)[0] == fl.ACCEPTED
    assert world.rotor_effectiveness == (1.0, 0.75, 1.0, 0.0)
    assert world.faults.answer((420, motor, WRONG, 1, 3, math.nan), 0.0)[0] == fl.DENIED
    assert world.faults.answer((420, motor, OK, 0, 4, 0.0), 0.0)[0] == fl.ACCEPTED  # all four healthy again
    assert world.rotor_effectiveness == (1.0, 1.0, 1.0, 1.0)
    result, request_id, text = _world().faults.answer((420, motor, OFF, 1, 5, 0.0), 0.0)
    assert (result, request_id, text) == (fl.UNSUPPORTED, 5, "failure motor 1 off: Failure injection: no rotors in "
                                                            "this world")


def _world_config(spec: dict) -> WorldConfig:
    return TypeAdapter(WorldConfig).validate_python(spec)


# ---- fc's service ----------------------------------------------------------------------------------------------
class _Links:
    def __init__(self) -> None:
        self.links = [SimpleNamespace(name=n, udp=SimpleNamespace(silent=False)) for n in ("gcs", "api")]


def _service(*, enabled: int = 1, gps: bool = True, plant_up: bool = True, schedule: tuple = ()):
    out: list = []
    sent: list[bytes] = []
    battery = Battery(dict(BATTERY_DEFAULTS))
    links = _Links().links

    def emit(replies) -> None:  # what the shell sends: the link's silence at that moment
        out.extend((r, [link.udp.silent for link in links]) for r in replies)

    svc = FailureInjection(params={"SYS_FAILURE_EN": float(enabled), "SIM_MOT_LOSS": 0.25}, battery=battery,
                           links=links, has_gps=lambda: gps, plant_up=lambda: plant_up, send_plant=sent.append,
                           encoder=Encoder(1, 1), emit=emit, schedule=schedule)
    return svc, out, sent, battery, links


def _req(unit: float, ftype: float, instance: float = 0.0) -> SimpleNamespace:
    return SimpleNamespace(command=420, params=(unit, ftype, instance, 0.0, 0.0, 0.0, 0.0), src_system=255,
                           src_component=190, addr=("127.0.0.1", 1))


def _acks(out: list) -> list[int]:
    return [r.result for r, _ in out if isinstance(r, Ack)]


def test_fc_denies_while_disabled_and_refuses_what_it_cannot_do_with_one_ack_and_a_reason() -> None:
    svc, out, sent, _, _ = _service(enabled=0)
    svc.handle("api", _req(GPS, OFF), wall_s=0.0)
    assert _acks(out) == [fl.DENIED] and out[1][0] == Text(4, "Failure injection disabled (SYS_FAILURE_EN)")
    for kw, result, words in (({"gps": False}, fl.UNSUPPORTED, "no GPS receiver"),
                              ({"plant_up": False}, fl.TEMPORARILY_REJECTED, "no plant link")):
        svc, out, sent, _, _ = _service(**kw)
        svc.handle("api", _req(GPS, OFF), wall_s=0.0)
        assert _acks(out) == [result] and words in out[1][0].text and sent == []


def test_fc_forwards_a_plant_failure_resends_it_and_relays_simlinks_answer_or_fails() -> None:
    svc, out, sent, _, _ = _service()
    svc.handle("gcs", _req(VIO, DELAYED), wall_s=10.0)
    assert out == [] and len(sent) == 1  # no answer before simlink's
    (frame,) = Parser(hot_ids=(fl.ID_COMMAND_LONG,)).feed(sent[0])
    command, p1, p2, p3, request_id, loss = fl.decode_fields(frame)
    assert (command, p1, p2, p3, loss) == (420, VIO, DELAYED, 0, 0.25)
    svc.poll(10.05)
    assert len(sent) == 1
    svc.poll(10.15)
    assert len(sent) == 2  # resent: simlink keeps the first onset of a repeat
    svc.on_plant_ack(420, fl.ACCEPTED, int(request_id))
    svc.on_plant_ack(420, fl.ACCEPTED, int(request_id))  # a duplicate answer: nothing more
    assert out[0] == (Ack(420, fl.ACCEPTED, 255, 190, "gcs"), [False, False])
    assert [r.text for r, _ in out[1:]] == ["Failure injection: vio delayed"]
    svc.handle("api", _req(GPS, OFF), wall_s=20.0)
    svc.poll(20.0 + PLANT_ANSWER_S)
    assert _acks(out)[-1] == fl.FAILED and svc.pending == {}


def test_fc_applies_battery_and_link_failures_itself() -> None:
    svc, out, sent, battery, links = _service()
    svc.handle("api", _req(BATTERY, WRONG), wall_s=0.0)
    assert battery.remaining == pytest.approx(BATTERY_DEFAULTS["BAT_CRIT_THR"] - 0.01) and battery.level == CRITICAL
    svc.handle("api", _req(BATTERY, OFF), wall_s=0.0)
    assert battery.level == UNHEALTHY
    svc.handle("api", _req(BATTERY, OK), wall_s=0.0)
    assert battery.remaining == 1.0 and battery.level == 1
    out.clear()
    svc.handle("api", _req(LINK, OFF, 1), wall_s=0.0)
    # the answer and its text go out while the link still talks; then the GCS link (instance 1) is silent
    assert [silent for _, silent in out] == [[False, False], [False, False]] and _acks(out) == [fl.ACCEPTED]
    assert [link.udp.silent for link in links] == [True, False]
    svc.handle("api", _req(LINK, OFF, 0), wall_s=0.0)
    assert [link.udp.silent for link in links] == [True, True]
    svc.handle("api", _req(LINK, OK, 0), wall_s=0.0)
    assert [link.udp.silent for link in links] == [False, False] and sent == []


def test_fc_reads_its_own_units_windows_from_the_scenario_and_refuses_a_bad_one(tmp_path) -> None:
    from fc.failure_injection import scenario_windows
    from sitl_common.config import ConfigError

    good = tmp_path / "scenario.yaml"
    good.write_text("world:\n  faults:\n    - {unit: gps, type: off, start_s: 1.0}\n"
                    "    - {unit: battery, type: wrong, start_s: 2.0, end_s: 3.0}\n"
                    "    - {unit: mavlink_signal, type: off, instance: 1, start_s: 0.5}\n", encoding="utf-8")
    got = scenario_windows(good)
    assert [(w.unit, w.type, w.instance, w.start_s, w.end_s) for w in got] == [
        ("battery", "wrong", 0, 2.0, 3.0), ("mavlink_signal", "off", 1, 0.5, 1e6)]  # the GPS window is simlink's
    bad = tmp_path / "bad.yaml"
    bad.write_text("world: {faults: [{unit: battery, type: stuck, start_s: 1.0}]}\n", encoding="utf-8")
    with pytest.raises(ConfigError, match=r"world\.faults.*battery stuck: not implemented \(allowed: off, wrong\)"):
        scenario_windows(bad)
    with pytest.raises(ValidationError, match=r"mavlink_signal instance 3: 0\.\.2"):
        TypeAdapter(WorldConfig).validate_python({"faults": [{"unit": "mavlink_signal", "type": "off",
                                                              "instance": 3, "start_s": 1.0}]})


def test_a_scheduled_battery_or_link_failure_acts_in_its_window_as_a_commanded_one_and_yields_to_one() -> None:
    """Battery wrong from 1 s to 2 s of case time and the GCS link off from 0.5 s to 1.5 s: in force exactly in
    their windows (not unarmed), with the commanded failure's STATUSTEXT at each change; a commanded battery off
    in the window takes precedence, and its OK gives the window back."""
    windows = TypeAdapter(WorldConfig).validate_python({"faults": [
        {"unit": "battery", "type": "wrong", "start_s": 1.0, "end_s": 2.0},
        {"unit": "mavlink_signal", "type": "off", "instance": 1, "start_s": 0.5, "end_s": 1.5}]}).faults
    svc, out, _, battery, links = _service(schedule=windows)
    seen = []
    for t in (None, 0.0, 0.48, 0.5, 0.98, 1.0, 1.48, 1.5, 1.98, 2.0, None):
        svc.at_case_time(t)
        seen.append((t, battery.level, [link.udp.silent for link in links]))
    healthy, gcs_off = (1, [False, False]), [True, False]
    assert [x[1:] for x in seen] == [healthy, healthy, healthy, (1, gcs_off), (1, gcs_off), (CRITICAL, gcs_off),
                                     (CRITICAL, gcs_off), (CRITICAL, [False, False]), (CRITICAL, [False, False]),
                                     healthy, healthy]
    assert [r.text for r, _ in out] == ["Failure injection: mavlink_signal 1 off", "Failure injection: battery wrong",
                                        "Failure injection: mavlink_signal 1 ok", "Failure injection: battery ok"]
    out.clear()
    svc.at_case_time(1.2)
    assert battery.level == CRITICAL
    svc.handle("api", _req(BATTERY, OFF), wall_s=0.0)
    assert battery.level == UNHEALTHY
    svc.at_case_time(1.3)
    assert battery.level == UNHEALTHY  # the commanded one first
    svc.handle("api", _req(BATTERY, OK), wall_s=0.0)
    assert battery.level == CRITICAL  # the window's again


def test_the_in_process_runner_refuses_fcs_own_scheduled_failures() -> None:
    """A battery or link window needs fc's battery model and links: the batch engine refuses the run before flying,
    naming the units and where they fly."""
    from gcs_scripts.experiments.campaign.batch import BatchRun, UnsupportedRunError, fly_batch
    from gcs_scripts.experiments.cases import load_cases

    book = load_cases()
    battery = {"world": {"faults": [{"unit": "battery", "type": "wrong", "start_s": 1.0},
                                    {"unit": "mavlink_signal", "type": "off", "start_s": 1.0}]}}
    with pytest.raises(UnsupportedRunError, match=r"world\.faults of battery, mavlink_signal: fc's own failures .*"
                                                  r"--through sitl"):
        fly_batch(book, [BatchRun("rotor_loe", "pd", scenario_overrides=battery)])
